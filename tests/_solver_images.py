"""Synthetic images for the solver tests: exact-coverage rendering and a simple sensor model.

The sensor model here is a stand-in written with numpy (solver tests must not import
cornersim): Poisson shot noise on ``BRIGHT_E`` electrons in a fully lit pixel, Gaussian read
noise, gain ``GAIN_E_PER_DN`` electrons per DN, black level, 12-bit clipping.
"""

from __future__ import annotations

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.pixel_grid import PixelGrid
from solver.raster import coverage

PIXEL_MM = 0.02
BRIGHT_E = 1.0e4
READ_E = 5.0
GAIN_E_PER_DN = 3.0
BLACK_DN = 64
FULL_SCALE_DN = 4095


def ideal_image(angles_deg, cube: CubeCorner | None = None, pixel_mm: float = PIXEL_MM,
                margin_px: int = 20):
    """Exact-coverage image of a pose on a grid just around its polygon.

    Returns ``(coverage (H, W), grid, R)``; the grid is centred on the polygon (a multiple
    of the pixel from the apex), so the apex stays at the world origin (t = 0).
    """
    cube = cube or CubeCorner()
    R = rotation_matrix(*np.deg2rad(angles_deg))
    poly = returned_polygon(R, cube)
    grid = frame_grid(poly.vertices, pixel_mm, margin_px)
    cov = coverage(poly.vertices, grid.width, grid.height, pixel_mm,
                   (grid.center_x, grid.center_y))
    return cov, grid, R


def frame_grid(vertices, pixel_mm: float = PIXEL_MM, margin_px: int = 20) -> PixelGrid:
    """The frame of a polygon (world mm): its bounding box plus ``margin_px`` each side,
    centred on it at a multiple of the pixel from the world origin."""
    v = np.asarray(vertices, float)
    lo, hi = v.min(0), v.max(0)
    centre = np.round((lo + hi) / 2.0 / pixel_mm) * pixel_mm
    W = int(np.ceil((hi[0] - lo[0]) / pixel_mm)) + 2 * margin_px
    H = int(np.ceil((hi[1] - lo[1]) / pixel_mm)) + 2 * margin_px
    return PixelGrid(W, H, pixel_mm, float(centre[0]), float(centre[1]))


def sensor_image(cov, rng: np.random.Generator):
    """12-bit DN image of a coverage map (uint16)."""
    e = rng.poisson(BRIGHT_E * cov) + rng.normal(0.0, READ_E, cov.shape)
    return np.clip(np.rint(e / GAIN_E_PER_DN + BLACK_DN), 0, FULL_SCALE_DN).astype(np.uint16)


def random_angles(rng: np.random.Generator, n: int, theta_deg=(0.5, 50.0)):
    """Random poses in degrees: phi uniform, theta uniform in ``theta_deg``, gamma uniform."""
    return np.stack([rng.uniform(0, 360, n), rng.uniform(*theta_deg, n),
                     rng.uniform(-180, 180, n)], -1)
