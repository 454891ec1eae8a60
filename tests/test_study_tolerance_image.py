"""Image points of the tolerance study: the raster with dark bands against the exact
membership test, and the perfect corner solved from pixels."""

import numpy as np
import pytest

from cornersim.study.tolerance.bias import errors_arcsec
from cornersim.study.tolerance.image import PIXEL_MM, _pieces, clip, solve_image
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward_lines import returned_mask
from solver.raster import coverage

R = rotation_matrix(*np.deg2rad((20.0, 20.0, 7.0)))


def test_clip_keeps_the_half_plane():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    half = clip(square, np.array([1.0, 0.0]), 0.25)
    assert np.allclose(sorted(map(tuple, half)), [(0, 0), (0, 1), (0.25, 0), (0.25, 1)])


def test_banded_raster_matches_the_exact_membership():
    # Inclusion-exclusion of convex pieces: a pixel fully covered must be all lit by the
    # forward model's membership test (docs/cube_corners.md §5), an empty one all dark;
    # the test samples the corners and centre of each such pixel.
    cube = CubeCorner(chamfer_mm=0.2)
    pieces, poly = _pieces(R, cube)
    size, p = 200, 0.05
    centre = poly.mean(axis=0)
    img = sum(s * coverage(q, size, size, p, centre) for s, q in pieces)
    v, u = np.mgrid[0:size, 0:size]
    x0 = centre[0] + (u - size / 2) * p
    y1 = centre[1] - (v - size / 2) * p
    for frac in ((0.5, 0.5), (0.02, 0.02), (0.98, 0.98), (0.02, 0.98), (0.98, 0.02)):
        w = np.column_stack([(x0 + frac[0] * p).ravel(), (y1 - frac[1] * p).ravel()])
        lit = returned_mask(R, cube, w).reshape(size, size)
        assert np.all(lit[img > 1 - 1e-9]), frac
        assert not np.any(lit[img < 1e-9]), frac
    # The bands are cut out: three bands ~18 mm long and ~0.2 mm (4 px) wide hold ~2 fully
    # dark pixels across, ~2000 in all, inside the fully lit outline.
    outline = coverage(poly, size, size, p, centre)
    assert np.sum((outline > 1 - 1e-9) & (img < 1e-9)) > 1000


@pytest.mark.parametrize("method, bound", [("lsq", 1e-4), ("paper", 1.0)])
def test_perfect_corner_from_pixels(method, bound):
    # Exact coverage in float32: edge positions good to ~1e-7 of a pixel (2e-9 mm), so the
    # lsq angles to ~4e-5 arcsec; the seed's method stops its bisection at 1 arcsec.
    R_est, why = solve_image(R, CubeCorner(), CubeCorner(), method)
    assert R_est is not None, why
    assert errors_arcsec(R, R_est)["geodesic"] < bound
    assert PIXEL_MM == 0.02
