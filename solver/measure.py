"""Sub-pixel measurement of the returned-light polygon in an image.

Method
------
1. Levels: a threshold halfway between low and high percentiles splits the image; the dark
   level ``b`` and the bright level ``a`` are the means of the pixels well outside and well
   inside the bright region (eroded / dilated masks), their spreads give the noise model
   ``var(I) = s_b^2 + (s_a^2 - s_b^2) (I - b) / (a - b)`` (Poisson plus read noise).
2. Polygon: the largest bright region's convex hull, simplified to its 4 or 6 long edges.
3. Edges: each edge is first located by the *area* method (in every pixel column or row
   crossing the edge the sum of normalised pixel values is the edge position, exact for box
   pixels), then refined by Gauss-Newton on the pixel values of a band along the edge, with
   the corners left out, against the pixel-integrated straight-edge model
   ``I = b + (a - b) F(s)``: ``F`` is the fraction of a box pixel (optionally blurred by a
   Gaussian of ``sigma`` pixels) inside the line at signed distance ``s`` from its centre,
   i.e. the distribution function of ``U(|cos|) + U(|sin|) + N(sigma)``. Weights follow the
   noise model; the covariance of (normal angle, offset) is the inverse Fisher matrix.

Lengths are mm in the world frame (image right +x, up +y) unless they say pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError
from solver.pixel_grid import PixelGrid

#: Pixels of the band on each side of an edge (plus three blur sigmas).
BAND_HALF_WIDTH_PX = 4
#: Clearance (pixels) that kept pixels must have from every other edge (corners left out).
CORNER_CLEARANCE_PX = 2.0
#: An edge needs at least this many pixels along it after the corners are left out.
MIN_EDGE_PX = 6.0
#: Pixels left out at both ends of every edge (guards against corners cut by edges too short
#: to be found).
END_TRIM_PX = 6.0
#: Blur sigmas added to the erosion / dilation that picks the bright and dark level areas.
LEVEL_BLUR_SIGMAS = 4.0
#: Contrast needed: (bright - dark) over the noise in the dark/bright areas.
MIN_CONTRAST_SNR = 8.0


@dataclass(frozen=True)
class EdgeFit:
    """One measured edge (world frame).

    Attributes
    ----------
    angle : float
        Azimuth of the outward normal, radians in [0, 2 pi).
    offset : float
        The line is ``(cos angle, sin angle) . w = offset``, mm.
    cov : ndarray, shape (2, 2)
        Covariance of ``(angle, offset)`` (rad^2, rad mm, mm^2).
    midpoint : ndarray, shape (2,)
        Centre of the fitted stretch of the edge, mm.
    length_px : float
        Length of the fitted stretch, pixels.
    n_pixels : int
        Pixels used.
    chi2 : float
        Weighted sum of squared pixel residuals; ``n_pixels - 2`` degrees of freedom.
    """

    angle: float
    offset: float
    cov: NDArray[np.float64]
    midpoint: NDArray[np.float64]
    length_px: float
    n_pixels: int
    chi2: float


@dataclass(frozen=True)
class PolygonMeasurement:
    """The measured returned-light polygon of one image.

    Attributes
    ----------
    edges : list of EdgeFit
        Counter-clockwise (increasing normal azimuth), 4 or 6.
    vertices : ndarray, shape (k, 2)
        Intersections of consecutive edge lines, mm; vertex ``i`` ends edge ``i``.
    centroid : ndarray, shape (2,)
        Centre of symmetry from the opposite line pairs (least squares), mm.
    bright, dark : float
        Fitted levels, image units.
    noise_bright, noise_dark : float
        Standard deviations in the bright and dark areas, image units.
    """

    edges: list[EdgeFit]
    vertices: NDArray[np.float64]
    centroid: NDArray[np.float64]
    bright: float
    dark: float
    noise_bright: float
    noise_dark: float

    @property
    def n_edges(self) -> int:
        """Number of measured edges (4 or 6)."""
        return len(self.edges)

    @property
    def line_angles(self) -> NDArray[np.float64]:
        """Normal azimuths of the edges (radians), shape (k,)."""
        return np.array([e.angle for e in self.edges])

    @property
    def line_offsets(self) -> NDArray[np.float64]:
        """Line offsets (mm), shape (k,)."""
        return np.array([e.offset for e in self.edges])

    @property
    def line_covs(self) -> NDArray[np.float64]:
        """Covariances of (angle, offset), shape (k, 2, 2)."""
        return np.array([e.cov for e in self.edges])

    @property
    def line_distances(self) -> NDArray[np.float64]:
        """Distances of the edge lines from the centroid (mm), shape (k,)."""
        a = self.line_angles
        return self.line_offsets - np.cos(a) * self.centroid[0] - np.sin(a) * self.centroid[1]

    def seed_features(self) -> dict[str, float]:
        """The seed's measured values: ``x_p`` and ``y_p`` (mm), ``gamma_p`` (radians).

        As :func:`solver.seed_method.seed_features` defines them for labelled lines: ``x_p`` is
        the distance to the edge whose outward normal points most nearly down (the "lower
        edge"), ``y_p`` to the edge 120 degrees counter-clockwise of it... of the hexagon, and
        ``gamma_p`` the lower edge's angle against the horizontal in [-90, 90) deg.
        """
        a = self.line_angles
        d = self.line_distances
        k = len(a)
        lower = int(np.argmin(np.abs(np.mod(a - 1.5 * np.pi + np.pi, 2 * np.pi) - np.pi)))
        y_edge = (lower - 2) % k if k == 6 else (lower + 1) % k
        gamma_p = float(np.mod(a[lower] - 1.5 * np.pi + 0.5 * np.pi, np.pi) - 0.5 * np.pi)
        return {"x_p": float(d[lower]), "y_p": float(d[y_edge]), "gamma_p": gamma_p}


# --------------------------------------------------------------------------------------------
# Pixel-integrated edge profile
# --------------------------------------------------------------------------------------------


def _ramp2(x: NDArray, sigma: float) -> NDArray:
    """E[max(x + sigma Z, 0)^2] / 2 (second antiderivative of the Gaussian)."""
    if sigma <= 0:
        p = np.maximum(x, 0.0)
        return 0.5 * p * p
    z = x / sigma
    Phi = 0.5 * (1.0 + _erf(z / np.sqrt(2.0)))
    phi = np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)
    return 0.5 * ((x * x + sigma * sigma) * Phi + x * sigma * phi)


def _ramp1(x: NDArray, sigma: float) -> NDArray:
    """E[max(x + sigma Z, 0)] (first antiderivative of the Gaussian)."""
    if sigma <= 0:
        return np.maximum(x, 0.0)
    z = x / sigma
    Phi = 0.5 * (1.0 + _erf(z / np.sqrt(2.0)))
    phi = np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)
    return x * Phi + sigma * phi


def _erf(x: NDArray) -> NDArray:
    """Error function (Abramowitz-Stegun 7.1.26 is too coarse; use the vectorised math.erf)."""
    return np.vectorize(__import__("math").erf, otypes=[float])(x)


def edge_profile(
    s: NDArray[np.float64], wx: NDArray[np.float64], wy: NDArray[np.float64], sigma: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fraction of a unit box pixel inside a straight edge, and its derivative.

    Parameters
    ----------
    s : ndarray
        Signed distance from the pixel centre to the edge line, pixels, positive when the
        centre is inside.
    wx, wy : ndarray
        ``|cos|`` and ``|sin|`` of the edge normal's azimuth (the pixel's projected widths).
    sigma : float
        Gaussian blur (pixels) convolved with the box pixel.

    Returns
    -------
    F, dF/ds : ndarray
    """
    a = np.maximum(np.maximum(wx, wy), 1e-12)
    b = np.maximum(np.minimum(wx, wy), 1e-6)
    c1, c2 = 0.5 * (a + b), 0.5 * (a - b)
    inv = 1.0 / (a * b)
    F = (_ramp2(s + c1, sigma) - _ramp2(s + c2, sigma) - _ramp2(s - c2, sigma)
         + _ramp2(s - c1, sigma)) * inv
    f = (_ramp1(s + c1, sigma) - _ramp1(s + c2, sigma) - _ramp1(s - c2, sigma)
         + _ramp1(s - c1, sigma)) * inv
    return F, f


# --------------------------------------------------------------------------------------------
# Polygon finding
# --------------------------------------------------------------------------------------------


def _levels(img: NDArray[np.float32]) -> tuple[float, float, NDArray[np.uint8]]:
    """Threshold (image units) and the binary mask of the bright area."""
    sub = img[:: max(1, img.shape[0] // 256), :: max(1, img.shape[1] // 256)]
    lo, hi = np.percentile(sub, [1.0, 99.5])
    if not hi > lo:
        raise SolverError("no returned-light polygon: the image is uniform (blank or saturated)")
    thr = 0.5 * (lo + hi)
    mask = (img > thr).astype(np.uint8)
    return float(thr), float(hi - lo), mask


def _simplify(hull: NDArray[np.float64], min_len: float) -> NDArray[np.float64]:
    """Vertices of the hull's long edges: drop short edges, merge nearly collinear ones."""
    pts = hull
    for _ in range(3):
        k = len(pts)
        if k < 3:
            break
        nxt = np.roll(pts, -1, axis=0)
        seg = nxt - pts
        length = np.hypot(seg[:, 0], seg[:, 1])
        ang = np.arctan2(seg[:, 1], seg[:, 0])
        # Lines of the long edges, then vertices where consecutive long lines meet.
        keep = length >= min_len
        if keep.sum() < 3:
            return pts[:0]
        idx = np.flatnonzero(keep)
        merged: list[list[int]] = []
        for i in idx:
            if merged:
                j = merged[-1][-1]
                d = np.abs(np.angle(np.exp(1j * (ang[i] - ang[j]))))
                if d < np.deg2rad(4.0):
                    merged[-1].append(i)
                    continue
            merged.append([i])
        if len(merged) > 1:
            d = np.abs(np.angle(np.exp(1j * (ang[merged[0][0]] - ang[merged[-1][-1]]))))
            if d < np.deg2rad(4.0):
                merged[0] = merged.pop() + merged[0]
        lines = []
        for grp in merged:
            p0 = pts[grp[0]]
            p1 = nxt[grp[-1]]
            lines.append((p0, p1))
        verts = []
        for i in range(len(lines)):
            (a0, a1), (b0, b1) = lines[i], lines[(i + 1) % len(lines)]
            da, db = a1 - a0, b1 - b0
            den = da[0] * db[1] - da[1] * db[0]
            if abs(den) < 1e-9:
                verts.append(a1)
                continue
            tpar = ((b0[0] - a0[0]) * db[1] - (b0[1] - a0[1]) * db[0]) / den
            verts.append(a0 + tpar * da)
        new = np.array(verts)
        if len(new) == len(pts) and np.allclose(new, pts):
            break
        pts = new
    return pts


def find_polygon(img: NDArray[np.float32], mask: NDArray[np.uint8]) -> NDArray[np.float64]:
    """Rough polygon (continuous pixel coordinates (u, v), counter-clockwise in the world)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        raise SolverError("no returned-light polygon: no bright region")
    areas = np.array([cv2.contourArea(c) for c in contours])
    order = np.argsort(areas)[::-1]
    big = contours[order[0]]
    if areas[order[0]] < 64:
        raise SolverError("no returned-light polygon: the bright region is too small")
    if len(order) > 1 and areas[order[1]] > 0.05 * areas[order[0]]:
        raise SolverError(
            "more than one bright region: not a single cube-corner image (pure noise?)"
        )
    x, y, w, h = cv2.boundingRect(big)
    H, W = mask.shape
    if x <= 0 or y <= 0 or x + w >= W or y + h >= H:
        raise SolverError("the polygon is cut by the image border (clipped): enlarge the image "
                          "or re-centre it")
    hull = cv2.convexHull(big)[:, 0, :].astype(float) + 0.5  # pixel centres
    hull_area = cv2.contourArea(hull.astype(np.float32))
    if hull_area <= 0 or areas[order[0]] < 0.9 * hull_area:
        raise SolverError("the bright region is not a convex polygon: not a cube-corner image")
    approx = cv2.approxPolyDP(hull.astype(np.float32)[:, None, :], 1.5, True)[:, 0, :]
    approx = approx.astype(float)
    # In (u, v) with v down, OpenCV's hull order is clockwise on screen = ccw in the world?
    # Make it counter-clockwise in world coordinates (x = u, y = -v).
    xy = np.stack([approx[:, 0], -approx[:, 1]], -1)
    area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
    if area < 0:
        approx = approx[::-1]
    return _simplify(approx, 8.0)


# --------------------------------------------------------------------------------------------
# Edge fitting
# --------------------------------------------------------------------------------------------


def _band_pixels(p0, p1, others, H, W, half_width, clearance):
    """Pixel indices (v, u) of the band along edge p0 -> p1 (continuous (u, v) coordinates),
    corners left out: every kept pixel centre is ``clearance`` inside every other line."""
    d = p1 - p0
    length = np.hypot(*d)
    horizontal = abs(d[0]) >= abs(d[1])
    if horizontal:
        u = np.arange(int(np.floor(min(p0[0], p1[0]))), int(np.ceil(max(p0[0], p1[0]))) + 1)
        vc = p0[1] + (u + 0.5 - p0[0]) * d[1] / d[0]
        span = int(np.ceil(half_width * length / abs(d[0])))
        off = np.arange(-span, span + 1)
        vv = np.floor(vc)[:, None].astype(int) + off[None, :]
        uu = np.broadcast_to(u[:, None], vv.shape)
    else:
        v = np.arange(int(np.floor(min(p0[1], p1[1]))), int(np.ceil(max(p0[1], p1[1]))) + 1)
        uc = p0[0] + (v + 0.5 - p0[1]) * d[0] / d[1]
        span = int(np.ceil(half_width * length / abs(d[1])))
        off = np.arange(-span, span + 1)
        uu = np.floor(uc)[:, None].astype(int) + off[None, :]
        vv = np.broadcast_to(v[:, None], uu.shape)
    uu, vv = np.ascontiguousarray(uu), np.ascontiguousarray(vv)
    cu, cv = uu + 0.5, vv + 0.5
    along = ((cu - p0[0]) * d[0] + (cv - p0[1]) * d[1]) / length
    keep = (along >= END_TRIM_PX) & (along <= length - END_TRIM_PX)
    for nrm, off_ in others:  # inside-distance to each other line >= clearance
        keep &= (off_ - (nrm[0] * cu + nrm[1] * cv)) >= clearance
    # Whole lines (columns / rows) only, so that the area method sees the full transition.
    keep_line = np.all(keep, axis=1)
    keep_line &= np.all((uu >= 0) & (uu < W) & (vv >= 0) & (vv < H), axis=1)
    return uu[keep_line], vv[keep_line], horizontal


def _line_uv(p0, p1, centre):
    """Outward unit normal and offset (n . (u, v) = o) of the line through p0, p1 (pixels)."""
    d = p1 - p0
    nrm = np.array([d[1], -d[0]]) / np.hypot(*d)
    if nrm @ (centre - p0) > 0:
        nrm = -nrm
    return nrm, float(nrm @ p0)


def measure_polygon(
    image: NDArray,
    grid: PixelGrid,
    dark_frame: NDArray | None = None,
    blur_sigma_px: float = 0.0,
    quantization_step: float = 0.0,
    iterations: int = 4,
) -> PolygonMeasurement:
    """Measure the returned-light polygon of one image.

    Parameters
    ----------
    image : ndarray, shape (H, W)
        Pixel values, any scale; dark background, bright polygon.
    grid : PixelGrid
        The image's pixel grid (its size must match the image).
    dark_frame : ndarray, shape (H, W), optional
        Subtracted first.
    blur_sigma_px : float
        Gaussian blur of the optics, pixels, in the edge model (0: box pixels only).
    quantization_step : float
        Step of the pixel values (1 for integer images), adds ``step^2 / 12`` to the variance.
    iterations : int
        Gauss-Newton iterations of each edge fit.

    Raises
    ------
    SolverError
        No polygon, clipped polygon, too little contrast, saturated, unusable shape.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise SolverError(f"image must be 2-D (grey), got shape {img.shape}")
    H, W = img.shape
    if (W, H) != (grid.width, grid.height):
        raise SolverError(f"image is {W}x{H} but the pixel grid is {grid.width}x{grid.height}")
    if H < 8 or W < 8:
        raise SolverError(f"image too small ({W}x{H} pixels) to hold a polygon")
    if img.dtype.kind not in "biuf":
        raise SolverError(f"image pixels must be numbers, got dtype {img.dtype}")
    img = img.astype(np.float64, copy=False)
    if dark_frame is not None:
        dark = np.asarray(dark_frame, dtype=np.float64)
        if dark.shape != img.shape:
            raise SolverError(f"dark frame shape {dark.shape} differs from the image {img.shape}")
        img = img - dark
    if not np.all(np.isfinite(img)):
        raise SolverError("image has non-finite pixel values (NaN or inf)")
    peak = float(np.max(np.abs(img)))
    if peak > 1e30:  # keep float32 work arrays finite; the measurement is scale-free
        img = img / peak
    img32 = img.astype(np.float32, copy=False)
    thr, spread, mask = _levels(img32)

    # Levels and noise from the areas well inside / outside the bright region.
    # The masks reach past the edge bands and the blur's tails (LEVEL_BLUR_SIGMAS sigmas):
    # otherwise blurred edge light biases the dark level (and a noise-free blurred image
    # looks noisy and saturated).
    # A polygon too narrow for that falls back step by step to the unblurred reach.
    reach = BAND_HALF_WIDTH_PX + int(np.ceil(LEVEL_BLUR_SIGMAS * blur_sigma_px))
    while True:
        kernel = np.ones((2 * reach + 3,) * 2, np.uint8)
        inner = cv2.erode(mask, kernel)
        outer = 1 - cv2.dilate(mask, kernel)
        enough = cv2.countNonZero(inner) >= 16 and cv2.countNonZero(outer) >= 16
        if enough or reach <= BAND_HALF_WIDTH_PX:
            break
        reach -= 1
    if not enough:
        raise SolverError("no returned-light polygon: no clear bright and dark areas")
    mb, sb = cv2.meanStdDev(img32, mask=outer)
    ma, sa = cv2.meanStdDev(img32, mask=inner)
    b, a = float(mb[0, 0]), float(ma[0, 0])
    s_b, s_a = float(sb[0, 0]), float(sa[0, 0])
    contrast = a - b
    noise = max(s_a, s_b, 1e-12 * abs(contrast))
    if not contrast > MIN_CONTRAST_SNR * noise:
        raise SolverError(
            f"no returned-light polygon: contrast {contrast:.3g} is only "
            f"{contrast / noise:.1f} times the noise"
        )
    hi_val = float(img32.max())
    # Saturation: a noisy image (dark-area noise) whose bright area piles up at the maximum.
    at_max = np.count_nonzero(img32[inner > 0] >= hi_val)
    if s_b > 1e-6 * contrast and at_max > 0.01 * cv2.countNonZero(inner):
        raise SolverError("the polygon is saturated (many bright pixels at the maximum value): "
                          "reduce the exposure")

    poly = find_polygon(img32, mask)
    k = len(poly)
    if k < 4:
        raise SolverError(f"the bright region has {k} long edges: not a cube-corner polygon")
    centre = poly.mean(axis=0)
    lines = [_line_uv(poly[i - 1], poly[i], centre) for i in range(k)]
    var_floor = (1e-6 * contrast) ** 2 + quantization_step**2 / 12.0
    half_w = BAND_HALF_WIDTH_PX + 3.0 * blur_sigma_px
    clearance = CORNER_CLEARANCE_PX + 3.0 * blur_sigma_px
    fits: list = [None] * k
    for i in range(k):
        others = [lines[j] for j in range(k) if j != i]
        uu, vv, horizontal = _band_pixels(poly[i - 1], poly[i], others, H, W, half_w, clearance)
        if uu.shape[0] < MIN_EDGE_PX:
            continue  # too short to measure: only bounds the other edges' bands
        vals = img[vv, uu].astype(np.float64)
        fits[i] = _fit_edge(uu, vv, vals, horizontal, lines[i], a, b, s_a, s_b, var_floor,
                            blur_sigma_px, iterations)
    # Keep the measured edges whose opposite edge is measured too.
    ang_uv = np.array([np.arctan2(nr[1], nr[0]) for nr, _ in lines])
    keep = []
    for i in range(k):
        if fits[i] is None:
            continue
        d = np.abs(np.angle(np.exp(1j * (ang_uv - ang_uv[i] - np.pi))))
        j = int(np.argmin(d))
        if d[j] < np.deg2rad(10.0) and fits[j] is not None:
            keep.append(i)
    if len(keep) not in (4, 6):
        raise SolverError(
            f"found {len(keep)} measurable edges in opposite pairs ({k} edges in all), not 4 "
            "or 6: not a cube-corner polygon"
        )
    fits = [fits[i] for i in keep]
    k = len(fits)

    # World frame: X = u - W/2, Y = H/2 - v (pixels); world = centre + p (X, Y).
    p = grid.pixel_mm
    c0 = np.array([grid.center_x, grid.center_y])
    edges = []
    for nrm_uv, off_uv, cov_uv, mid_uv, length, npx, chi2 in fits:
        # n_uv . (u, v) = o  ->  world normal (n_u, -n_v); offset in (X, Y) pixels.
        nw = np.array([nrm_uv[0], -nrm_uv[1]])
        off_xy = off_uv - nrm_uv[0] * W / 2.0 - nrm_uv[1] * H / 2.0
        angle = float(np.mod(np.arctan2(nw[1], nw[0]), 2 * np.pi))
        off_w = p * off_xy + float(nw @ c0)
        # (alpha_uv, o_uv) -> (alpha_w = -alpha_uv, o_w)
        dperp = np.array([-nw[1], nw[0]])  # d n_w / d alpha_w
        # o_w = p (o_uv - n_u W/2 - n_v H/2) + n_w . c0; with alpha_w = -alpha_uv
        dn_uv = np.array([-nrm_uv[1], nrm_uv[0]])  # d n_uv / d alpha_uv
        do_dalpha_uv = -p * (dn_uv[0] * W / 2.0 + dn_uv[1] * H / 2.0) - float(dperp @ c0)
        T = np.array([[-1.0, 0.0], [do_dalpha_uv, p]])
        cov = T @ cov_uv @ T.T
        mid = grid.pixel_to_world(mid_uv)
        edges.append(EdgeFit(angle, float(off_w), cov, mid, float(length), int(npx), chi2))
    order = np.argsort([e.angle for e in edges])
    edges = [edges[i] for i in order]
    ang = np.array([e.angle for e in edges])
    off = np.array([e.offset for e in edges])
    half = k // 2
    # Opposite pairs must be (nearly) antiparallel.
    if np.any(np.abs(np.angle(np.exp(1j * (ang[half:] - ang[:half] - np.pi)))) > np.deg2rad(20)):
        raise SolverError("the polygon's opposite edges are not parallel: not a cube-corner image")
    centroid = _centroid(ang, off)
    vertices = _vertices(ang, off)
    return PolygonMeasurement(edges, vertices, centroid, a, b, s_a, s_b)


def _centroid(ang: NDArray, off: NDArray) -> NDArray[np.float64]:
    """Centre of a centrally symmetric polygon from its opposite lines (least squares)."""
    k = len(ang)
    half = k // 2
    A = np.zeros((2, 2))
    rhs = np.zeros(2)
    for i in range(half):
        u = np.array([np.cos(ang[i]) - np.cos(ang[i + half]),
                      np.sin(ang[i]) - np.sin(ang[i + half])])
        A += np.outer(u, u)
        rhs += u * (off[i] - off[i + half])
    return np.linalg.solve(A, rhs)


def _vertices(ang: NDArray, off: NDArray) -> NDArray[np.float64]:
    """Vertex ``i`` where line ``i`` meets line ``i + 1`` (mm)."""
    k = len(ang)
    out = np.zeros((k, 2))
    for i in range(k):
        j = (i + 1) % k
        M = np.array([[np.cos(ang[i]), np.sin(ang[i])], [np.cos(ang[j]), np.sin(ang[j])]])
        out[i] = np.linalg.solve(M, [off[i], off[j]])
    return out


def _fit_edge(uu, vv, vals, horizontal, line0, a, b, s_a, s_b, var_floor, sigma, iterations):
    """Fit one edge in pixel coordinates; returns normal, offset, cov, midpoint, length, n, chi2.

    The model line is ``n(alpha) . (P - m) = delta`` with ``m`` the band's centre point,
    ``n = (cos alpha, sin alpha)`` in (u, v); pixel centres ``P = (u + 0.5, v + 0.5)``.
    """
    cu, cv = uu + 0.5, vv + 0.5
    contrast = a - b
    f = (vals - b) / contrast  # normalised values, (lines, span)
    nrm0, _ = line0
    # Area method: along each column (row) the sum of f is the length covered.
    if horizontal:
        pos = cv[:, 0] - 0.5  # top of the band
        covered = f.sum(axis=1)
        inside_down = nrm0[1] < 0  # outward normal up on screen: interior below (larger v)
        edge_v = np.where(inside_down, pos + f.shape[1] - covered, pos + covered)
        xs, ys = cu[:, 0], edge_v
        slope, icpt = np.polyfit(xs, ys, 1)
        d = np.array([1.0, slope])
        m = np.array([xs.mean(), slope * xs.mean() + icpt])
    else:
        pos = cu[:, 0] - 0.5
        covered = f.sum(axis=1)
        inside_right = nrm0[0] < 0
        edge_u = np.where(inside_right, pos + f.shape[1] - covered, pos + covered)
        ys, xs = cv[:, 0], edge_u
        slope, icpt = np.polyfit(ys, xs, 1)
        d = np.array([slope, 1.0])
        m = np.array([slope * ys.mean() + icpt, ys.mean()])
    nrm = np.array([d[1], -d[0]]) / np.hypot(*d)
    if nrm @ nrm0 < 0:
        nrm = -nrm
    alpha = np.arctan2(nrm[1], nrm[0])
    delta = 0.0
    P = np.stack([cu.ravel() - m[0], cv.ravel() - m[1]], -1)
    y = vals.ravel()
    wx, wy = abs(np.cos(alpha)), abs(np.sin(alpha))
    dvar = s_a * s_a - s_b * s_b
    for _ in range(iterations):
        nn = np.array([np.cos(alpha), np.sin(alpha)])
        tn = np.array([-np.sin(alpha), np.cos(alpha)])
        wx, wy = abs(nn[0]), abs(nn[1])
        s = delta - P @ nn  # positive inside
        F, dF = edge_profile(s, wx, wy, sigma)
        model = b + contrast * F
        var = np.maximum(s_b * s_b + dvar * np.clip(F, 0.0, 1.0), 0.0) + var_floor
        w = 1.0 / var
        r = y - model
        # ds/ddelta = 1, ds/dalpha = -P . tn
        j_d = contrast * dF
        j_a = -contrast * dF * (P @ tn)
        Hm = np.array([[np.sum(w * j_a * j_a), np.sum(w * j_a * j_d)],
                       [np.sum(w * j_a * j_d), np.sum(w * j_d * j_d)]])
        g = np.array([np.sum(w * j_a * r), np.sum(w * j_d * r)])
        try:
            step = np.linalg.solve(Hm, g)
        except np.linalg.LinAlgError as exc:
            raise SolverError("an edge fit failed (degenerate edge)") from exc
        alpha += step[0]
        delta += step[1]
        if max(abs(step[0]) * 100.0, abs(step[1])) < 1e-10:
            break
    nn = np.array([np.cos(alpha), np.sin(alpha)])
    tn = np.array([-np.sin(alpha), np.cos(alpha)])
    wx, wy = abs(nn[0]), abs(nn[1])
    s = delta - P @ nn
    F, dF = edge_profile(s, wx, wy, sigma)
    var = np.maximum(s_b * s_b + dvar * np.clip(F, 0.0, 1.0), 0.0) + var_floor
    w = 1.0 / var
    r = y - b - contrast * F
    j_d = contrast * dF
    j_a = -contrast * dF * (P @ tn)
    Hm = np.array([[np.sum(w * j_a * j_a), np.sum(w * j_a * j_d)],
                   [np.sum(w * j_a * j_d), np.sum(w * j_d * j_d)]])
    cov_ad = np.linalg.inv(Hm)
    chi2 = float(np.sum(w * r * r))
    # n . (P_abs - m) = delta  ->  n . P_abs = delta + n . m = o
    o = delta + float(nn @ m)
    # d o / d alpha = tn . m ; d o / d delta = 1
    T = np.array([[1.0, 0.0], [float(tn @ m), 1.0]])
    cov = T @ cov_ad @ T.T
    t_along = P @ tn
    length = float(t_along.max() - t_along.min()) if t_along.size else 0.0
    foot = m + delta * nn
    return nn, o, cov, foot, length, y.size, chi2
