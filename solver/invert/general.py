"""The general path: any 4 or 6 lines (or, for a clipped polygon, any 3 or more), apex position
known or free, matching re-checked."""

from __future__ import annotations

import numpy as np

from solver.cube_corner import CubeCorner
from solver.invert.features import LineFeatures, line_weights
from solver.invert.finalise import finalise
from solver.invert.least_squares import fit, normal_equations, safe_inverse
from solver.invert.matching import (
    init_free_t,
    init_known_t,
    init_partial,
    slots_from_pose,
    to_slots,
)
from solver.invert.result import BAD_INPUT, NO_CONVERGENCE, OK, InversionResult

#: Re-matching rounds: refit the rows whose matching changed at the solution at most this often.
MATCH_ROUNDS = 3


def usable_features(features: LineFeatures):
    """The lines' weights (3, N, m), usable-line mask, and the features with zeros where unused."""
    W, valid = line_weights(features.cov, features.valid)
    feats = LineFeatures(np.where(valid, features.angle, 0.0),
                         np.where(valid, features.offset, 0.0), features.cov, valid)
    return W, valid, feats


def invert_general(features: LineFeatures, cube: CubeCorner, t_xy, max_iter: int, tol: float,
                   misfit_check: bool, scale_mm: float, partial: bool = False,
                   apex_max_mm: float | None = None, start=None) -> InversionResult:
    """:func:`solver.invert.invert_lines` on one block of rows by the general path.

    ``t_xy`` is the known apex, shape (2,) or (N, 2), or None to fit it. ``partial``: rows
    whose lines are not 4 or 6 in opposite pairs (a polygon cut by the frame) but 3 or more
    are initialised by :func:`solver.invert.matching.init_partial` instead of being refused.
    ``start``: an initial ``(P (N, p), usable rows (N,))`` to use instead of the
    initialisation where usable (the free-apex path starts from the known-apex solution).
    """
    l, n = cube.l, cube.n  # noqa: E741
    u = cube.entrance_chamfer_mm  # the slabs' border
    N, m = features.angle.shape
    free_t = t_xy is None
    W, valid, feats = usable_features(features)
    t = None if free_t else np.broadcast_to(np.asarray(t_xy, float), (N, 2)).copy()
    if start is not None:
        P, ok = np.array(start[0], float), np.array(start[1], bool)
        ok &= np.all(np.isfinite(P), axis=1)
        P[~ok] = 0.0
        th = np.hypot(P[:, 0], P[:, 1])
        ph = np.arctan2(P[:, 1], P[:, 0])
        j, conflict = slots_from_pose(feats.angle, valid, ph, th, P[:, 2] - ph)
        ok &= ~conflict
        rest = np.flatnonzero(~ok)
        if rest.size:
            Pr, jr, okr = _initial(feats.rows(rest), None if t is None else t[rest], l, n,
                                   partial, u)
            P[rest], j[rest], ok[rest] = Pr, jr, okr
    else:
        P, j, ok = _initial(feats, t, l, n, partial, u)
    j = np.where(ok[:, None], j, -1)
    p = P.shape[1]
    Pfit = P.copy()
    iters = np.zeros(N, dtype=int)
    conv = np.zeros(N, dtype=bool)
    cost = np.full(N, np.inf)
    J = (np.zeros((N, 6, p)), np.zeros((N, 6, p)))
    e = (np.zeros((N, 6)), np.zeros((N, 6)))
    sl = to_slots(feats, W, j)
    rows = np.flatnonzero(ok)
    for _round in range(MATCH_ROUNDS):
        if rows.size == 0:
            break
        tr = None if t is None else t[rows]
        Pr, cr, Jr, er, it, cv = fit(Pfit[rows], sl.rows(rows), l, n, free_t, tr, max_iter,
                                     tol, u)
        Pfit[rows], cost[rows] = Pr, cr
        for full, part in zip(J + e, Jr + er, strict=True):
            full[rows] = part
        iters[rows] += it
        conv[rows] = cv
        # Re-match the lines at the solution; refit the rows whose matching changed.
        phi = np.arctan2(Pr[:, 1], Pr[:, 0])
        th = np.hypot(Pr[:, 0], Pr[:, 1])
        new_j, conflict = slots_from_pose(feats.angle[rows], valid[rows], phi, th, Pr[:, 2] - phi)
        changed = np.any(new_j != j[rows], axis=1) & ~conflict
        rows = rows[changed]
        if rows.size:
            j[rows] = new_j[changed]
            sl = to_slots(feats, W, j)
    status = np.where(ok, np.where(conv, OK, NO_CONVERGENCE), BAD_INPUT)
    H, _ = normal_equations(J, sl.W)
    return finalise(
        Pfit, Pfit[:, 3:5] if free_t else t, safe_inverse(H), cost, np.sum(e[1] ** 2, 1),
        sl.use.sum(1), status, l, n, misfit_check, scale_mm,
        line_index=np.where(ok[:, None] & valid, j, -1), iterations=iters, free_t=free_t,
        apex_max_mm=apex_max_mm, border=u)


def _initial(feats: LineFeatures, t, l: float, n: float, partial: bool,  # noqa: E741
             border: float = 0.0):
    """Initial parameters, matches and usable rows (paired lines; then, where ``partial``,
    the rows with 3 or more lines that are not in opposite pairs); ``border`` the entrance
    face's border, mm."""
    if t is None:
        P, j, ok = init_free_t(feats, l, n, border)
    else:
        P, j, ok = init_known_t(feats, t, l, n, border)
    if partial:
        rest = np.flatnonzero(~ok & (feats.valid.sum(1) >= 3))
        if rest.size:
            Pr, jr, okr = init_partial(feats.rows(rest), None if t is None else t[rest], l, n,
                                       border)
            P[rest], j[rest], ok[rest] = Pr, jr, okr
    return P, j, ok
