""":func:`invert_lines`: the fast path block by block, the general path for what it leaves."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from solver.cube_corner import CubeCorner
from solver.invert.fast import invert_fast
from solver.invert.features import LineFeatures
from solver.invert.general import invert_general
from solver.invert.result import RESULT_FIELDS, InversionResult, concatenate

#: Rows per block of the general path (keeps the work arrays in cache).
CHUNK = 4096
#: Rows per block of the fast path (its work arrays stay in the L2 cache).
FAST_CHUNK = 4096


def invert_lines(
    features: LineFeatures,
    cube: CubeCorner | None = None,
    t_xy: ArrayLike | None = (0.0, 0.0),
    max_iter: int = 40,
    tol: float = 1e-8,
    misfit_check: bool = True,
    scale_mm: float = 1.0,
    partial: bool = False,
    apex_max_mm: float | None = None,
) -> InversionResult:
    """Orientation of a batch of measured polygons by weighted least squares over their lines.

    Parameters
    ----------
    features : LineFeatures
        Measured lines (4 or 6 valid per row, in opposite pairs, any order).
    cube : CubeCorner, optional
        Default ``CubeCorner()`` (the seed's, :data:`solver.cube_corner.DEFAULT_L_MM` and
        :data:`solver.cube_corner.DEFAULT_N`).
    t_xy : array_like, shape (2,) or (N, 2), or None
        Known world xy of the apex, mm (default the origin); ``None`` fits it too (then the
        tilt sign is told only by ``apex_max_mm``, see :mod:`solver.invert`): the fit starts
        from the known-apex solution at the origin (fast path), the rows it cannot start
        from a coarse grid.
    max_iter : int
        Iterations at most of the damped fallback (Levenberg-Marquardt).
    tol : float
        Converged when the last Gauss-Newton step is below this (radians); the error left is
        of the order of its square.
    misfit_check : bool
        Flag fits whose weighted residual is far above the lines' covariances
        (chi^2/dof > :data:`solver.invert.result.MISFIT_CHI2`) and whose RMS residual exceeds
        ``scale_mm``/20.
    scale_mm : float
        Length scale of the misfit test: the pixel size of the image, mm.
    partial : bool
        Also solve rows whose lines are not 4 or 6 in opposite pairs but 3 or more (a
        polygon cut by the frame); otherwise they are :data:`BAD_INPUT`.
    apex_max_mm : float or None
        With a free apex, the largest apex offset expected (mm): the mirror pose is excluded
        where it needs more (:func:`solver.invert.finalise.finalise`); None: never excluded
        (status :data:`AMBIGUOUS_TILT` for every row).

    Returns
    -------
    InversionResult
    """
    cube = cube or CubeCorner()
    N, m = features.angle.shape
    if t_xy is None:
        return _invert_free_t(features, cube, max_iter, tol, misfit_check, scale_mm, partial,
                              apex_max_mm)
    if m == 6 and not partial:
        return _invert_known_t(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm)
    return _general_chunks(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm,
                           partial)


def _general_chunks(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm, partial,
                    apex_max_mm=None, start=None):
    """The general path in blocks of :data:`CHUNK` rows."""
    N = features.angle.shape[0]
    tb = None if t_xy is None else np.broadcast_to(np.asarray(t_xy, float), (N, 2))
    parts = []
    for i in range(0, max(N, 1), CHUNK):
        sl = slice(i, i + CHUNK)
        parts.append(invert_general(
            features.rows(sl), cube, None if tb is None else tb[sl], max_iter, tol,
            misfit_check, scale_mm, partial, apex_max_mm,
            None if start is None else (start[0][sl], start[1][sl])))
    return parts[0] if len(parts) == 1 else concatenate(parts)


def _invert_free_t(features, cube, max_iter, tol, misfit_check, scale_mm, partial, apex_max_mm):
    """Free apex: start from the known-apex solution at the origin, fit the apex too.

    A real apex lies near the axis (a fraction of a millimetre), so the known-apex solution
    (fast path) is close and its line matching right; the rows it does not solve start from
    the coarse grids of :mod:`solver.invert.matching`.
    """
    r0 = invert_lines(features, cube, (0.0, 0.0), max_iter, tol, False, scale_mm, partial)
    # The fitted (not canonical) tilt vector and roll: any gamma of the 120-degree class gives
    # the same lines; slots are re-derived from the pose.
    x, y = r0.theta * np.cos(r0.phi), r0.theta * np.sin(r0.phi)
    N = features.angle.shape[0]
    P = np.stack([x, y, r0.gamma, np.zeros(N), np.zeros(N)], -1)
    return _general_chunks(features, cube, None, max_iter, tol, misfit_check, scale_mm, partial,
                           apex_max_mm, (P, r0.ok & np.all(np.isfinite(P), axis=1)))


def _invert_known_t(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm):
    """Known apex: the fast path block by block, the general path for the rows it leaves."""
    N = features.angle.shape[0]
    if N == 0:
        return invert_general(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm)
    t = np.broadcast_to(np.asarray(t_xy, float), (N, 2))
    out = InversionResult.empty(N, 6) if N > FAST_CHUNK else None
    for i in range(0, N, FAST_CHUNK):
        sl = slice(i, min(i + FAST_CHUNK, N))
        blk = features.rows(sl)
        res, acc = invert_fast(blk, cube, t[sl], tol, misfit_check, scale_mm)
        if not acc.all():
            rest = np.flatnonzero(~acc)
            rr = invert_general(blk.rows(rest), cube, t[sl][rest], max_iter, tol, misfit_check,
                                scale_mm)
            for f in RESULT_FIELDS:
                getattr(res, f)[rest] = getattr(rr, f)
        if out is None:
            return res
        for f in RESULT_FIELDS:
            getattr(out, f)[sl] = getattr(res, f)
    return out
