"""Weighted least-squares fit of a cut corner's image: outline pixels and dark bands.

Parameters ``(x, y, gamma, t_x, t_y)``: the tilt vector ``(x, y) = theta (cos phi, sin phi)``
(smooth at ``theta = 0``), the roll and the apex's world xy (mm), and the image's bright and
dark levels ``A``, ``B``. The pixel model is ``B + (A - B) c_i(pose)`` with ``c_i`` the exact
coverage of :func:`solver.outline.model.unit_image`, on the pixels within
:data:`RING_PX` of the measured outline (every pixel whose value the pose can move, with
fully lit and dark ones for the levels), less those a dark band covers. The noise model is
``var_i = s_B^2 + (s_A^2 - s_B^2) c_i`` (the levels' spreads, measured), at least the
quantisation's ``q^2 / 12``. With a chamfer the pixels about the measured dark bands are
fitted too (the model's strips): they alone fix the roll of a round cut. The bands' measured
centre lines (:func:`solver.edge_lines.bands.measure_bands`, ``(normal angle, offset)`` with
their covariances against :func:`solver.forward_lines.dark_lines`) start the roll
(:func:`scan_roll`) and may be added to the fit as residuals (``bands``). The solver fits the
band pixels instead: one image model, the bound's (:mod:`solver.crb_cut`), with the bands'
widths and depths known; on a noise-free render the lines' covariances come from the variance
floor and their small model errors outweighed the pixels (a 5-sigma pull, measured).
Derivatives are central differences of the model; Levenberg-Marquardt steps; the covariance is
the inverse of ``J^T W J`` (scaled by ``chi^2 / dof`` where that exceeds 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.forward_cut import returned_region
from solver.forward_geometry import entrance_geometry
from solver.forward_lines import dark_lines
from solver.outline.model import (
    SparsePixels,
    parts_coverage,
    pose_rotation,
    region_parts,
    unit_image,
)
from solver.pixel_grid import PixelGrid

#: Half-width of the fitted ring of pixels about the thresholded outline, pixels: the partial
#: pixels of a start within 2 px of the truth, and a pixel on each side for the levels.
RING_PX = 3
#: Central-difference steps: radians for ``x, y, gamma``; ``STEP * l`` mm for ``t``.
STEP = 1e-6
#: Largest Levenberg-Marquardt iterations; convergence when every step is below 1e-8 of the
#: parameter scale (radians, 2e-3 arcsec; ``t`` in units of ``l``). Forward differences in the
#: iterations, central ones for the covariance at the end.
ITERATIONS = 30
TOLERANCE = 1e-8
#: ... or below this fraction of its standard deviation (noisy images: what is left of the
#: linear convergence of the reweighted fit is far below the noise).
SIGMA_FRACTION = 0.01
#: Tilts of the coarse start scan, degrees (then 0.5 deg steps within 2.5 deg of the best).
START_THETAS_DEG = np.arange(0.0, 61.0, 5.0)


@dataclass(frozen=True)
class OutlineFit:
    """The fitted pose of one image.

    Attributes
    ----------
    params : ndarray (5,)
        ``x, y, gamma`` (radians), ``t_x, t_y`` (mm).
    free : ndarray of bool (5,)
        Which of them were fitted (``gamma`` is not where the roll is unobservable).
    cov : ndarray (5, 5)
        Covariance of ``params``; rows of fixed ones are zero.
    bright, dark : float
        Fitted levels ``A``, ``B``.
    chi2 : float
    dof : int
    residual_px : float
        RMS of the pixel residuals over ``A - B`` on the partial pixels (a coverage error,
        about the outline's displacement in pixels).
    n_pixels, n_bands : int
        Pixels and dark bands used.
    pieces : int
        Pieces (arcs, straight edges) of the fitted outline.
    """

    params: NDArray[np.float64]
    free: NDArray[np.bool_]
    cov: NDArray[np.float64]
    bright: float
    dark: float
    chi2: float
    dof: int
    residual_px: float
    n_pixels: int
    n_bands: int
    pieces: int


@dataclass(frozen=True)
class OutlineImage:
    """What the fit needs of the image: the ring pixels, their values, the levels' noise."""

    pix: SparsePixels
    values: NDArray[np.float64]
    centroid: NDArray[np.float64]
    cov_xy: NDArray[np.float64]
    area: float
    bright: float
    dark: float
    s_bright: float
    s_dark: float
    var_floor: float


def outline_image(img: NDArray, grid: PixelGrid, bands: NDArray | None = None,
                  quantization_step: float = 0.0, fit_bands: bool = False,
                  frame: bool = False) -> OutlineImage:
    """Threshold the region (halfway between the 1st and 99.5th percentiles), take its convex
    hull (dark bands cut it into pieces), its moments, levels and the ring of pixels.

    ``bands`` (H, W) marks the dark bands' pixels: left out of the bright level's estimate,
    and fitted with the ring (``fit_bands``) or left out of it. ``frame``: every pixel of the
    frame is fitted instead of the ring (the optics' model, :mod:`solver.outline.optics`,
    whose light's tails reach every pixel).

    Raises
    ------
    SolverError
        No region, or a region cut by the image border.
    """
    lo, hi = np.percentile(img, [1.0, 99.5])
    if not hi > lo:
        raise SolverError("no returned-light region: the image is uniform")
    mask = (img > 0.5 * (lo + hi)).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    big = [c for c in contours if cv2.contourArea(c) >= 16]
    if not big:
        raise SolverError("no returned-light region: no bright area")
    hull = cv2.convexHull(np.concatenate(big))
    H, W = img.shape
    bx, by, bw, bh = cv2.boundingRect(hull)
    if bx <= RING_PX or by <= RING_PX or bx + bw >= W - RING_PX or by + bh >= H - RING_PX:
        raise SolverError("the returned region is cut by the image border: the outline fit "
                          "of a cut corner needs the whole region")
    filled = np.zeros_like(mask)
    cv2.fillConvexPoly(filled, hull[:, 0, :].astype(np.int32), 1)
    k = np.ones((2 * RING_PX + 1,) * 2, np.uint8)
    ring = (cv2.dilate(filled, k) > 0) & ~(cv2.erode(filled, k) > 0)
    keep_out = np.zeros_like(ring) if bands is None else np.asarray(bands, bool)
    for size in (2 * RING_PX + 5, 2 * RING_PX + 1, 3):  # clear of the ring where it can be
        k2 = np.ones((size, size), np.uint8)
        inner = (cv2.erode(filled, k2) > 0) & ~keep_out
        outer = cv2.dilate(filled, k2) == 0
        if inner.sum() >= 16:
            break
    if inner.sum() < 16 or outer.sum() < 16:
        raise SolverError("no returned-light region: no clear bright and dark areas")
    a, s_a = float(np.mean(img[inner])), float(np.std(img[inner]))
    b, s_b = float(np.mean(img[outer])), float(np.std(img[outer]))
    if not a - b > 8.0 * max(s_a, s_b, 1e-12 * abs(a)):
        raise SolverError(f"too little contrast for the outline: {a - b:.3g}")
    vv, uu = np.nonzero(filled)
    xy = grid.pixel_to_world(np.stack([uu + 0.5, vv + 0.5], -1))
    centroid = xy.mean(axis=0)
    cov_xy = np.cov(xy.T) + np.eye(2) * grid.pixel_mm ** 2 / 12.0
    if frame:
        fitted = np.ones_like(ring)
    else:
        fitted = (ring | keep_out) if fit_bands else (ring & ~keep_out)
    pix = SparsePixels.of_mask(grid, fitted)
    floor = max(quantization_step ** 2 / 12.0, (1e-6 * (a - b)) ** 2)
    return OutlineImage(pix, img[pix.v, pix.u].astype(float), centroid, cov_xy,
                        len(uu) * grid.pixel_mm ** 2, a, b, s_a, s_b, floor)


def _moments(boundary: NDArray) -> tuple[NDArray, NDArray]:
    """Centroid and second central moments (2, 2) of a ccw polygon (per unit area)."""
    x, y = boundary[:, 0], boundary[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    c = x * yn - xn * y
    A = 0.5 * c.sum()
    cx = ((x + xn) * c).sum() / (6 * A)
    cy = ((y + yn) * c).sum() / (6 * A)
    sxx = ((x * x + x * xn + xn * xn) * c).sum() / (12 * A) - cx * cx
    syy = ((y * y + y * yn + yn * yn) * c).sum() / (12 * A) - cy * cy
    sxy = ((x * yn + 2 * x * y + 2 * xn * yn + xn * y) * c).sum() / (24 * A) - cx * cy
    return np.array([cx, cy]), np.array([[sxx, sxy], [sxy, syy]])


def start_tilt(oi: OutlineImage, cube: CubeCorner, gamma: float = 0.0) -> NDArray:
    """``(x, y, t_x, t_y)`` from the region's moments: its narrow axis is the tilt's azimuth
    (mod 180 deg), its moments along and across it give the tilt (a scan of the model's)."""
    lam, vec = np.linalg.eigh(oi.cov_xy)
    phi = float(np.arctan2(vec[1, 0], vec[0, 0]))
    u = vec[:, 0]

    def cost(theta_deg: float) -> float:
        R = pose_rotation(*(np.deg2rad(theta_deg) * np.array([np.cos(phi), np.sin(phi)])),
                          gamma)
        try:
            reg = returned_region(R, cube, None, 128)
        except (SolverError, ValueError):
            return np.inf
        _, m = _moments(reg.boundary)
        w = np.array([u @ m @ u, np.linalg.det(m) / (u @ m @ u)])
        return float(np.sum(np.log(w / np.array([lam[0], lam[1]])) ** 2))

    costs = [cost(t) for t in START_THETAS_DEG]
    best = float(START_THETAS_DEG[int(np.argmin(costs))])
    fine = best + np.arange(-2.5, 2.51, 0.5)
    fine = fine[fine >= 0]
    best = float(fine[int(np.argmin([cost(t) for t in fine]))])
    x, y = np.deg2rad(best) * np.array([np.cos(phi), np.sin(phi)])
    geo = entrance_geometry(pose_rotation(x, y, gamma), cube, None)
    return np.array([x, y, *(oi.centroid - geo.centroid)])


def _bands_residual(bands, R, cube, t) -> tuple[NDArray, NDArray]:
    """Whitened residuals of the measured bands' (angle, offset) against the model's lines."""
    model = dark_lines(R, cube, t)
    res = []
    for b in bands:
        d = [abs(np.angle(np.exp(2j * (b.angle - m.normal_angle)))) for m in model]
        m = model[int(np.argmin(d))]
        s = 1.0 if np.cos(b.angle - m.normal_angle) > 0 else -1.0
        r = np.array([np.angle(np.exp(2j * (b.angle - m.normal_angle))) / 2.0,
                      b.offset - s * m.offset])
        L = np.linalg.cholesky(np.linalg.inv(b.cov[:2, :2]))
        res.append(L.T @ r)
    return np.concatenate(res) if res else np.zeros(0)


class _Model:
    """The unit image and band residuals of parameters ``p``; the regions of the last few
    poses are kept, so that a step of the apex alone only shifts one
    (:func:`parts_coverage`)."""

    KEEP = 4

    def __init__(self, cube: CubeCorner, oi: OutlineImage, bands) -> None:
        self.cube, self.oi, self.bands = cube, oi, bands
        self.cache: dict = {}

    def __call__(self, p: NDArray) -> tuple[NDArray, NDArray]:
        R = pose_rotation(p[0], p[1], p[2])
        parts, t = self._kept(p, R)
        c = parts_coverage(*parts, self.oi.pix, p[3:5] - t)
        return c, _bands_residual(self.bands, R, self.cube, p[3:5])

    def _pose_data(self, R: NDArray, t: NDArray):
        """What is kept per rotation: the region's parts at apex ``t``."""
        return region_parts(R, t, self.cube)

    def _kept(self, p: NDArray, R: NDArray):
        """``(data, t)`` of the rotation of ``p``: kept from an earlier call (the apex ``t``
        it was made at), else made now at ``p``'s apex, the oldest of :data:`KEEP` dropped."""
        key = tuple(float(v) for v in p[:3])
        if key not in self.cache:
            if len(self.cache) >= self.KEEP:
                self.cache.pop(next(iter(self.cache)))
            t = np.array(p[3:5], float)
            self.cache[key] = (self._pose_data(R, t), t)
        return self.cache[key]


class _OpticsModel(_Model):
    """:class:`_Model` through the optics (:class:`solver.outline.optics.OpticsFrame`): the
    spectra of the last few rotations are kept, an apex step is their phase shift."""

    def __init__(self, cube: CubeCorner, oi: OutlineImage, bands, frame) -> None:
        super().__init__(cube, oi, bands)
        self.frame = frame

    def _pose_data(self, R: NDArray, t: NDArray):
        return self.frame.spectrum(R, t)

    def __call__(self, p: NDArray) -> tuple[NDArray, NDArray]:
        R = pose_rotation(p[0], p[1], p[2])
        spec, t = self._kept(p, R)
        img = self.frame.image(spec, p[3:5] - t)
        return img[self.oi.pix.v, self.oi.pix.u], _bands_residual(self.bands, R, self.cube,
                                                                  p[3:5])


def fit_outline(oi: OutlineImage, cube: CubeCorner, start: NDArray, free: NDArray,
                bands=(), iterations: int = ITERATIONS, strict: bool = True,
                optics=None) -> OutlineFit:
    """Levenberg-Marquardt from ``start`` (5,) over the ``free`` parameters and the levels.

    ``optics``: a :class:`solver.outline.optics.OpticsFrame`, whose image is the model (``oi``
    then holds the whole frame, ``outline_image(frame=True)``); None: the geometric coverage.

    Raises
    ------
    SolverError
        When the model has no returned light, or (``strict``) no convergence.
    """
    p = np.array(start, float)
    free = np.asarray(free, bool)
    idx = np.flatnonzero(free)
    steps = np.where(np.arange(5) < 3, STEP, STEP * cube.l)
    vals = oi.values
    a, b = oi.bright, oi.dark
    lam = 1e-3
    dvar = oi.s_bright ** 2 - oi.s_dark ** 2

    evaluate = _Model(cube, oi, bands) if optics is None else _OpticsModel(cube, oi, bands,
                                                                             optics)

    def cost_of(c, rb, a, b, w):
        r = vals - (b + (a - b) * c)
        return float(np.sum(w * r * r) + np.sum(rb * rb))

    def jacobian(q, c, rb, central):
        cols, bcols = [], []
        for i in idx:
            e = np.zeros(5)
            e[i] = steps[i]
            cp, rbp = evaluate(q + e)
            if central:
                cm, rbm = evaluate(q - e)
                h = 2 * steps[i]
            else:
                cm, rbm, h = c, rb, steps[i]
            cols.append((a - b) * (cp - cm) / h)
            bcols.append(-(rbp - rbm) / h)
        J = np.stack(cols + [c, 1.0 - c], -1)  # the pixel model's derivatives
        Jb = np.concatenate([np.stack(bcols, -1), np.zeros((len(rb), 2))], -1)
        return J, Jb

    c, rb = evaluate(p)
    converged = False
    for _ in range(iterations):
        w = 1.0 / np.maximum(oi.s_dark ** 2 + dvar * c, oi.var_floor)
        J, Jb = jacobian(p, c, rb, central=False)
        r = vals - (b + (a - b) * c)
        Hm = (J * w[:, None]).T @ J + Jb.T @ Jb
        g = (J * w[:, None]).T @ r - Jb.T @ rb
        cost = cost_of(c, rb, a, b, w)
        while True:
            try:
                step = np.linalg.solve(Hm + lam * np.diag(np.diag(Hm)), g)
            except np.linalg.LinAlgError as exc:
                raise SolverError("the outline fit is degenerate") from exc
            q = p.copy()
            q[idx] += step[:len(idx)]
            try:
                cq, rbq = evaluate(q)
            except SolverError:
                cq = None
            if cq is not None:
                a2, b2 = a + step[-2], b + step[-1]
                if cost_of(cq, rbq, a2, b2, w) <= cost:
                    p, c, rb, a, b = q, cq, rbq, a2, b2
                    lam = max(lam / 10.0, 1e-9)
                    break
            lam *= 10.0
            if lam > 1e8:
                break
        scale = np.where(idx < 3, 1.0, 1.0 / cube.l)
        with np.errstate(invalid="ignore"):
            sig = np.sqrt(np.abs(np.diag(np.linalg.pinv(Hm)))[:len(idx)])
        small = np.abs(step[:len(idx)]) < np.maximum(TOLERANCE / scale, SIGMA_FRACTION * sig)
        if lam > 1e8 or np.all(small):
            converged = True
            break
    if not converged and strict:
        raise SolverError("the outline fit did not converge")
    J, Jb = jacobian(p, c, rb, central=True)
    w = 1.0 / np.maximum(oi.s_dark ** 2 + dvar * c, oi.var_floor)
    r = vals - (b + (a - b) * c)
    chi2 = float(np.sum(w * r * r) + np.sum(rb * rb))
    dof = max(len(vals) + len(rb) - len(idx) - 2, 1)
    cov_f = np.linalg.inv((J * w[:, None]).T @ J + Jb.T @ Jb)[:len(idx), :len(idx)]
    cov_f *= max(1.0, chi2 / dof)
    cov = np.zeros((5, 5))
    cov[np.ix_(idx, idx)] = cov_f
    edge = 1e-9 if optics is None else 0.02  # blurred: the edges' ramps, not the tails
    partial = (c > edge) & (c < 1 - edge)
    res_px = float(np.sqrt(np.mean((r[partial] / (a - b)) ** 2))) if partial.any() else 0.0
    R = pose_rotation(p[0], p[1], p[2])
    pieces = len(returned_region(R, cube, p[3:5], 128).corners)
    return OutlineFit(p, free, cov, a, b, chi2, dof, res_px, len(vals), len(bands), pieces)


def scan_roll(oi: OutlineImage, cube: CubeCorner, p: NDArray, bands=(),
              gammas_deg: NDArray | None = None) -> float:
    """The roll (radians) of the lowest cost on a grid (default [-60, 60) deg, 4 deg steps)
    with the other parameters held: the bands' chi^2 when given, else the pixels' (levels by
    linear least squares)."""
    if gammas_deg is None:
        gammas_deg = np.arange(-60.0, 60.0, 4.0)
    costs = []
    for gd in gammas_deg:
        q = np.array(p, float)
        q[2] = np.deg2rad(gd)
        R = pose_rotation(q[0], q[1], q[2])
        try:
            if len(bands):
                costs.append(float(np.sum(_bands_residual(bands, R, cube, q[3:5]) ** 2)))
                continue
            c = unit_image(R, q[3:5], cube, oi.pix)
        except SolverError:
            costs.append(np.inf)
            continue
        X = np.stack([c, np.ones_like(c)], -1)
        coef, *_ = np.linalg.lstsq(X, oi.values, rcond=None)
        costs.append(float(np.sum((oi.values - X @ coef) ** 2)))
    return float(np.deg2rad(gammas_deg[int(np.argmin(costs))]))
