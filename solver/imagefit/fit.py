"""Whole-polygon fit of a diffraction-limited image: all edge lines and both levels at once.

Model: ``I = b + a S(lines)`` with ``S`` the unit polygon's image through the optics
(:class:`solver.imagefit.model.OpticalModel`), on every pixel of a region around the polygon
(its bounding box plus a margin). Parameters: the ``k`` lines' ``(normal angle, offset)``
(world frame, vertex ``i`` = line ``i`` meets line ``i + 1``) and ``a``, ``b``.
Levenberg-Marquardt on the weighted residuals, weights ``1 / var`` with the noise model
``var = s_b^2 + gain (I - b) + step^2 / 12`` (read plus shot noise, quantisation). The
Jacobian is analytic: the polygon transform's vertex derivatives times the vertices' line
derivatives (chain rule), through the same transfer and folding as the image. Each free line's
step is damped in the frame of its edge's midpoint; an opposite pair of edges shorter than
the blur resolves is fitted as cuts of the corners (:mod:`solver.imagefit.cuts`), its lines
marked unresolved (``resolved``) and left out of the inversion, and refitted as the
parallelogram of the other four lines where the cuts collapse. Converged when a step moves no
vertex by more than ``tol_px``.

Initial lines: :func:`solver.measure.measure_polygon` with a generous Gaussian blur, or,
when it fails, a threshold + convex hull (OpenCV). Noise: unless given, the initial
measurement's level spreads, then re-estimated once from the converged fit's residuals
(mean ``r^2`` over the dark and over the bright pixels: two equations for ``s_b^2`` and the
gain).

Covariance: the inverse Fisher matrix ``(J^T W J)^-1`` of all ``2 k + 2`` parameters. The
lines are correlated through their shared vertices (and the levels); each
:class:`~solver.measure.EdgeFit` carries its line's 2x2 marginal block (the exact marginal
covariance of that line, which is what :func:`solver.invert.invert_lines` consumes: it treats
lines as independent), and :attr:`OpticsPolygonMeasurement.line_cov_full` keeps the whole
``2 k x 2 k`` line block.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.errors import SolverError
from solver.imagefit.cuts import UNRESOLVED_FACTOR, LineParameters, unresolved_pair
from solver.imagefit.frame_cut import frame_cut, near_edges
from solver.imagefit.lines import ghost_part, intersect, polygon_tags
from solver.imagefit.model import OpticalModel, Transfer
from solver.imagefit.pixels import band_half, edge_band, outlier_pixels
from solver.imagefit.result import OpticsPolygonMeasurement, fit_result
from solver.imagefit.start import (  # noqa: F401  (importable from here as before)
    START_ANTIPARALLEL_TOL,
    _initial_hull,
    initial_lines,
)
from solver.measure import PolygonMeasurement
from solver.measure.measurement import image_on_grid
from solver.pixel_grid import PixelGrid

_DEBUG = bool(os.environ.get("IMAGEFIT_DEBUG"))
#: Default half-width of the fitted band around the polygon's boundary, pixels (plus five
#: PSF sigmas): the geometric edge model's band (solver.measure) is 4 px plus three sigmas.
DEFAULT_BAND_PX = 6.0


def measure_polygon_optics(
    image: ArrayLike,
    grid: PixelGrid,
    transfer: Transfer,
    cutoff: float,
    coherent: bool = False,
    fill: float = 1.0,
    quantization_step: float = 0.0,
    initial: PolygonMeasurement | tuple | None = None,
    noise: tuple[float, float] | None = None,
    margin_px: int | None = None,
    pad_px: int | None = None,
    strips: Sequence[tuple[ArrayLike, Transfer]] | None = None,
    max_iter: int = 20,
    tol_px: float = 1e-4,
    band_px: float | None = DEFAULT_BAND_PX,
    ghost_shift: ArrayLike | None = None,
    ghost_level: float = 0.0,
    defocus=None,
) -> OpticsPolygonMeasurement:
    """Measure the returned-light polygon by fitting the whole polygon through the optics.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Pixel values (dark background, bright polygon).
    grid : PixelGrid
    transfer : callable
        ``transfer(fx, fy)`` (world frequencies, cycles/mm): OTF, or the amplitude transfer
        with ``coherent``.
    cutoff : float
        Cycles/mm beyond which ``transfer`` is zero.
    coherent : bool
    fill : float
        Pixel fill factor (active square of side ``sqrt(fill) p``).
    quantization_step : float
        Step of the pixel values; adds ``step^2 / 12`` to the variance.
    initial : PolygonMeasurement or tuple, optional
        Start from these lines and levels (a tuple from :func:`initial_lines`; else
        measured, see the module docstring).
    noise : (float, float), optional
        ``(s_b, gain)``: dark noise sigma and shot-noise gain (variance per unit of
        ``I - b``), image units. Default: estimated from the image.
    margin_px : int, optional
        Pixels around the polygon's bounding box in the fit (default ``16 / (cutoff p)`` for
        the incoherent cutoff, at least 16).
    pad_px : int, optional
        Padding of the model's periodic window (see :class:`OpticalModel`).
    strips : sequence of (vertices, transfer), optional
        Space-variant transfer (see :class:`OpticalModel`).
    band_px : float or None
        Fit only the pixels within this many pixels, plus five Gaussian-equivalent sigmas of
        the PSF, of the initial polygon's boundary (None: every pixel of the region). The
        model still holds the whole polygon, so the long tails of every edge are in it; the
        band keeps light the model does not describe (the ghost returns of an uncoated
        entrance face, T^2 R^2 ~ 0.2 % of the level, whose own edges cross the polygon) out
        of the fit except where it meets an edge band.
    ghost_shift, ghost_level : array_like (2,) and float, optional
        Model the first ghost return ``H  (H + ghost_shift)`` (world mm) at the relative
        irradiance ``ghost_level`` (:func:`solver.imagefit.ghost.first_ghost`). Incoherent:
        fixed weight ``g``. Coherent: two more parameters, ``u`` and ``v`` of
        ``|E_H + u E_G|^2 + v |E_G|^2`` (:meth:`OpticalModel.unit_image`; start ``u = 0``,
        ``v = g``): the ghost's field ``c E_G`` interferes with a phase, a path difference that
        no pose estimate gives precisely enough. No ghost where the region is empty.
    defocus : solver.imagefit.defocus.FaceDefocus, optional
        The tilted face's depth (incoherent light; :class:`OpticalModel`). Its
        ``line_depths`` follow the lines in ascending angle order.
    max_iter : int
        Levenberg-Marquardt iterations at most.
    tol_px : float
        Converged when no vertex moves more than this (pixels) in a step.

    Raises
    ------
    SolverError
        Bad input, no polygon, or the fit does not converge.
    """
    args = dict(coherent=coherent, fill=fill, quantization_step=quantization_step, noise=noise,
                margin_px=margin_px, pad_px=pad_px, strips=strips, max_iter=max_iter,
                tol_px=tol_px, band_px=band_px, ghost_shift=ghost_shift,
                ghost_level=ghost_level, defocus=defocus)
    try:
        return _fit(image, grid, transfer, cutoff, initial, **args)
    except _Parallelogram as exc:  # the short pair is no cut: the four other lines
        return _fit(image, grid, transfer, cutoff, exc.start, **args)


#: Largest standard error of a cut coordinate (``log`` of a cut vertex's distance from the
#: corner, :mod:`solver.imagefit.cuts`) for the cut to stand: beyond it the image does not tell
#: the cut from a sharp corner (measured: 0.01 to 0.03 for cuts of 2.3 to 3.8 px, 0.45 for
#: 0.8 px, in the benchmark's images), and the fit goes on as a parallelogram.
CUT_SIGMA_MAX = 1.0


class _Parallelogram(SolverError):
    """The short pair fitted as cuts collapsed (or is not measured): refit the four lines."""

    def __init__(self, start: tuple) -> None:
        super().__init__("the short edges' cuts collapse")
        self.start = start


def _cuts_measured(Hm: NDArray, M: NDArray, par: LineParameters) -> bool:
    """Whether every cut coordinate's standard error is below :data:`CUT_SIGMA_MAX`."""
    try:
        cq = np.linalg.inv(M.T @ Hm @ M)
    except np.linalg.LinAlgError:
        return False
    sel = np.ravel([[2 * i, 2 * i + 1] for i in par.cuts])
    var = np.diag(cq)[sel]
    return bool(np.all(np.isfinite(var)) and np.all(var < CUT_SIGMA_MAX**2))


def _fit(image, grid, transfer, cutoff, initial, coherent, fill, quantization_step, noise,
         margin_px, pad_px, strips, max_iter, tol_px, band_px, ghost_shift, ghost_level,
         defocus) -> OpticsPolygonMeasurement:
    """:func:`measure_polygon_optics` from one start (raises :class:`_Parallelogram`)."""
    img = image_on_grid(image, grid)
    H, W = img.shape
    img = img.astype(np.float64)
    if not np.all(np.isfinite(img)):
        raise SolverError("image has non-finite pixel values (NaN or inf)")
    p = grid.pixel_mm
    cutoff_inc = 2.0 * cutoff if coherent else cutoff
    if isinstance(initial, tuple):
        ang, off, a, b, s_d, s_a = initial
    elif initial is not None:
        ang, off = initial.line_angles, initial.line_offsets
        a, b = initial.bright - initial.dark, initial.dark
        s_d, s_a = initial.noise_dark, initial.noise_bright
    else:
        ang, off, a, b, s_d, s_a = initial_lines(img, grid, cutoff_inc)
    order = np.argsort(np.mod(ang, 2 * np.pi))
    ang, off = np.asarray(ang, float)[order], np.asarray(off, float)[order]
    k = len(ang)
    if k not in (4, 6):
        raise SolverError(f"the initial polygon has {k} edges, not 4 or 6")
    contrast0 = abs(a)
    if noise is None:
        s_b2 = s_d * s_d
        gain = max(s_a * s_a - s_d * s_d, 0.0) / max(contrast0, 1e-300)
    else:
        s_b2, gain = float(noise[0]) ** 2, float(noise[1])
    tags = polygon_tags(k)
    verts, _ = intersect(ang, off, tags, k)
    uv = grid.world_to_pixel(verts)
    margin = margin_px if margin_px is not None else max(16, int(np.ceil(16.0 / (cutoff_inc * p))))
    u0 = max(int(np.floor(uv[:, 0].min())) - margin, 0)
    v0 = max(int(np.floor(uv[:, 1].min())) - margin, 0)
    u1 = min(int(np.ceil(uv[:, 0].max())) + margin, W)
    v1 = min(int(np.ceil(uv[:, 1].max())) + margin, H)
    region = (u0, v0, u1 - u0, v1 - v0)
    if ghost_shift is not None and (ghost_level <= 0 or ghost_part(ang, off, ghost_shift) is None):
        ghost_shift = None  # no ghost light, or the region is empty
    # A polygon cut by the image border (solver.imagefit.frame_cut): the lines the frame
    # shows are fitted, the others held; the model polygon is clipped to its window.
    resolve_mm = UNRESOLVED_FACTOR * max(2.0 / cutoff_inc, p)
    cut = frame_cut(ang, off, grid, resolve_mm)
    if cut is not None and cut.n_visible < 3:
        raise SolverError(f"the polygon is cut by the image border: {cut.n_visible} of its "
                          f"{k} edges show in the frame (3 needed): enlarge or re-centre it")
    model = OpticalModel(grid, region, transfer, cutoff, coherent, fill, pad_px, strips,
                         ghost_shift, defocus, clip=cut is not None)
    band = edge_band(grid, region, ang, off, band_px, cutoff_inc) > 0
    if cut is not None:  # the held lines' blur carries the start's error: left out
        band &= ~near_edges(grid, region, verts, ~cut.visible,
                            band_half(grid, band_px or 0.0, cutoff_inc))
    inband = np.flatnonzero(band)
    band_uv = np.stack(np.divmod(inband, u1 - u0), -1)  # (row, column) in the region
    y = img[v0:v1, u0:u1].ravel()[inband]  # only the band's pixels enter the fit
    var_q = quantization_step**2 / 12.0
    n_c = 2 if (coherent and ghost_shift is not None) else 0
    P = 2 * k + 2 + n_c
    ia, ib = 2 * k, 2 * k + 1  # the levels' indices; then Re c, Im c (coherent ghost)

    def ghost_weight(th):
        if ghost_shift is None:
            return 0.0
        return (th[ib + 1], th[ib + 2]) if n_c else float(ghost_level)

    def evaluate(th, jac):
        out = model.unit_image(th[0:2 * k:2], th[1:2 * k:2], jac=jac, ghost=ghost_weight(th))
        S, dS = out if jac else (out, None)
        return S.ravel()[inband], (None if dS is None else
                                   dS.reshape(2 * k + n_c, -1)[:, inband])

    def weights(S, th):
        level = np.maximum(th[2 * k] * S, 0.0)
        floor = (1e-6 * abs(th[2 * k])) ** 2
        return keep / (s_b2 + gain * level + var_q + floor)

    def normal(th, S, dS):
        J = np.empty((P, S.size))
        J[:2 * k] = th[ia] * dS[:2 * k]
        J[ia] = S
        J[ib] = 1.0
        if n_c:
            J[ib + 1:] = th[ia] * dS[2 * k:]
        w = weights(S, th)
        r = y - th[2 * k + 1] - th[2 * k] * S
        Jw = J * w
        return Jw @ J.T, Jw @ r, float(np.sum(w * r * r)), r

    th = np.empty(P)
    th[0:2 * k:2], th[1:2 * k:2], th[2 * k], th[2 * k + 1] = ang, off, a, b
    if n_c:  # the ghost's intensity added (no interference): in focus (u, v) = (0, g); the
        # defocused coherent model's c = u + i w has intensity |c|^2, so there w = sqrt(g)
        w0 = np.sqrt(ghost_level) if coherent and defocus is not None else ghost_level
        th[ib + 1:] = 0.0, w0
    # An opposite pair of edges shorter than the blur resolves (UNRESOLVED_FACTOR times
    # max(lambda / NA, p)) is fitted as two cuts of the parallelogram's corners
    # (solver.imagefit.cuts); their lines are nuisance parameters, left out of the inversion.
    pair = unresolved_pair(verts, resolve_mm)
    if pair is not None and cut is not None and not cut.visible[[pair, pair + k // 2]].all():
        pair = None  # a held line is no cut's
    par = LineParameters(k, [] if pair is None else [pair, pair + k // 2], p)
    q = par.from_model(th)
    if not np.all(np.isfinite(q)):  # not a cut of the corners (a bad start): free lines
        par = LineParameters(k, [], p)
        q = th.copy()
    start4 = (np.delete(ang, par.cuts), np.delete(off, par.cuts), a, b, s_d, s_a)
    th, M = par.to_model(q)
    verts_th = verts
    # The fitted parameters (the held lines' two slots are not).
    free = np.ones(P, bool)
    if cut is not None:
        hidden = np.flatnonzero(~cut.visible)
        free[2 * hidden] = free[2 * hidden + 1] = False
    lam = 1e-4
    it = 0
    re_noise = noise is None
    first_stage = True
    keep = np.ones(y.size)  # 0 for the outliers (light the model does not hold)
    outliers_done = False
    S, dS = evaluate(th, True)
    Hm, g, chi2, r = normal(th, S, dS)
    while True:
        converged = False
        while it < max_iter:
            it += 1
            # The step in the fit's parameters q, damped in the frame of each line's midpoint.
            frame = par.damping_frame(th, verts_th)
            T = M @ frame
            Hq, gq = (T.T @ Hm @ T)[np.ix_(free, free)], (T.T @ g)[free]
            step = np.zeros(P)
            try:
                step[free] = np.linalg.solve(Hq + lam * np.diag(np.diag(Hq)), gq)
            except np.linalg.LinAlgError as exc:
                if first_stage and par.cuts:  # a collapsed cut: the parallelogram
                    raise _Parallelogram(start4) from exc
                raise SolverError("the polygon fit is degenerate") from exc
            trial_q = q + frame @ step
            try:
                trial, M_t = par.to_model(trial_q)
                # The trial image alone (no derivatives): a rejected step costs one image.
                S_t, _ = evaluate(trial, False)
            except SolverError:  # a step out of the convex polygons (parallel edges): rejected
                lam *= 10.0
                continue
            w_t = weights(S, th)  # same weights for the comparison
            r_t = y - trial[ib] - trial[ia] * S_t
            chi_t = float(np.sum(w_t * r_t * r_t))
            chi_old = float(np.sum(w_t * r * r))
            # How far the polygon moves: its vertices' displacement (each line is fixed by its
            # two vertices; a short edge's angle may swing while its vertices hardly move).
            try:
                v_t, _ = intersect(trial[0:2 * k:2], trial[1:2 * k:2], tags, k)
                move = float(np.max(np.abs(v_t - verts_th)))
            except SolverError:
                move = np.inf
            small = move < tol_px * p
            if _DEBUG:
                print("LM", it, chi_old, chi_t, lam, move / p)
            if chi_t <= chi_old:
                th, S, q, M = trial, S_t, trial_q, M_t
                verts_th = v_t
                lam = max(lam / 10.0, 1e-9)
                if not small:
                    S, dS = evaluate(th, True)
                # A step below the tolerance keeps the derivatives of the point before it
                # (they differ by O(tol) relative: nothing in the covariance).
                Hm, g, chi2, r = normal(th, S, dS)
                if small:
                    converged = True
                    break
            else:
                lam *= 10.0
                if small:
                    converged = True
                    break
        if first_stage and par.cuts and not (converged and _cuts_measured(Hm, M, par)):
            raise _Parallelogram(start4)
        if not converged and first_stage:
            raise SolverError(f"the polygon fit did not converge in {max_iter} iterations")
        # The later stages (new noise weights, outliers left out) start at a converged point:
        # five more iterations refine it; where they do not reach the tolerance (slow, linear
        # convergence with the defocus model's approximate line derivatives) the last accepted
        # point stands.
        first_stage = False
        if re_noise:
            # Noise from the residuals, E[r^2] = s_b^2 + gain * a S (+ quantisation), averaged
            # over the dark pixels (a S < 2 % of a) and over the bright ones (> 98 %): two
            # equations for s_b^2 and the gain.
            level = th[ia] * S
            r2 = r * r - var_q
            dark_px = (level < 0.02 * th[ia]) & (keep > 0)
            bright_px = (level > 0.98 * th[ia]) & (keep > 0)
            if dark_px.sum() >= 50 and bright_px.sum() >= 50:
                ld, lb = float(np.mean(level[dark_px])), float(np.mean(level[bright_px]))
                md, mb = float(np.mean(r2[dark_px])), float(np.mean(r2[bright_px]))
                gain = max((mb - md) / (lb - ld), 0.0)
                s_b2 = max(md - gain * ld, 0.0)
            re_noise = False
        elif not outliers_done:
            outliers_done = True
            bad = outlier_pixels(r, weights(S, th), th[ia], keep, band_uv, (v1 - v0, u1 - u0))
            if not bad.any():
                break
            keep[bad] = 0.0
        else:
            break
        Hm, g, chi2, r = normal(th, S, dS)
        max_iter = it + 5
    cov = np.zeros((P, P))
    cov[np.ix_(free, free)] = np.linalg.inv(Hm[np.ix_(free, free)])
    ghost = None
    if ghost_shift is not None:
        ghost = (float(th[ib + 1]), float(th[ib + 2])) if n_c else float(ghost_level)
    resolved = np.array([i not in par.cuts for i in range(k)])
    return fit_result(th, cov, chi2, inband[keep > 0], it, region, S[keep > 0], r[keep > 0], grid,
                   s_b2, gain, var_q, k, ghost, n_c, resolved, cut)
