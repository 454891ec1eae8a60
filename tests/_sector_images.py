"""Images whose six sectors have their own levels (exact coverage), and their Cramér–Rao bound.

Each sector (the returned polygon clipped by the three sector boundaries, lines through the
centroid) is rasterised exactly (:func:`solver.raster.coverage`) and weighted by its level; the
level of a sector is the Jones reference's (:func:`solver.polarization.sectors.sector_levels`)
for the trip that the independent ray trace finds at the piece's interior point.
"""

from __future__ import annotations

import numpy as np

from solver.conventions import rotation_matrix
from solver.crb import jacobian_of
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.forward_lines import dark_lines
from solver.pixel_grid import PixelGrid
from solver.polarization.elements import coherency, linear_state, polarizer, quarter_wave
from solver.polarization.sectors import sector_levels, sector_of_image_points
from solver.raster import coverage

L_MM = 3.0
PIXEL_MM = 0.02
BRIGHT_E = 1.0e4  # electrons at irradiance 1 (the default sensor)
READ_E = 2.5


def analyzer_case(name: str) -> tuple:
    """``(source coherency, outgoing, returning)`` Jones matrices of a named case."""
    src = coherency(linear_state(0.0))
    if name == "crossed":
        return src, polarizer(0.0), polarizer(0.5 * np.pi)
    if name == "parallel":
        return src, polarizer(0.0), polarizer(0.0)
    if name == "isolator":  # PBS at 0 deg, quarter-wave plate at 45 deg, crossed twice
        q = quarter_wave(0.25 * np.pi)
        return src, q @ polarizer(0.0), polarizer(0.5 * np.pi) @ q
    raise ValueError(name)


def _clip(poly: np.ndarray, n: np.ndarray, o: float, side: float) -> np.ndarray:
    """The convex polygon's part where ``side * (n . w - o) >= 0`` (Sutherland–Hodgman)."""
    out = []
    k = len(poly)
    for i in range(k):
        p, q = poly[i], poly[(i + 1) % k]
        fp, fq = side * (n @ p - o), side * (n @ q - o)
        if fp >= 0:
            out.append(p)
        if (fp >= 0) != (fq >= 0):
            out.append(p + fp / (fp - fq) * (q - p))
    return np.array(out)


def sector_pieces(R, cube: CubeCorner) -> list[tuple[np.ndarray, int]]:
    """The six sectors of pose ``R`` as ``(ccw vertices (mm), trip index)``."""
    poly = returned_polygon(R, cube).vertices
    lines = dark_lines(R, cube)
    pieces = []
    for code in range(8):
        piece = poly
        for k, line in enumerate(lines):
            piece = _clip(piece, line.normal, line.offset, 1.0 if code >> k & 1 else -1.0)
            if len(piece) < 3:
                break
        x, y = (piece[:, 0], piece[:, 1]) if len(piece) >= 3 else (np.zeros(1), np.zeros(1))
        if 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 1e-9:  # the 2 empty codes
            trip = int(sector_of_image_points(R, cube, piece.mean(0)[None])[0])
            pieces.append((piece, trip))
    return pieces


def sector_image(R, cube: CubeCorner, grid: PixelGrid, levels: dict) -> np.ndarray:
    """Irradiance image: every sector's exact coverage times its level."""
    from solver.polarization.jones import TRIPS

    img = np.zeros((grid.height, grid.width))
    for piece, trip in sector_pieces(R, cube):
        img += levels[TRIPS[trip]] * coverage(piece, grid.width, grid.height, grid.pixel_mm,
                                              (grid.center_x, grid.center_y))
    return img


def case_image(angles_deg, case: str, cube: CubeCorner | None = None, margin_px: int = 24):
    """``(irradiance image, grid, R, levels)`` of a pose behind a named analyzer case, on a grid
    just around the polygon (centred a whole number of pixels from the apex)."""
    cube = cube or CubeCorner(l=L_MM)
    R = rotation_matrix(*np.deg2rad(angles_deg))
    src, out, back = analyzer_case(case)
    levels = sector_levels(R, cube.n, src, outgoing=out, returning=back)
    v = returned_polygon(R, cube).vertices
    lo, hi = v.min(0), v.max(0)
    centre = np.round((lo + hi) / 2.0 / PIXEL_MM) * PIXEL_MM
    W = int(np.ceil((hi[0] - lo[0]) / PIXEL_MM)) + 2 * margin_px
    H = int(np.ceil((hi[1] - lo[1]) / PIXEL_MM)) + 2 * margin_px
    grid = PixelGrid(W, H, PIXEL_MM, float(centre[0]), float(centre[1]))
    return sector_image(R, cube, grid, levels), grid, R, levels


def sector_bound_arcsec(R, cube: CubeCorner, grid: PixelGrid, levels: dict) -> float:
    """Cramér–Rao bound (arcsec) of the geodesic error from a sector image with shot and read
    noise, the six sector levels and the dark level unknown (nuisance parameters)."""
    def unit(Rk, _t):
        return BRIGHT_E * sector_image(Rk, cube, grid, levels)

    jac = jacobian_of(unit, R, cube.l)
    mean = jac.coverage
    var = np.maximum(mean + READ_E**2, 1e-6).ravel()
    nuis = [coverage(p, grid.width, grid.height, grid.pixel_mm,
                     (grid.center_x, grid.center_y)).ravel() for p, _ in sector_pieces(R, cube)]
    D = np.stack([d.ravel() for d in jac.d_rotvec] + nuis + [np.ones(mean.size)])
    F = (D / var[None, :]) @ D.T
    cov_w = np.linalg.inv(F)[:3, :3]
    return float(np.sqrt(np.trace(cov_w))) * 206264.806
