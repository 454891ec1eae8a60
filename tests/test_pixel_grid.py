"""The image conventions: pixel (u, v), u right (+x), v down (-y), box pixels."""

import numpy as np
import pytest

from solver.errors import SolverError
from solver.pixel_grid import PixelGrid
from solver.raster import coverage


def test_pixel_footprints():
    g = PixelGrid(width=4, height=2, pixel_mm=0.5, center_x=1.0, center_y=-2.0)
    # Pixel (0, 0) covers x in [xc - W/2 p, xc - (W/2 - 1) p], y in [yc + (H/2 - 1) p, yc + H/2 p].
    np.testing.assert_allclose(g.pixel_to_world([0.0, 0.0]), [0.0, -1.5])
    np.testing.assert_allclose(g.pixel_to_world([1.0, 1.0]), [0.5, -2.0])
    np.testing.assert_allclose(g.world_to_pixel([1.0, -2.0]), [2.0, 1.0])  # image centre
    x, y = g.pixel_centers()
    np.testing.assert_allclose(x, [0.25, 0.75, 1.25, 1.75])
    np.testing.assert_allclose(y, [-1.75, -2.25])  # rows go down in y


def test_round_trip():
    g = PixelGrid(17, 9, 0.013, 0.2, 0.3)
    uv = np.random.default_rng(0).uniform(-5, 20, (50, 2))
    np.testing.assert_allclose(g.world_to_pixel(g.pixel_to_world(uv)), uv, atol=1e-12)


def test_raster_lands_in_the_right_pixel():
    # A square filling exactly pixel (u=2, v=0) of a 4 x 2 grid: top row, third column.
    g = PixelGrid(4, 2, 1.0)
    x0, y1 = g.pixel_to_world([2.0, 0.0])
    square = np.array([[x0, y1 - 1], [x0 + 1, y1 - 1], [x0 + 1, y1], [x0, y1]])
    img = coverage(square, 4, 2, 1.0)
    expected = np.zeros((2, 4))
    expected[0, 2] = 1.0
    np.testing.assert_allclose(img, expected, atol=1e-15)


def test_raster_partial_coverage_known_answer():
    # The triangle x + y <= 1 over the unit pixel covers half of it; over its 2 x 2 grid
    # centred at (0.5, 0.5) with pitch 0.5 the quadrants get 7/8... computed by hand:
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    img = coverage(tri, 2, 2, 0.5, (0.5, 0.5))
    # bottom-left quadrant full, top-left and bottom-right half, top-right empty.
    np.testing.assert_allclose(img, [[0.5, 0.0], [1.0, 0.5]], atol=1e-15)


@pytest.mark.parametrize("kwargs", [dict(width=0, height=3), dict(width=3, height=3, pixel_mm=0),
                                    dict(width=2.5, height=3)])
def test_bad_grid(kwargs):
    with pytest.raises(SolverError):
        PixelGrid(**kwargs)
