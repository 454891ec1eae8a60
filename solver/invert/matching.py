"""Matching of measured lines to the model's six lines ("slots") and the initial poses.

The initial pose comes from the centroid (``phi``, and ``theta`` through ``C(theta)``) and from
the edge directions (``psi`` modulo 60 degrees, two candidates); each measured line is matched
to the model line nearest in body azimuth, the better candidate kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.centroid import least_squares_point
from solver.invert.features import LineFeatures
from solver.invert.line_model import (
    BETA,
    MU,
    centroid_radius,
    line_model,
    refraction_lever,
    slab_half_width,
    theta_from_centroid_radius,
)
from solver.metrics import wrap_angle

#: Opposite lines of a polygon must be within this of antiparallel (radians).
OPPOSITE_TOLERANCE = np.deg2rad(25.0)


def wrap(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap into [-pi, pi) (fast path of metrics.wrap_angle)."""
    return d - (2.0 * np.pi) * np.floor(d / (2.0 * np.pi) + 0.5)


def body_azimuth(angle: NDArray, phi: NDArray, cos_theta: NDArray) -> NDArray[np.float64]:
    """Body azimuth (plus ``psi``) of lines with image normal azimuth ``angle`` at a tilt
    ``(phi, theta)``: ``atan2(sin(angle - phi) / cos theta, cos(angle - phi))``."""
    A = angle - phi
    return np.arctan2(np.sin(A) / cos_theta, np.cos(A))


def model_line_of(a_minus_psi: NDArray) -> NDArray[np.int_]:
    """Model line ``j`` (0..5) whose body normal azimuth ``beta_j`` is nearest to ``a - psi``."""
    return np.mod(np.rint((a_minus_psi - BETA[0]) / (np.pi / 3.0)), 6).astype(int)


def has_duplicates(j: NDArray[np.int_]) -> NDArray[np.bool_]:
    """Rows of ``j`` (N, m; -1 unused) where two measured lines fall on one model line."""
    counts = np.zeros((j.shape[0], 7), dtype=int)
    np.add.at(counts, (np.arange(j.shape[0])[:, None], j), 1)
    return np.any(counts[:, :6] > 1, axis=1)


def pair_centroid(
    angle: NDArray, offset: NDArray, valid: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Centroid of centrally symmetric polygons from their opposite line pairs (least squares),
    (N, 2), and the rows whose 4 or 6 lines come in opposite pairs (within
    :data:`OPPOSITE_TOLERANCE`) with a regular centroid fit."""
    N, m = angle.shape
    key = np.where(valid, np.mod(angle, 2 * np.pi), np.inf)
    order = np.argsort(key, axis=1)
    ang = np.take_along_axis(angle, order, 1)
    off = np.take_along_axis(offset, order, 1)
    count = valid.sum(1)
    ok = (count == 4) | (count == 6)
    half = np.where(ok, count // 2, 1)
    rows = np.arange(N)
    use = np.zeros((N, 3), dtype=bool)
    du = np.zeros((2, N, 3))
    do = np.zeros((N, 3))
    for i in range(3):
        use[:, i] = ok & (i < half)
        j1, j2 = min(i, m - 1), np.minimum(i + half, m - 1)
        a1, a2 = ang[:, j1], ang[rows, j2]
        ok &= (np.abs(wrap_angle(a1 - a2 - np.pi)) < OPPOSITE_TOLERANCE) | ~use[:, i]
        du[0, :, i], du[1, :, i] = np.cos(a1) - np.cos(a2), np.sin(a1) - np.sin(a2)
        do[:, i] = np.where(use[:, i], off[:, j1] - off[rows, j2], 0.0)
    cx, cy, det = least_squares_point(du[0], du[1], do, use, axis=1)
    ok &= np.abs(det) > 1e-12
    return np.stack([cx, cy], -1), ok


def slots_from_pose(angle, valid, phi, theta, psi):
    """Model line ``j`` of each measured line given a pose (closed form), (N, m) ints (-1 unused),
    and a flag of rows where two measured lines fall on one model line."""
    a = body_azimuth(angle, phi[:, None], np.cos(theta)[:, None])
    j = np.where(valid, model_line_of(a - psi[:, None]), -1)
    return j, has_duplicates(j)


@dataclass(frozen=True)
class Slots:
    """Measured lines re-ordered by the model line they match, (N, 6) (W: (3, N, 6))."""

    angle: NDArray[np.float64]
    offset: NDArray[np.float64]
    W: NDArray[np.float64]
    use: NDArray[np.bool_]

    def rows(self, r: NDArray) -> Slots:
        """The slots of rows ``r``."""
        return Slots(self.angle[r], self.offset[r], self.W[:, r], self.use[r])


def to_slots(feats: LineFeatures, W: NDArray, j: NDArray) -> Slots:
    """Scatter the measured lines (and their weights ``W``, (3, N, m)) into the slots ``j``."""
    N, m = j.shape
    rows = np.repeat(np.arange(N), m).reshape(N, m)
    ok = j >= 0
    ang = np.zeros((N, 6))
    off = np.zeros((N, 6))
    Ws = np.zeros((3, N, 6))
    use = np.zeros((N, 6), dtype=bool)
    r, c = rows[ok], j[ok]
    ang[r, c] = feats.angle[ok]
    off[r, c] = feats.offset[ok]
    Ws[:, r, c] = W[:, ok]
    use[r, c] = True
    return Slots(ang, off, Ws, use)


def _psi_mod_60(a: NDArray, weight: NDArray | None = None, axis: int = 1) -> NDArray:
    """``psi`` modulo 60 degrees from the body azimuths ``a`` (circular mean of 6 a)."""
    z = np.exp(1j * (6.0 * a - np.pi))
    if weight is not None:
        z = np.where(weight, z, 0.0)
    return np.angle(np.sum(z, axis=axis)) / 6.0


def init_known_t(feats: LineFeatures, t: NDArray, l: float, n: float,  # noqa: E741
                 border: float = 0.0):
    """Initial ``(x, y, gamma)`` (N, 3), matches (N, m) and usable rows, apex ``t`` known
    (``border``: the entrance face's border, mm,
    :func:`solver.invert.line_model.slab_half_width`)."""
    cen, ok = pair_centroid(feats.angle, feats.offset, feats.valid)
    rel = cen - t
    theta = theta_from_centroid_radius(np.hypot(rel[:, 0], rel[:, 1]), l, n)
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    c = np.cos(theta)[:, None]
    a = body_azimuth(feats.angle, phi[:, None], c)
    psi0 = _psi_mod_60(a, feats.valid)
    # Measured distances from the centroid against the model's: a candidate psi puts each line
    # on a slab; the projection factor c / sqrt(cos^2 a + c^2 sin^2 a) depends on a alone.
    dmeas = feats.offset - np.cos(feats.angle) * cen[:, :1] - np.sin(feats.angle) * cen[:, 1:]
    proj = c / np.sqrt(np.cos(a) ** 2 + (c * np.sin(a)) ** 2)
    lT = refraction_lever(theta, l, n)[:, None]
    best_err = np.full(theta.shape, np.inf)
    best_psi = psi0
    best_j = None
    for k in range(2):
        psi = psi0 + k * np.pi / 3.0
        j = np.where(feats.valid, model_line_of(a - psi[:, None]), 0)
        h = slab_half_width(l, lT, np.cos(MU[j] + psi[:, None]), border)
        err = np.where(feats.valid, (dmeas - h * proj) ** 2, 0.0).sum(1)
        better = err < best_err
        best_err = np.where(better, err, best_err)
        best_psi = np.where(better, psi, best_psi)
        best_j = j if best_j is None else np.where(better[:, None], j, best_j)
    j = np.where(feats.valid, best_j, -1)
    ok &= ~has_duplicates(j) & np.isfinite(best_err)
    th = np.maximum(theta, 1e-9)
    P = np.stack([th * np.cos(phi), th * np.sin(phi), best_psi + phi], -1)
    return P, j, ok


def init_free_t(feats: LineFeatures, l: float, n: float, border: float = 0.0):  # noqa: E741
    """Initial ``(x, y, gamma, tx, ty)`` (N, 5) by a coarse grid over the tilt (the polygon's
    shape only), matches and usable rows; the slow path (a loop over rows). ``border``: as
    :func:`init_known_t`."""
    cen, ok = pair_centroid(feats.angle, feats.offset, feats.valid)
    N, m = feats.angle.shape
    dmeas = feats.offset - (np.cos(feats.angle) * cen[:, :1] + np.sin(feats.angle) * cen[:, 1:])
    th_grid = np.deg2rad(np.arange(1.0, 62.0, 2.0))
    ph_grid = np.deg2rad(np.arange(0.0, 360.0, 6.0))
    TH, PH = (g.ravel() for g in np.meshgrid(th_grid, ph_grid))
    best_err = np.full(N, np.inf)
    best = np.zeros((N, 3))
    for i in range(N):
        if not ok[i]:
            continue
        v = feats.valid[i]
        ang = feats.angle[i, v]
        a = body_azimuth(ang[None, :], PH[:, None], np.cos(TH)[:, None])
        psi0 = _psi_mod_60(a)
        for k in range(2):
            psi = psi0 + k * np.pi / 3.0
            lm = line_model(PH, TH, psi, l, n, None, derivatives=False, border=border)
            j = model_line_of(a - psi[:, None])
            dm = np.take_along_axis(lm.distance, j, 1)
            am = np.take_along_axis(lm.alpha, j, 1)
            err = ((dmeas[i, v][None] - dm) ** 2 + (l * wrap(ang[None] - am)) ** 2).sum(1)
            g = int(np.argmin(err))
            if err[g] < best_err[i]:
                best_err[i] = err[g]
                best[i] = (PH[g], TH[g], psi[g])
    phi, theta, psi = best.T
    C = centroid_radius(theta, l, n)
    t = cen - C[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    P = np.stack([theta * np.cos(phi), theta * np.sin(phi), psi + phi, t[:, 0], t[:, 1]], -1)
    j, conflict = slots_from_pose(feats.angle, feats.valid, phi, theta, psi)
    return P, j, ok & ~conflict & np.isfinite(best_err)


def init_partial(feats: LineFeatures, t: NDArray | None, l: float, n: float,  # noqa: E741
                 border: float = 0.0):
    """Initial pose of rows whose lines need not come in opposite pairs (a polygon cut by the
    frame: 3 or more of its lines), by a coarse grid over the tilt; the slow path (a loop over
    rows).

    Each grid tilt gives ``psi`` modulo 60 degrees from the edge directions (two candidates),
    the model lines in closed form, each measured line's model line, and the misfit of angles
    (times ``l``) and offsets; with a free apex (``t`` None) the apex offset enters the offsets
    linearly (``o = o_0 + u . t``) and is solved by least squares per grid point. ``border``:
    as :func:`init_known_t`.

    Returns
    -------
    P : ndarray, shape (N, 3) or (N, 5)
        ``(x, y, gamma[, tx, ty])``.
    j : ndarray of int, shape (N, m)
        Model line of each measured line (-1 unused).
    ok : ndarray of bool, shape (N,)
        Rows with 3 or more lines matched to distinct model lines.
    """
    N, m = feats.angle.shape
    free_t = t is None
    th_grid = np.deg2rad(np.concatenate([[0.25], np.arange(1.0, 62.0, 2.0)]))
    ph_grid = np.deg2rad(np.arange(0.0, 360.0, 6.0))
    TH, PH = (g.ravel() for g in np.meshgrid(th_grid, ph_grid))
    best = np.zeros((N, 5))
    best_err = np.full(N, np.inf)
    for i in range(N):
        v = feats.valid[i]
        if v.sum() < 3:
            continue
        ang, off = feats.angle[i, v], feats.offset[i, v]
        ux, uy = np.cos(ang)[None], np.sin(ang)[None]
        a = body_azimuth(ang[None, :], PH[:, None], np.cos(TH)[:, None])
        psi0 = _psi_mod_60(a)
        for k in range(2):
            psi = psi0 + k * np.pi / 3.0
            lm = line_model(PH, TH, psi, l, n, None, derivatives=False, border=border)
            j = model_line_of(a - psi[:, None])
            d = off[None] - np.take_along_axis(lm.offset, j, 1)
            if free_t:
                sxx, sxy, syy = (ux * ux).sum(1), (ux * uy).sum(1), (uy * uy).sum(1)
                bx, by = (ux * d).sum(1), (uy * d).sum(1)
                det = sxx * syy - sxy * sxy
                det = np.where(np.abs(det) > 1e-12, det, np.inf)
                tx, ty = (syy * bx - sxy * by) / det, (sxx * by - sxy * bx) / det
            else:
                tx = np.full(TH.shape, t[i, 0])
                ty = np.full(TH.shape, t[i, 1])
            eo = d - ux * tx[:, None] - uy * ty[:, None]
            ea = l * wrap(ang[None] - np.take_along_axis(lm.alpha, j, 1))
            err = (eo**2 + ea**2).sum(1)
            err = np.where(has_duplicates(j) | ~np.isfinite(err), np.inf, err)
            g = int(np.argmin(err))
            if err[g] < best_err[i]:
                best_err[i] = err[g]
                best[i] = (PH[g], TH[g], psi[g], tx[g], ty[g])
    phi, theta, psi, tx, ty = best.T
    cols = [theta * np.cos(phi), theta * np.sin(phi), psi + phi]
    P = np.stack(cols + ([tx, ty] if free_t else []), -1)
    j, conflict = slots_from_pose(feats.angle, feats.valid, phi, theta, psi)
    return P, j, np.isfinite(best_err) & ~conflict
