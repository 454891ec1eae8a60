"""Edge model with one bright level per sector (issue 14, polarization and TIR loss).

The returned polygon splits into six sectors around the image of the apex ray (the centroid),
one per order in which the light meets the back faces; their boundaries are the images of the
three dihedral edges, lines through the centroid (:func:`solver.forward_lines.dark_lines`).
Behind an analyzer, or past the TIR limit, the sectors' levels differ by tens of percent, and
the single-level edge model (``I = b + (a - b) F(s)`` with one ``a`` for the whole polygon)
then shifts every edge whose sector is brighter or darker than ``a``.

Here every pixel of an edge's band gets the level of its sector: the band is cut by the sector
boundaries (pixels whose centre lies within :data:`BOUNDARY_GUARD_PX` plus three blur sigmas of
a boundary are left out, their pixel mixes two levels), and the Gauss-Newton fit solves for the
line and one level per piece, ``I = b + (a_k - b) F(s)``; the levels are nuisance parameters
(the line's covariance is the (angle, offset) block of the inverse of the whole Fisher
matrix). Without a pose (the first pass), each edge gets one free level of its own.
:func:`solver.solve.measure_array` with ``SolveOptions.sector_levels`` iterates
pose -> boundaries -> edges -> pose.

The area levels (``a``, ``b`` and the noise) come from :func:`area_levels`: the noise is the
robust spread of neighbouring-pixel differences, which a piecewise-constant level does not
inflate (the area standard deviation would count the sectors' differences as noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError
from solver.forward_lines import dark_lines
from solver.measure.edges import fit_edge
from solver.measure.profile import edge_profile
from solver.pixel_grid import PixelGrid

#: Pixels whose centre is nearer a sector boundary than this (plus three blur sigmas) are
#: left out: half a pixel's diagonal (0.71 px) is where a box pixel starts to straddle it, and
#: 0.3 px more covers a pose error of the first pass (10 arcsec move a boundary by < 0.01 px).
BOUNDARY_GUARD_PX = 1.0
#: A piece of an edge's band needs this many pixels inside the polygon to fit its level.
MIN_PIECE_INSIDE_PX = 8
#: Threshold between the dark level and the bright percentile that finds the bright region:
#: low, so that sectors down to a few percent of the brightest one stay in the region (the
#: ghosts of further round trips are ~0.2 %, the dark noise ~1e-3 of a full pixel).
SECTOR_THRESHOLD_FRACTION = 0.03
#: MAD -> standard deviation of a Gaussian.
_MAD_TO_SIGMA = 1.4826


@dataclass(frozen=True)
class SectorLevels:
    """The per-sector edge model of :func:`solver.measure.measure_polygon`.

    Attributes
    ----------
    boundaries : ndarray, shape (m, 3) or None
        Sector boundaries in pixel coordinates, rows ``(n_u, n_v, o)`` of the lines
        ``n . (u, v) = o`` (unit ``n``); None: one free level per edge.
    threshold_fraction : float
        Where between the dark and bright percentiles the bright region's threshold lies.
    single : bool
        The single-level edge fit (one ``a`` for all edges) with this model's threshold and
        area levels: the baseline that isolates the level model (studies, tests).
    spread : tuple (normals, shifts, weights) or None
        The edge spread over a spectrum: ``normals`` (m, 2) the model lines' outward normals
        in pixel coordinates, ``shifts`` (m, k) how far each line lies outward of its line at
        the solver's index at each of k wavelength nodes (pixels), ``weights`` (k,) the
        nodes' weights. The edge profile is then ``sum_i w_i F(s + shift_i) / sum_i w_i``.
    """

    boundaries: NDArray[np.float64] | None = None
    threshold_fraction: float = SECTOR_THRESHOLD_FRACTION
    single: bool = False
    spread: tuple | None = None

    def area_levels(self, img: NDArray, inner: NDArray, outer: NDArray
                    ) -> tuple[float, float, float, float]:
        """See :func:`area_levels`."""
        return area_levels(img, inner, outer)

    def fit(self, uu, vv, vals, horizontal, line0, a, b, s_a, s_b, var_floor, sigma,
            iterations):
        """:func:`fit_edge_sectors` with this model's boundaries (the arguments of
        :func:`solver.measure.edges.fit_edge`)."""
        if self.single:
            return fit_edge(uu, vv, vals, horizontal, line0, a, b, s_a, s_b, var_floor, sigma,
                            iterations)
        shifts = None
        if self.spread is not None:
            normals, table, weights = self.spread
            shifts = (table[int(np.argmax(normals @ np.asarray(line0[0])))], weights)
        return fit_edge_sectors(uu, vv, vals, horizontal, line0, a, b, s_a, s_b, var_floor,
                                sigma, iterations, self.boundaries, shifts)


def _robust_sigma(img: NDArray, mask: NDArray) -> float:
    """Noise from horizontal neighbour differences inside ``mask`` (MAD, / sqrt 2)."""
    both = (mask[:, 1:] > 0) & (mask[:, :-1] > 0)
    d = (img[:, 1:].astype(np.float64) - img[:, :-1])[both]
    if d.size == 0:
        return 0.0
    return float(_MAD_TO_SIGMA * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def area_levels(img: NDArray, inner: NDArray, outer: NDArray
                ) -> tuple[float, float, float, float]:
    """``(a, b, s_a, s_b)``: bright level (median of the inside), dark level (mean outside),
    and their noise from neighbour differences, image units."""
    b = float(np.mean(img[outer > 0]))
    a = float(np.median(img[inner > 0]))
    return a, b, _robust_sigma(img, inner), _robust_sigma(img, outer)


def boundaries_uv(R: NDArray, cube, grid: PixelGrid,
                  t_xy: NDArray | None = None) -> NDArray[np.float64]:
    """The three sector boundaries of pose ``R`` as pixel-coordinate lines, shape (3, 3).

    World ``w = c0 + p (u - W/2, H/2 - v)``, so ``n . w = o`` is
    ``(n_x, -n_y) . (u, v) = (o - n . c0) / p + n_x W/2 - n_y H/2``.
    """
    p = grid.pixel_mm
    c0 = np.array([grid.center_x, grid.center_y])
    rows = []
    for line in dark_lines(R, cube, t_xy):
        n = line.normal
        o = (line.offset - float(n @ c0)) / p + n[0] * grid.width / 2.0 - n[1] * grid.height / 2.0
        rows.append((n[0], -n[1], o))
    return np.array(rows)


def _pieces(cu: NDArray, cv: NDArray, boundaries: NDArray | None, guard: float
            ) -> tuple[NDArray[np.bool_], NDArray[np.int_]]:
    """Kept pixels and their piece index (which side of every boundary)."""
    if boundaries is None or len(boundaries) == 0:
        return np.ones(cu.shape, bool), np.zeros(cu.shape, int)
    dist = cu[..., None] * boundaries[:, 0] + cv[..., None] * boundaries[:, 1] - boundaries[:, 2]
    keep = np.all(np.abs(dist) >= guard, axis=-1)
    code = np.sum((dist > 0) * (1 << np.arange(len(boundaries))), axis=-1)
    _, piece = np.unique(code, return_inverse=True)
    return keep, piece.reshape(cu.shape)


def _profile(s, wx, wy, sigma, shifts):
    """:func:`edge_profile`, or its weighted mean over the spectrum's shifted edges."""
    if shifts is None:
        return edge_profile(s, wx, wy, sigma)
    shift, weight = shifts
    F = np.zeros_like(s)
    dF = np.zeros_like(s)
    for d, w in zip(shift, weight, strict=True):
        Fi, dFi = edge_profile(s + d, wx, wy, sigma)
        F += w * Fi
        dF += w * dFi
    total = float(np.sum(weight))
    return F / total, dF / total


def fit_edge_sectors(uu, vv, vals, horizontal, line0, a, b, s_a, s_b, var_floor, sigma,
                     iterations, boundaries=None, shifts=None):
    """Fit one edge with one bright level per sector piece of its band.

    Same arguments and result as :func:`solver.measure.edges.fit_edge` (which gives the start),
    plus ``boundaries`` (see :class:`SectorLevels`) and ``shifts``: ``(shift (k,), weight
    (k,))`` of the edge over a spectrum (pixels outward; see ``SectorLevels.spread``). The
    result's covariance has the levels marginalised out.
    """
    cu = (uu + 0.5).ravel()
    cv = (vv + 0.5).ravel()
    y = np.asarray(vals, float).ravel()
    keep, piece = _pieces(cu, cv, boundaries, BOUNDARY_GUARD_PX + 3.0 * sigma)
    # Start: each piece's level from its pixels well inside the rough line (the hull's, good
    # to ~1 px), the values normalised by it, then the single-level fit (area method and
    # Gauss-Newton) of the normalised band: one level for all would move the start by up to
    # the level ratio times the band's width.
    deep = (line0[1] - (line0[0][0] * cu + line0[0][1] * cv)) > 2.0 + 3.0 * sigma
    lv0 = np.full(piece.max() + 1, a)
    for k in range(piece.max() + 1):
        sel = keep & deep & (piece == k)
        if np.count_nonzero(sel) >= MIN_PIECE_INSIDE_PX:
            lv0[k] = np.median(y[sel])
    c0 = np.where(keep, lv0[piece] - b, a - b)
    y_norm = np.where(keep, (y - b) / c0 * (a - b) + b, y).reshape(np.shape(vals))
    nn, o, _, _, _, _, _ = fit_edge(uu, vv, y_norm, horizontal, line0, a, b, s_a, s_b,
                                    var_floor, sigma, iterations)
    s0 = o - (nn[0] * cu + nn[1] * cv)  # positive inside
    inside = s0 > 1.0 + 3.0 * sigma
    counts = np.bincount(piece[keep & inside], minlength=piece.max() + 1)
    keep &= counts[piece] >= MIN_PIECE_INSIDE_PX
    if np.count_nonzero(keep) < 16:
        raise SolverError("an edge fit failed (too few pixels away from the sector boundaries)")
    cu, cv, y = cu[keep], cv[keep], y[keep]
    _, piece = np.unique(piece[keep], return_inverse=True)
    m_lv = int(piece.max()) + 1
    m = np.array([cu.mean(), cv.mean()])
    P = np.stack([cu - m[0], cv - m[1]], -1)
    alpha = float(np.arctan2(nn[1], nn[0]))
    delta = o - float(nn @ m)
    onehot = np.zeros((y.size, m_lv))
    onehot[np.arange(y.size), piece] = 1.0
    lv = np.array([np.median(y[(piece == k) & (s0[keep] > 1.0 + 3.0 * sigma)]) for k in
                   range(m_lv)])
    dvar = s_a * s_a - s_b * s_b

    def system(alpha: float, delta: float, lv: NDArray):
        nv = np.array([np.cos(alpha), np.sin(alpha)])
        tv = np.array([-np.sin(alpha), np.cos(alpha)])
        s = delta - P @ nv
        F, dF = _profile(s, abs(nv[0]), abs(nv[1]), sigma, shifts)
        c = lv[piece] - b
        r = y - (b + c * F)
        w = 1.0 / (np.maximum(s_b * s_b + dvar * np.clip(F, 0.0, 1.0), 0.0) + var_floor)
        J = np.column_stack([-c * dF * (P @ tv), c * dF, onehot * F[:, None]])
        return J, r, w, nv, tv

    for _ in range(iterations + 4):
        J, r, w, _, _ = system(alpha, delta, lv)
        Hm = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ r
        try:
            step = np.linalg.solve(Hm, g)
        except np.linalg.LinAlgError as exc:
            raise SolverError("an edge fit failed (degenerate edge)") from exc
        alpha += step[0]
        delta += step[1]
        lv = lv + step[2:]
        if max(abs(step[0]) * 100.0, abs(step[1])) < 1e-10:
            break
    J, r, w, nv, tv = system(alpha, delta, lv)
    Hm = (J * w[:, None]).T @ J
    cov_ad = np.linalg.inv(Hm)[:2, :2]
    chi2 = float(np.sum(w * r * r))
    o_new = delta + float(nv @ m)
    T = np.array([[1.0, 0.0], [float(tv @ m), 1.0]])
    cov = T @ cov_ad @ T.T
    t_along = P @ tv
    length = float(t_along.max() - t_along.min())
    return nv, o_new, cov, m + delta * nv, length, y.size, chi2


#: Pose -> boundaries -> edges passes after the first (per-edge level) one: the boundaries of
#: the first pass's pose are already within ~0.01 px of the true ones (its error is a few
#: arcsec), so one more pass fixes them; a second is a check that costs one more fit.
SECTOR_PASSES = 2


def measure_polygon_sectors(image: NDArray, grid: PixelGrid, cube, dark_frame=None,
                            blur_sigma_px: float = 0.0, quantization_step: float = 0.0,
                            t_xy=(0.0, 0.0), passes: int = SECTOR_PASSES,
                            spectrum: tuple | None = None, invert_kwargs: dict | None = None):
    """Measure with one level per sector: a first pass with one free level per edge, its
    pose (weighted least squares, :func:`solver.invert.invert_lines`), then ``passes`` passes
    with that pose's sector boundaries.

    Parameters
    ----------
    image, grid, dark_frame, blur_sigma_px, quantization_step
        As :func:`solver.measure.measure_polygon`.
    cube : CubeCorner
    t_xy : array_like or None
        Apex position (mm) or None to fit it.
    passes : int
        Passes with sector boundaries.
    spectrum : tuple (indices, weights) or None
        Glass index at each wavelength node and the nodes' weights: each edge's profile is
        then the weighted mean of its steps at those indices (:func:`spectrum_spread`).
    invert_kwargs : dict, optional
        More arguments of the inversions between passes (:func:`solver.invert.invert_lines`).

    Returns
    -------
    PolygonMeasurement
        Of the last pass (the first pass's when a pose cannot be found from it).
    """
    from solver.invert import invert_lines
    from solver.measure.measurement import measure_polygon
    from solver.solve import features_of

    m = measure_polygon(image, grid, dark_frame, blur_sigma_px, quantization_step,
                        sector_model=SectorLevels())
    for _ in range(passes):
        # No misfit check: the first pass's edges, split between sectors, fit worse than the
        # model says, but its pose is still close enough to place the boundaries.
        r = invert_lines(features_of([m]), cube, t_xy, scale_mm=grid.pixel_mm,
                         misfit_check=False, **(invert_kwargs or {}))
        if not bool(r.ok[0]):
            break
        t = r.t_xy[0] if t_xy is None else t_xy
        spread = None if spectrum is None else spectrum_spread(r.R[0], cube, grid, *spectrum,
                                                               t)
        model = SectorLevels(boundaries_uv(r.R[0], cube, grid, t), spread=spread)
        m = measure_polygon(image, grid, dark_frame, blur_sigma_px, quantization_step,
                            sector_model=model)
    return m


def spectrum_spread(R: NDArray, cube, grid: PixelGrid, indices, weights,
                    t_xy: NDArray | None = None) -> tuple:
    """``SectorLevels.spread`` of pose ``R``: the model lines at ``cube.n`` and how far each
    lies outward at each node's index, pixels."""
    from solver.forward import returned_polygon_batch

    ref = returned_polygon_batch(R, cube.l, cube.n, t_xy)
    ang = ref.line_angle[0]
    normals = np.stack([np.cos(ang), -np.sin(ang)], -1)  # world (x, y) -> pixel (u, v)
    table = np.zeros((len(ang), len(indices)))
    for i, n in enumerate(indices):
        b = returned_polygon_batch(R, cube.l, float(n), t_xy)
        d = np.abs(np.angle(np.exp(1j * (ang[:, None] - b.line_angle[0][None]))))
        j = np.argmin(np.where(np.isfinite(d), d, np.inf), axis=1)
        table[:, i] = (b.line_offset[0][j] - ref.line_offset[0]) / grid.pixel_mm
    ok = np.isfinite(ang) & np.all(np.isfinite(table), axis=1)
    return normals[ok], table[ok], np.asarray(weights, float)
