"""Measurement of the returned-light polygon of one image (see :mod:`solver.measure`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.centroid import least_squares_point
from solver.errors import SolverError
from solver.measure.edges import (
    BAND_HALF_WIDTH_PX,
    CORNER_CLEARANCE_PX,
    MIN_EDGE_PX,
    band_pixels,
    drop_lines,
    fit_edge,
    line_uv,
)
from solver.measure.polygon import find_polygon, levels
from solver.measure.sectors import SectorLevels
from solver.pixel_grid import PixelGrid

if TYPE_CHECKING:
    from solver.edge_lines.bands import BandMeasurement

#: Blur sigmas added to the erosion / dilation that picks the bright and dark level areas.
LEVEL_BLUR_SIGMAS = 4.0
#: Contrast over noise at which the polygon is located on the raw image; below it the image is
#: box-smoothed for the location (the edge fits always use the raw pixels).
MIN_CONTRAST_SNR = 8.0
#: Largest box (pixels) of that smoothing: a contrast under MIN_CONTRAST_SNR / this times the
#: noise is refused.
MAX_DETECTION_BOX_PX = 15
#: An edge whose fitted offset has a larger standard deviation (pixels) is not located: the
#: linearised bound is no longer its error, and the image is refused, naming it.
EDGE_SIGMA_MAX_PX = 0.5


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
    frame_edges : int
        Edges of the bright region that are the image border's (a polygon cut by the
        frame), dropped; 0 for a whole polygon. A cut polygon keeps every measurable edge of
        its own (3 or more, not necessarily in opposite pairs) and its ``centroid`` is NaN.
    bands : solver.edge_lines.bands.BandMeasurement or None
        A chamfered corner's dark bands, left out of the edge fits (``measure_array``).
    frame : PixelGrid or None
        The image's grid, for a polygon cut by the frame: the inversion keeps only a pose
        whose forward polygon shows these edges in it (:mod:`solver.cut_pose`).
    """

    edges: list[EdgeFit]
    vertices: NDArray[np.float64]
    centroid: NDArray[np.float64]
    bright: float
    dark: float
    noise_bright: float
    noise_dark: float
    frame_edges: int = field(default=0, kw_only=True)
    bands: BandMeasurement | None = field(default=None, kw_only=True)
    frame: PixelGrid | None = field(default=None, kw_only=True)

    @property
    def n_edges(self) -> int:
        """Number of measured edges (4 or 6; 3 to 6 for a polygon cut by the frame)."""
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


def image_on_grid(image: ArrayLike, grid: PixelGrid) -> NDArray:
    """``image`` as an array, checked to be a 2-D grey image of numbers the size of ``grid``.

    Raises
    ------
    SolverError
        One line naming what is wrong.
    """
    img = np.asarray(image)
    if img.ndim != 2:
        raise SolverError(f"image must be 2-D (grey), got shape {img.shape}")
    H, W = img.shape
    if (W, H) != (grid.width, grid.height):
        raise SolverError(f"image is {W}x{H} but the pixel grid is {grid.width}x{grid.height}")
    if img.dtype.kind not in "biuf":
        raise SolverError(f"image pixels must be numbers, got dtype {img.dtype}")
    return img


def measure_polygon(
    image: NDArray,
    grid: PixelGrid,
    dark_frame: NDArray | None = None,
    blur_sigma_px: float = 0.0,
    quantization_step: float = 0.0,
    iterations: int = 4,
    fill: NDArray[np.bool_] | None = None,
    exclude: NDArray[np.bool_] | None = None,
    sector_model: SectorLevels | None = None,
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
    fill : ndarray of bool, shape (H, W), optional
        Pixels counted as bright when the region is found (the dark bands of a chamfered
        corner, :meth:`solver.edge_lines.bands.BandMeasurement.exclusion_mask`, which cut the
        region into pieces).
    exclude : ndarray of bool, shape (H, W), optional
        Pixels left out of the dark level and the edge fits (every column or row of an edge's
        band that meets one is dropped): the same dark bands.
    sector_model : solver.measure.sectors.SectorLevels, optional
        One bright level per sector (or per edge) instead of one for the polygon: its
        threshold, area levels and edge fit replace the single-level ones.

    Raises
    ------
    SolverError
        No polygon, clipped polygon, too little contrast, saturated, unusable shape.
    """
    img = image_on_grid(image, grid)
    H, W = img.shape
    if H < 8 or W < 8:
        raise SolverError(f"image too small ({W}x{H} pixels) to hold a polygon")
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
    mask, inner, outer, a, b, s_a, s_b = _locate(img32, blur_sigma_px, sector_model)
    contrast = a - b
    hi_val = float(img32.max())
    # Saturation: a noisy image (dark-area noise) whose bright area piles up at the maximum.
    at_max = np.count_nonzero(img32[inner > 0] >= hi_val)
    if s_b > 1e-6 * contrast and at_max > 0.01 * cv2.countNonZero(inner):
        raise SolverError("the polygon is saturated (many bright pixels at the maximum value): "
                          "reduce the exposure")

    if exclude is not None:  # dark bands (solver.edge_lines.bands): not background
        outer = outer & ~np.asarray(exclude, bool).astype(outer.dtype)
    poly, on_frame = find_polygon(img32, mask if fill is None
                                  else mask | np.asarray(fill, mask.dtype))
    k = len(poly)
    n_frame = int(on_frame.sum())
    if k - n_frame < (3 if n_frame else 4):
        if n_frame:
            raise SolverError(f"the polygon is cut by the image border and only {k - n_frame} "
                              "of its edges remain (3 needed): enlarge the image or re-centre it")
        raise SolverError(f"the bright region has {k} long edges: not a cube-corner polygon")
    centre = poly.mean(axis=0)
    lines = [line_uv(poly[i - 1], poly[i], centre) for i in range(k)]
    var_floor = (1e-6 * contrast) ** 2 + quantization_step**2 / 12.0
    half_w = BAND_HALF_WIDTH_PX + 3.0 * blur_sigma_px
    clearance = CORNER_CLEARANCE_PX + 3.0 * blur_sigma_px
    fits: list = [None] * k
    for i in range(k):
        if on_frame[i]:
            continue  # the border's edge: only bounds the other edges' bands
        others = [lines[j] for j in range(k) if j != i]
        uu, vv, horizontal = band_pixels(poly[i - 1], poly[i], others, H, W, half_w, clearance)
        if exclude is not None:
            uu, vv = drop_lines(uu, vv, exclude)
        if uu.shape[0] < MIN_EDGE_PX:
            continue  # too short to measure: only bounds the other edges' bands
        vals = img[vv, uu].astype(np.float64)
        fitter = fit_edge if sector_model is None else sector_model.fit
        fits[i] = fitter(uu, vv, vals, horizontal, lines[i], a, b, s_a, s_b, var_floor,
                            blur_sigma_px, iterations)
    # Keep the measured edges whose opposite edge is measured too.
    ang_uv = np.array([np.arctan2(nr[1], nr[0]) for nr, _ in lines])
    keep = []
    for i in range(k):
        if fits[i] is None:
            continue
        d = np.abs(np.angle(np.exp(1j * (ang_uv - ang_uv[i] - np.pi))))
        j = int(np.argmin(d))
        if n_frame or (d[j] < np.deg2rad(10.0) and fits[j] is not None):
            keep.append(i)
    if n_frame and len(keep) < 3:
        raise SolverError(f"the polygon is cut by the image border and only {len(keep)} of its "
                          "edges can be measured (3 needed): enlarge the image or re-centre it")
    if not n_frame and len(keep) not in (4, 6):
        raise SolverError(
            f"found {len(keep)} measurable edges in opposite pairs ({k} edges in all), not 4 "
            "or 6: not a cube-corner polygon"
        )
    fits = [fits[i] for i in keep]
    k = len(fits)
    # The offset's sigma where it is smallest along the line (the band's centre), pixels.
    sig_px = max(float(np.sqrt(max(c[1, 1] - c[0, 1] ** 2 / c[0, 0], 0.0))) for _, _, c, *_ in fits)
    if not sig_px <= EDGE_SIGMA_MAX_PX:
        raise SolverError(
            f"the edges cannot be located: an edge's offset sigma is {sig_px:.3g} pixels (over "
            f"{EDGE_SIGMA_MAX_PX:g}); contrast {contrast:.3g}, noise {max(s_a, s_b):.3g}")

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
    if n_frame:
        return PolygonMeasurement(edges, _vertices(ang, off), np.full(2, np.nan), a, b, s_a,
                                  s_b, frame_edges=n_frame, frame=grid)
    half = k // 2
    # Opposite pairs must be (nearly) antiparallel.
    if np.any(np.abs(np.angle(np.exp(1j * (ang[half:] - ang[:half] - np.pi)))) > np.deg2rad(20)):
        raise SolverError("the polygon's opposite edges are not parallel: not a cube-corner image")
    # Centre of symmetry from the opposite pairs (i, i + half), as solver.centroid describes.
    dux = np.cos(ang[:half]) - np.cos(ang[half:])
    duy = np.sin(ang[:half]) - np.sin(ang[half:])
    cx, cy, _ = least_squares_point(dux, duy, off[:half] - off[half:])
    centroid = np.array([cx, cy])
    vertices = _vertices(ang, off)
    return PolygonMeasurement(edges, vertices, centroid, a, b, s_a, s_b)


def _locate(img32: NDArray, blur_sigma_px: float, sector_model: SectorLevels | None = None):
    """The bright region's mask and the level areas (:func:`_level_areas`) of an image.

    The region is thresholded on the raw image when its contrast is at least
    :data:`MIN_CONTRAST_SNR` times the noise; otherwise on a box-smoothed copy (boxes of 3 to
    :data:`MAX_DETECTION_BOX_PX` pixels, the noise down by the side), the first whose contrast
    reaches it. The levels are always those of the raw pixels.

    Raises
    ------
    SolverError
        The last reason when no box locates a region with enough contrast.
    """
    last = SolverError("no returned-light polygon")
    for box in (1, 3, 5, 9, MAX_DETECTION_BOX_PX):
        src = img32 if box == 1 else cv2.blur(img32, (box, box),
                                               borderType=cv2.BORDER_REPLICATE)
        try:
            fraction = 0.5 if sector_model is None else sector_model.threshold_fraction
            _, _, mask = levels(src, fraction)
            inner, outer, a, b, s_a, s_b = _level_areas(img32, mask, blur_sigma_px)
            if sector_model is not None:
                a, b, s_a, s_b = sector_model.area_levels(img32, inner, outer)
        except SolverError as exc:
            last = exc
            continue
        contrast = a - b
        noise = max(s_a, s_b, 1e-12 * abs(contrast))
        if contrast > 0 and contrast * box >= MIN_CONTRAST_SNR * noise:
            return mask, inner, outer, a, b, s_a, s_b
        snr = contrast / noise if noise > 0 else 0.0  # noise 0: a flat image, contrast 0
        last = SolverError(f"no returned-light polygon: contrast {contrast:.3g} is only "
                           f"{snr:.2f} times the noise")
    raise last


def _level_areas(img32: NDArray, mask: NDArray, blur_sigma_px: float):
    """Areas well inside / outside the bright region and their levels and noise:
    ``inner, outer, a, b, s_a, s_b``.

    The masks reach past the edge bands and the blur's tails (:data:`LEVEL_BLUR_SIGMAS`
    sigmas): otherwise blurred edge light biases the dark level (and a noise-free blurred
    image looks noisy and saturated). A polygon too narrow for that falls back step by step to
    the unblurred reach.
    """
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
    return (inner, outer, float(ma[0, 0]), float(mb[0, 0]), float(sa[0, 0]),
            float(sb[0, 0]))


def _vertices(ang: NDArray, off: NDArray) -> NDArray[np.float64]:
    """Vertex ``i`` where line ``i`` meets line ``i + 1`` (mm)."""
    k = len(ang)
    out = np.zeros((k, 2))
    for i in range(k):
        j = (i + 1) % k
        M = np.array([[np.cos(ang[i]), np.sin(ang[i])], [np.cos(ang[j]), np.sin(ang[j])]])
        if abs(np.linalg.det(M)) < 1e-12:  # parallel neighbours (a cut polygon's)
            out[i] = np.nan
            continue
        out[i] = np.linalg.solve(M, [off[i], off[j]])
    return out
