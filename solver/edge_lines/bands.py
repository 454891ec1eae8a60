"""The three dark bands of a chamfered corner in an image, fitted sub-pixel.

Each chamfered dihedral edge darkens one strip of the returned region, a band of width
``2 h`` about a line through the centroid (:mod:`solver.forward_lines`); the band's centre
line is the edge's line of the seed's first approach (:mod:`solver.edge_lines`).

Method (docs/edge_lines.md, section 7)
--------------------------------------
1. Region: a threshold halfway between the 1st and 99.5th percentiles; the returned region
   is the convex hull of every bright piece (the bands cut it into up to six); its area
   centroid is the start point of the three lines. Levels: the bright level ``a`` and noise
   from the hull's bright pixels away from the threshold edges, the dark level ``b`` from
   outside the dilated hull.
2. Angles: a darkness-weighted histogram (0.25 deg bins) of the azimuths, about the start
   point, of the hull's interior pixels; its three peaks (at least 6 deg apart) start the
   three lines.
3. Fit of each band on the pixels within ``h + 4 px (+ 3 blur sigmas)`` of its line, at
   least 2 px (+ 3 sigmas) inside the hull and clear of the other two bands: Gauss-Newton on
   ``(angle, offset, h, a, c)`` of the pixel-integrated strip
   ``I = a - c (F(h - s) - F(-h - s))``, ``s`` the signed distance from the centre line and
   ``F`` the box pixel's edge profile of :func:`solver.measure.edge_profile` (optionally
   blurred by a Gaussian), or with ``esf`` a pixel-integrated edge spread of the optics
   (:meth:`solver.optics.EdgeSpread.pixel`, a box of one pitch across the line) — the
   strip is the difference of two edge spreads. ``h`` is fitted or given; the levels are
   fitted (``a``, ``c``) or fixed at the region's. Weights from the noise model
   ``var = s_b^2 + (s_a^2 - s_b^2) (I - b) / (a - b) + floor``; the covariance is the
   inverse Fisher matrix of the fit.

Lengths are mm in the world frame; angles radians.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError
from solver.measure import edge_profile
from solver.pixel_grid import PixelGrid

#: Pixels on each side of a band fitted (plus three blur sigmas).
BAND_MARGIN_PX = 4.0
#: Clearance (pixels, plus three blur sigmas) of fitted pixels from the region's boundary.
REGION_CLEARANCE_PX = 2.0
#: Smallest angle between two bands' peaks, degrees.
MIN_BAND_SEPARATION_DEG = 6.0
#: Pixels a band's exclusion strip (:meth:`BandMeasurement.exclusion_mask`) reaches past the
#: band's edges (plus three blur sigmas): a pixel's half-diagonal and a margin.
EXCLUSION_MARGIN_PX = 1.5


class PixelESF(Protocol):
    """A pixel-integrated edge spread (x in mm, bright side x > 0): ``EdgeSpread``."""

    def pixel(self, x: NDArray, pitch: float, fill_factor: float = 1.0) -> NDArray: ...

    def pixel_derivative(self, x: NDArray, pitch: float,
                         fill_factor: float = 1.0) -> NDArray: ...


@dataclass(frozen=True)
class BandFit:
    """One measured dark band: ``|normal . w - offset| < half_width`` (world, mm).

    Attributes
    ----------
    angle : float
        Azimuth of the centre line's normal, radians in [0, pi).
    offset : float
        ``(cos angle, sin angle) . w = offset`` on the centre line, mm.
    half_width : float
        Half the band's width, mm.
    cov : ndarray, shape (3, 3)
        Covariance of ``(angle, offset, half_width)`` (rad, mm), inverse Fisher matrix.
    bright, contrast : float
        Fitted bright level and depth of the band, image units.
    n_pixels : int
    chi2 : float
        Weighted squared residual sum (``n_pixels - 5`` degrees of freedom when all fitted).
    """

    angle: float
    offset: float
    half_width: float
    cov: NDArray[np.float64]
    bright: float
    contrast: float
    n_pixels: int
    chi2: float

    @property
    def line_angle(self) -> float:
        """Direction of the centre line, radians in [-pi/2, pi/2) (the edge-line solver's)."""
        return float(np.mod(self.angle + 0.5 * np.pi + 0.5 * np.pi, np.pi) - 0.5 * np.pi)

    @property
    def normal(self) -> NDArray[np.float64]:
        """Unit normal of the centre line."""
        return np.array([np.cos(self.angle), np.sin(self.angle)])


@dataclass(frozen=True)
class BandMeasurement:
    """The three dark bands of one image and the region they cross.

    Attributes
    ----------
    bands : list of BandFit
        Three, by increasing normal angle.
    centroid : ndarray, shape (2,)
        Least-squares intersection of the three centre lines (weighted by their offset
        variances), mm.
    hull_uv : ndarray, shape (k, 2)
        Convex hull of the returned region, continuous pixel coordinates (u, v).
    grid : PixelGrid
    blur_sigma_px : float
    bright, dark : float
        The region's levels, image units.
    """

    bands: list[BandFit]
    centroid: NDArray[np.float64]
    hull_uv: NDArray[np.float64]
    grid: PixelGrid
    blur_sigma_px: float
    bright: float
    dark: float

    @property
    def line_angles(self) -> NDArray[np.float64]:
        """Directions of the three centre lines, radians in [-pi/2, pi/2)."""
        return np.array([b.line_angle for b in self.bands])

    def exclusion_mask(self, margin_px: float = EXCLUSION_MARGIN_PX,
                       inset_px: int = 0) -> NDArray[np.bool_]:
        """Pixels (H, W) within ``half_width + margin (+ 3 blur sigmas)`` of a band's centre
        line and inside the region's hull: what the polygon's edge fits must leave out
        (:func:`solver.measure.measure_polygon`'s ``exclude``). ``inset_px`` > 0 keeps only
        pixels that far inside the hull (its raster includes the boundary's pixels, up to a
        pixel outside the lit region): what may be filled in to find the region
        (``fill``) without pushing its outline out where a band meets an edge."""
        g = self.grid
        x, y = g.pixel_centers()
        inside = np.zeros((g.height, g.width), np.uint8)
        cv2.fillConvexPoly(inside, np.round(self.hull_uv - 0.5).astype(np.int32), 1)
        if inset_px > 0:
            inside = cv2.erode(inside, np.ones((2 * inset_px + 1,) * 2, np.uint8))
        out = np.zeros((g.height, g.width), bool)
        reach = (margin_px + 3.0 * self.blur_sigma_px) * g.pixel_mm
        for b in self.bands:
            d = np.abs(np.cos(b.angle) * x[None, :] + np.sin(b.angle) * y[:, None] - b.offset)
            out |= d < b.half_width + reach
        return out & (inside > 0)


def _region(img: NDArray, blur_sigma_px: float):
    """Threshold, hull (u, v), filled interior mask, levels ``a, b, s_a, s_b``."""
    lo, hi = np.percentile(img[:: max(1, img.shape[0] // 256), :: max(1, img.shape[1] // 256)],
                           [1.0, 99.5])
    if not hi > lo:
        raise SolverError("no returned-light region: the image is uniform")
    thr = 0.5 * (lo + hi)
    mask = (img > thr).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    big = [c for c in contours if cv2.contourArea(c) >= 16]
    if not big:
        raise SolverError("no returned-light region: no bright area")
    hull = cv2.convexHull(np.concatenate(big))[:, 0, :]
    H, W = img.shape
    x, y, w, h = cv2.boundingRect(hull)
    if x <= 0 or y <= 0 or x + w >= W or y + h >= H:
        raise SolverError("the returned region is cut by the image border: the bands need the "
                          "whole region")
    filled = np.zeros_like(mask)
    cv2.fillConvexPoly(filled, hull.astype(np.int32), 1)
    reach = int(BAND_MARGIN_PX + np.ceil(4.0 * blur_sigma_px))
    kernel = np.ones((2 * reach + 3,) * 2, np.uint8)
    inner = cv2.erode(mask, kernel) > 0
    outer = cv2.dilate(filled, kernel) == 0
    if inner.sum() < 16 or outer.sum() < 16:
        raise SolverError("no returned-light region: no clear bright and dark areas")
    a, s_a = float(img[inner].mean()), float(img[inner].std())
    b, s_b = float(img[outer].mean()), float(img[outer].std())
    if not a - b > 8.0 * max(s_a, s_b, 1e-12 * abs(a)):
        raise SolverError(f"too little contrast for the dark bands: {a - b:.3g}")
    return hull.astype(float) + 0.5, filled > 0, a, b, s_a, s_b


def _start_angles(img, interior, centre_uv, a, b, min_r_px):
    """Three line directions (radians, in the world frame) from the darkness histogram."""
    vv, uu = np.nonzero(interior)
    dark = np.clip((a - img[vv, uu]) / (a - b), 0.0, 1.0)
    dx, dy = uu + 0.5 - centre_uv[0], -(vv + 0.5 - centre_uv[1])
    r = np.hypot(dx, dy)
    keep = (r > min_r_px) & (dark > 0.05)
    ang = np.mod(np.arctan2(dy[keep], dx[keep]), np.pi)
    bins = 720
    hist = np.bincount((ang / np.pi * bins).astype(int) % bins, weights=dark[keep],
                       minlength=bins)
    k = np.exp(-0.5 * (np.arange(-8, 9) / 2.0) ** 2)
    smooth = np.real(np.fft.ifft(np.fft.fft(hist) * np.fft.fft(np.roll(
        np.pad(k, (0, bins - k.size)), -8))))
    peaks = []
    sep = int(round(MIN_BAND_SEPARATION_DEG / 180.0 * bins))
    work = smooth.copy()
    for _ in range(3):
        i = int(np.argmax(work))
        if work[i] <= 0.05 * smooth.max():
            raise SolverError("fewer than three dark bands in the returned region (is the "
                              "corner chamfered?)")
        peaks.append((i + 0.5) * np.pi / bins)
        idx = (np.arange(i - sep, i + sep + 1)) % bins
        work[idx] = -np.inf
    return np.array(peaks)


def _strip(s, h, wx, wy, sigma, esf, pitch):
    """Fraction of the pixel at signed distance ``s`` (px) in the strip ``|x| < h`` (px),
    and its derivatives in ``s`` and ``h``."""
    if esf is None:
        F1, f1 = edge_profile(h - s, wx, wy, sigma)
        F2, f2 = edge_profile(-h - s, wx, wy, sigma)
    else:
        F1, f1 = esf.pixel((h - s) * pitch, pitch), esf.pixel_derivative((h - s) * pitch,
                                                                         pitch) * pitch
        F2, f2 = esf.pixel((-h - s) * pitch, pitch), esf.pixel_derivative((-h - s) * pitch,
                                                                          pitch) * pitch
    return F1 - F2, -f1 + f2, f1 + f2


def fit_band(P, vals, alpha, h, a, c, s_a, s_b, var_floor, sigma=0.0, esf=None, pitch=1.0,
             fit_width=True, fit_levels=True, iterations=30):
    """Gauss-Newton fit of one band to pixel centres ``P`` (N, 2; pixels, world axes, about
    the band's reference point) and values ``vals``.

    Returns ``alpha, delta, h, a, c, cov (5x5 or smaller, order alpha, delta, h, a, c), chi2``
    with ``delta`` and ``h`` in pixels; the centre line is ``n(alpha) . P = delta``.
    """
    delta = 0.0
    free = [True, True, fit_width, fit_levels, fit_levels]
    dvar = s_a * s_a - s_b * s_b
    done = False
    for it in range(iterations + 1):
        nn = np.array([np.cos(alpha), np.sin(alpha)])
        tn = np.array([-np.sin(alpha), np.cos(alpha)])
        s = P @ nn - delta
        D, dDs, dDh = _strip(s, h, abs(nn[0]), abs(nn[1]), sigma, esf, pitch)
        model = a - c * D
        var = np.maximum(s_b * s_b + dvar * np.clip(1.0 - D, 0.0, 1.0), 0.0) + var_floor
        w = 1.0 / var
        r = vals - model
        J = np.stack([-c * dDs * (P @ tn), c * dDs, -c * dDh, np.ones_like(D), -D], -1)
        J = J[:, free]
        Hm = (J * w[:, None]).T @ J
        if it == iterations or done:
            break
        try:
            step = np.linalg.solve(Hm, (J * w[:, None]).T @ r)
        except np.linalg.LinAlgError as exc:
            raise SolverError("a band fit failed (degenerate band)") from exc
        full = np.zeros(5)
        full[free] = step
        alpha += full[0]
        delta += full[1]
        h = max(h + full[2], 0.05)
        a += full[3]
        c += full[4]
        done = max(abs(full[0]) * 100.0, abs(full[1]), abs(full[2])) < 1e-11
    cov = np.linalg.inv(Hm)
    return alpha, delta, h, a, c, cov, float(np.sum(w * r * r)), free


def measure_bands(image: NDArray, grid: PixelGrid, half_width_mm: float | None = None,
                  blur_sigma_px: float = 0.0, esf: PixelESF | None = None,
                  quantization_step: float = 0.0, fit_levels: bool = True,
                  half_widths_mm: NDArray | None = None) -> BandMeasurement:
    """Find and fit the three dark bands of a chamfered corner's image.

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Pixel values (dark frame already subtracted).
    grid : PixelGrid
    half_width_mm : float, optional
        Start of every band's half-width, mm; fitted when ``half_widths_mm`` is not given
        (default start: from the band's darkness).
    blur_sigma_px : float
        Gaussian blur of the box-pixel model, pixels.
    esf : EdgeSpread, optional
        Pixel-integrated edge spread of the optics instead of the box-pixel model.
    quantization_step : float
        Step of the pixel values (adds ``step^2 / 12`` to the variance).
    fit_levels : bool
        Fit each band's bright level and depth (else the region's levels).
    half_widths_mm : array_like, shape (3,), optional
        Known half-widths (the model's, :func:`solver.forward_lines.dark_lines`), by
        increasing normal angle: then not fitted.

    Raises
    ------
    SolverError
        No region, region cut by the border, too little contrast, fewer than three bands.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.shape != (grid.height, grid.width):
        raise SolverError(f"image shape {img.shape} differs from the grid's "
                          f"{(grid.height, grid.width)}")
    if not np.all(np.isfinite(img)):
        raise SolverError("image has non-finite pixel values (NaN or inf)")
    hull, filled, a, b, s_a, s_b = _region(img.astype(np.float32), blur_sigma_px)
    p = grid.pixel_mm
    mom = cv2.moments(hull.astype(np.float32))
    centre_uv = np.array([mom["m10"] / mom["m00"], mom["m01"] / mom["m00"]])
    clear = int(np.ceil(REGION_CLEARANCE_PX + 3.0 * blur_sigma_px))
    interior = cv2.erode(filled.astype(np.uint8), np.ones((2 * clear + 1,) * 2, np.uint8)) > 0
    hw0 = None if half_width_mm is None else half_width_mm / p
    dirs = _start_angles(img, interior, centre_uv, a, b, 3.0 * (hw0 or 4.0) + 10.0)
    normals = np.mod(dirs + 0.5 * np.pi, np.pi)
    c_uv = centre_uv
    # Pixel centres in world-axis pixel units about the start point.
    vv, uu = np.nonzero(interior)
    X = np.stack([uu + 0.5 - c_uv[0], -(vv + 0.5 - c_uv[1])], -1)
    vals_all = img[vv, uu]
    dark = np.clip((a - vals_all) / (a - b), 0.0, 1.0)
    var_floor = (1e-6 * (a - b)) ** 2 + quantization_step ** 2 / 12.0
    if half_widths_mm is not None:
        hws = np.asarray(half_widths_mm, float) / p
    else:
        hws = np.empty(3)
        for k, al in enumerate(normals):
            d = X @ np.array([np.cos(al), np.sin(al)])
            t = X @ np.array([-np.sin(al), np.cos(al)])
            near = (np.abs(d) < 12.0) & (np.abs(t) > 40.0)
            for j in range(3):
                if j != k:
                    dj = X @ np.array([np.cos(normals[j]), np.sin(normals[j])])
                    near &= np.abs(dj) > 12.0
            n_cols = max(near.sum() / 24.0, 1.0)
            hws[k] = hw0 if hw0 is not None else max(0.5 * dark[near].sum() / n_cols, 0.3)
    order = np.argsort(normals)
    normals, hws = normals[order], hws[order] if half_widths_mm is None else hws
    deltas = np.zeros(3)
    reach = BAND_MARGIN_PX + 3.0 * blur_sigma_px
    fits = []
    for _round in range(2):  # second round: the other bands' strips from the first fits
        fits = []
        for k in range(3):
            nk = np.array([np.cos(normals[k]), np.sin(normals[k])])
            sel = np.abs(X @ nk - deltas[k]) < hws[k] + reach
            for j in range(3):
                if j != k:
                    nj = np.array([np.cos(normals[j]), np.sin(normals[j])])
                    sel &= np.abs(X @ nj - deltas[j]) > hws[j] + reach + 1.0
            if sel.sum() < 20:
                raise SolverError("a dark band has too few pixels clear of the others")
            # Reference point: the middle of the fitted stretch on the line.
            tk = np.array([-nk[1], nk[0]])
            ref = deltas[k] * nk + np.median(X[sel] @ tk) * tk
            Pk = X[sel] - ref
            al, de, h, ak, ck, cov, chi2, free = fit_band(
                Pk, vals_all[sel], normals[k], hws[k], a, a - b, s_a, s_b, var_floor,
                blur_sigma_px, esf, p, fit_width=half_widths_mm is None,
                fit_levels=fit_levels)
            nn = np.array([np.cos(al), np.sin(al)])
            normals[k], deltas[k], hws[k] = al, de + float(nn @ ref), h
            fits.append((al, de, h, ak, ck, cov, chi2, free, ref, int(sel.sum())))
    bands = []
    c_world = grid.pixel_to_world(c_uv)
    for al, de, h, ak, ck, cov, chi2, free, ref, npx in fits:
        nn = np.array([np.cos(al), np.sin(al)])
        tn = np.array([-np.sin(al), np.cos(al)])
        # world: n . w = p (delta + n . ref) + n . c_world; d/d alpha adds t . (p ref + c_w)
        full = np.zeros((5, 5))
        idx = np.flatnonzero(free)
        full[np.ix_(idx, idx)] = cov
        T = np.zeros((3, 5))
        T[0, 0] = 1.0
        T[1, 0] = float(tn @ (p * ref + c_world))
        T[1, 1] = p
        T[2, 2] = p
        cv3 = T @ full @ T.T
        off = p * (de + float(nn @ ref)) + float(nn @ c_world)
        ang = float(np.mod(al, 2 * np.pi))
        if ang >= np.pi:
            ang, off = ang - np.pi, -off
            flip = np.diag([1.0, -1.0, 1.0])
            cv3 = flip @ cv3 @ flip
        bands.append(BandFit(ang, off, p * h, cv3, ak, ck, npx, chi2))
    bands.sort(key=lambda bf: bf.angle)
    return BandMeasurement(bands, lines_centroid(bands), hull, grid, blur_sigma_px, a, b)


def lines_centroid(bands: list[BandFit]) -> NDArray[np.float64]:
    """Least-squares intersection of the bands' centre lines, weighted by their offset
    variances, mm (:attr:`BandMeasurement.centroid`)."""
    A = np.array([bf.normal for bf in bands])
    wts = 1.0 / np.array([max(bf.cov[1, 1], 1e-30) for bf in bands])
    return np.linalg.solve((A * wts[:, None]).T @ A,
                           (A * wts[:, None]).T @ np.array([bf.offset for bf in bands]))
