"""The whole-polygon fit's start: initial lines, levels and noise of a diffraction-limited image.

:func:`initial_lines`: :func:`solver.measure.measure_polygon` with a generous Gaussian blur
(:data:`INITIAL_BLUR_FACTOR` times the Airy core's Gaussian sigma), or, where it fails or
disagrees, the lines of the thresholded bright region's convex hull (OpenCV), refitted to the
contour points along each edge's middle.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError
from solver.imagefit.lines import intersect, lines_of_polygon
from solver.measure import PolygonMeasurement, measure_polygon
from solver.measure.polygon import levels
from solver.pixel_grid import PixelGrid

#: Gaussian sigma of the Airy core per (1 / incoherent cutoff): 0.21 lambda / NA.
AIRY_SIGMA = 0.42
#: The initial edge measurement's blur is this times the Airy core sigma (generous).
INITIAL_BLUR_FACTOR = 1.5


#: Largest departure from antiparallel (rad) of a start polygon's opposite edges. The
#: hull's vertices are contour pixels, so its long edges' directions are off by a degree or
#: two; a spurious short edge at a cut corner is off by tens of degrees.
START_ANTIPARALLEL_TOL = np.deg2rad(6.0)


def _opposite_edges_antiparallel(vertices: NDArray[np.float64]) -> bool:
    """Whether each edge of a polygon (k even) is antiparallel to edge ``i + k/2``."""
    d = np.roll(vertices, -1, axis=0) - vertices
    k = len(d)
    ang = np.arctan2(d[:, 1], d[:, 0])
    dev = np.angle(np.exp(1j * (ang[: k // 2] - ang[k // 2:] - np.pi)))
    return bool(np.all(np.abs(dev) < START_ANTIPARALLEL_TOL))


def _bright_region(img: NDArray[np.float64]):
    """The thresholded bright region: mask (uint8), its largest contour (OpenCV, every
    pixel), levels ``(b, a)`` (dark median, bright median less it), dark noise (MAD) and
    whether the image border cuts it."""
    # The threshold of the geometric measurement (halfway from the dark to the bright level,
    # the bright one found for a polygon under 0.5 % of the frame too).
    _, _, mask = levels(np.asarray(img, np.float32))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise SolverError("no returned-light polygon: no bright region")
    big = max(contours, key=cv2.contourArea)
    x, y, w, h = cv2.boundingRect(big)
    cut = x <= 0 or y <= 0 or x + w >= img.shape[1] or y + h >= img.shape[0]
    b = float(np.median(img[mask == 0]))
    a = float(np.median(img[mask == 1])) - b
    s = float(1.4826 * np.median(np.abs(img[mask == 0] - b)))
    return mask, big, b, a, s, cut


def _refit_lines(angle: NDArray, offset: NDArray, ends: NDArray, pts: NDArray,
                 grid: PixelGrid, width_px: float, lo: float) -> None:
    """Refit each line (in place) to the contour points ``pts`` (world mm) along the middle of
    its edge ``ends[i]`` (two world points): farther than ``lo`` of its length from either end,
    within ``width_px`` pixels of it. Edges under 4 pixels keep their line."""
    for i in range(len(angle)):
        p0, p1 = ends[i]
        d = p1 - p0
        length = float(np.hypot(*d))
        if length < 4.0 * grid.pixel_mm:
            continue
        along = (pts - p0) @ d / length**2
        dist = np.abs((pts - p0) @ np.array([d[1], -d[0]]) / length)
        sel = (along > lo) & (along < 1.0 - lo) & (dist < width_px * grid.pixel_mm)
        if sel.sum() >= 5:
            q = pts[sel] - pts[sel].mean(0)
            nrm = np.linalg.svd(q, full_matrices=False)[2][1]
            if nrm @ np.array([np.cos(angle[i]), np.sin(angle[i])]) < 0:
                nrm = -nrm
            angle[i] = np.mod(np.arctan2(nrm[1], nrm[0]), 2 * np.pi)
            offset[i] = float(nrm @ pts[sel].mean(0))


def _initial_hull(img: NDArray[np.float64], grid: PixelGrid, region: tuple | None = None):
    """Lines, levels and noise (dark, bright) from a threshold and the bright region's hull
    (``region``: :func:`_bright_region` of ``img``, when the caller has it)."""
    mask, big, b, a, s, _ = region if region is not None else _bright_region(img)
    hull = cv2.convexHull(big)
    # The first simplification with 4 or 6 corners whose opposite edges are antiparallel (the
    # returned region is point-symmetric): a blurred parallelogram's cut acute corners can
    # leave 5 corners at 1 px, or 6 with two short edges that are not opposite, and 4 from
    # 1.5-2 px on. Failing that, the first with 4 or 6 corners.
    candidates = []
    for eps in (1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0):
        approx = cv2.approxPolyDP(hull, eps, True)[:, 0, :].astype(float)
        if len(approx) in (4, 6):
            candidates.append(approx)
            if _opposite_edges_antiparallel(approx):
                break
    else:
        if not candidates:
            raise SolverError("the bright region is not a 4- or 6-sided polygon")
        approx = candidates[0]
    xy = grid.pixel_to_world(approx + 0.5)
    x, y = xy[:, 0], xy[:, 1]
    if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
        xy = xy[::-1]
    angle, offset = lines_of_polygon(xy)
    # The simplified polygon's vertices are contour pixels (its edges' directions are off by
    # up to a few degrees): refit each line to the contour points along its middle, twice
    # (wide, then narrow about the refitted lines' own vertices).
    pts = grid.pixel_to_world(big[:, 0, :].astype(float) + 0.5)
    k = len(angle)
    for width_px, lo in ((8.0, 0.25), (2.0, 0.15)):
        try:
            verts, _ = intersect(angle, offset, np.stack([np.arange(k), (np.arange(k) + 1) % k],
                                                         -1), k)
        except SolverError:
            break
        _refit_lines(angle, offset, np.stack([np.roll(verts, 1, axis=0), verts], 1), pts, grid,
                     width_px, lo)
    return angle, offset, a, b, s, s


class CutByFrame(SolverError):
    """The image border cuts the polygon; the start needs a pose (the whole polygon's lines).

    Attributes
    ----------
    candidates : list of (ndarray, ndarray)
        Normal angles (rad) and offsets (mm) of the edges that remain (the border's dropped),
        from the bright region's hull simplified at several tolerances, finest first.
    levels : tuple of float
        ``(a, b, noise_dark, noise_bright)``, image units.
    """

    def __init__(self, candidates: list, levels: tuple) -> None:
        super().__init__("the polygon is cut by the image border: the optical fit needs the "
                         "whole polygon's lines as its start (a pose's, as "
                         "solver.solve.measure_with_optics gives)")
        self.candidates, self.levels = candidates, levels


#: Hull simplification tolerances (pixels) of a cut polygon's start candidates.
CUT_HULL_EPS_PX = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)


def _cut_candidates(big: NDArray, grid: PixelGrid) -> list:
    """A cut polygon's remaining edges' lines from its hull at each :data:`CUT_HULL_EPS_PX`:
    the edges along the border dropped, the others refitted to the contour (wide, then
    narrow), as in :func:`_initial_hull`."""
    from solver.measure.polygon import frame_edges

    hull = cv2.convexHull(big)
    pts = grid.pixel_to_world(big[:, 0, :].astype(float) + 0.5)
    out, seen = [], set()
    for eps in CUT_HULL_EPS_PX:
        uv = cv2.approxPolyDP(hull, eps, True)[:, 0, :].astype(float) + 0.5
        xy = grid.pixel_to_world(uv)
        if np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1]) < 0:
            uv, xy = uv[::-1], xy[::-1]
        angle, offset = lines_of_polygon(xy)
        ends = np.stack([np.roll(xy, 1, axis=0), xy], 1)
        length_px = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) / grid.pixel_mm
        own = ~frame_edges(uv, grid.height, grid.width) & (length_px >= 4.0)
        if own.sum() < 3:
            continue
        angle, offset, ends = angle[own], offset[own], ends[own]
        for width_px, lo in ((8.0, 0.25), (2.0, 0.15)):
            _refit_lines(angle, offset, ends, pts, grid, width_px, lo)
        key = tuple(np.round(np.rad2deg(np.sort(angle))).astype(int))
        if key not in seen:
            seen.add(key)
            out.append((angle, offset))
    return out


def initial_lines(img: NDArray[np.float64], grid: PixelGrid, cutoff_inc: float) -> tuple:
    """Initial lines, levels ``a``, ``b`` and noise (dark, bright) of an image.

    ``cutoff_inc`` is the incoherent cutoff ``2 NA / lambda`` (cycles/mm). The tuple
    ``(angle, offset, a, b, noise_dark, noise_bright)`` may be passed to
    :func:`solver.imagefit.fit.measure_polygon_optics` as ``initial``.

    Raises
    ------
    CutByFrame
        When the image border cuts the polygon: the fit needs the whole polygon's lines,
        which only a pose gives (:func:`solver.solve.measure_with_optics`).
    SolverError
        When neither start measures a polygon.
    """
    region = _bright_region(img)
    _, big, b, a, s, cut = region
    if cut:
        candidates = _cut_candidates(big, grid)
        if not candidates:
            raise SolverError("the polygon is cut by the image border and fewer than 3 of its "
                              "edges remain: enlarge the image or re-centre it")
        raise CutByFrame(candidates, (a, b, s, s))
    sigma_px = INITIAL_BLUR_FACTOR * AIRY_SIGMA / (cutoff_inc * grid.pixel_mm)
    try:
        m = measure_polygon(img, grid, blur_sigma_px=float(np.clip(sigma_px, 0.5, 10.0)))
    except SolverError:
        m = None
    try:
        hull = _initial_hull(img, grid, region)
    except SolverError:
        if m is None:
            raise
        return _start_of(m)  # no hull: the edge measurement
    if m is None or m.n_edges != len(hull[0]):  # the edge measurement lost (or split) an edge
        return hull
    # An edge model far from the image (a defocused edge) can settle on a wrong line: keep the
    # hull's refitted lines where the two disagree by more than a degree or two pixels.
    ha, ho = np.mod(hull[0], 2 * np.pi), hull[1]
    for a_m, o_m in zip(np.mod(m.line_angles, 2 * np.pi), m.line_offsets, strict=True):
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (ha - a_m))))))
        if (abs(np.angle(np.exp(1j * (ha[j] - a_m)))) > np.deg2rad(1.0)
                or abs(ho[j] - o_m) > 2.0 * grid.pixel_mm):
            return hull
    return _start_of(m)


def _start_of(m: PolygonMeasurement) -> tuple:
    """The start tuple of an edge measurement."""
    return m.line_angles, m.line_offsets, m.bright - m.dark, m.dark, m.noise_dark, m.noise_bright
