"""The tilted face's defocus in the optical fit (solver.imagefit.defocus) against the image stage.

Reference: ``cornersim.optics.form_image`` (the pipeline's image stage, which blurs every
sub-pixel source with the transfer of its own depth by Chebyshev interpolation in depth) on the
exact coverage of the returned polygon on a 3x finer grid, with the face's depth map
(``solver.optics.defocus_map``). The model blends images of the whole polygon at the depth
nodes on the image side, a different route.
"""

import numpy as np
import pytest

from cornersim.optics import form_image
from solver.conventions import rotation_matrix
from solver.crb import fisher_bound, image_jacobian
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.defocus import edge_depths, face_defocus
from solver.imagefit.fit import measure_polygon_optics
from solver.imagefit.lines import lines_of_polygon
from solver.optics import OpticalSystem, defocus_map, optics_transfer
from solver.pixel_grid import PixelGrid
from solver.raster import coverage

CUBE = CubeCorner(l=6.0)
POSE = (30.0, 30.0, 10.0)
K = 3


def _line_error_px(m, v, p):
    from tests.test_imagefit_fit import line_error_px

    return float(np.max(line_error_px(m, v))) * (0.02 / p)


@pytest.fixture(scope="module")
def tilted():
    R = rotation_matrix(*np.deg2rad(POSE))
    v = returned_polygon(R, CUBE).vertices
    c = v.mean(0)
    grid = PixelGrid(560, 500, 0.02, float(c[0]), float(c[1]))
    system = OpticalSystem()  # incoherent, defocus on, focus through B
    fine = coverage(v, grid.width * K, grid.height * K, grid.pixel_mm / K, (c[0], c[1]))
    depth = defocus_map(grid, K, R, CUBE, None, system.focus_mm)
    img = form_image(fine, system, grid.pixel_mm, K, depth_mm=depth, precision="double")
    return R, v, grid, system, 100.0 + 1000.0 * img


def test_edge_depths_span_the_tilted_face(tilted):
    R, v, grid, system, _ = tilted
    ang, off = lines_of_polygon(v)
    z = edge_depths(ang, off, R, CUBE)
    # The face's depth is linear: tan(30 deg) times the distance along the tilt from B, so
    # the midpoints of opposite edges (symmetric about B) have opposite depths.
    np.testing.assert_allclose(z[:3], -z[3:], atol=1e-12)
    assert 1.0 < np.max(np.abs(z)) < 4.0


@pytest.mark.slow
def test_defocus_model_removes_the_in_focus_bias(tilted):
    R, v, grid, system, img = tilted
    ang, off = lines_of_polygon(v)
    order = np.argsort(ang)
    depth = face_defocus(ang[order], off[order], R, CUBE, system)
    tf = optics_transfer(system)
    m = measure_polygon_optics(img, grid, tf, system.cutoff, defocus=depth)
    m0 = measure_polygon_optics(img, grid, tf, system.cutoff)
    err, err0 = _line_error_px(m, v, grid.pixel_mm), _line_error_px(m0, v, grid.pixel_mm)
    print("line error with / without the defocus model (px):", err, err0)
    # The routes differ in where the depth acts (source side vs image side: the far tails),
    # in the image stage's depth tolerance (1e-5) and its sub-pixel edges (k = 3: 4e-4 px,
    # docs/optics.md).
    assert err < 2e-3, err
    assert err0 > 3.0 * err, (err0, err)


def test_the_bound_of_a_defocused_image_is_larger():
    # A blurrier image carries less information: the bound with the face's defocus must
    # exceed the in-focus one (measured ratio in docs/optics.md), but defocus of a few mm
    # (about one depth of focus) cannot make it many times larger.
    cube = CubeCorner(l=3.0)
    R = rotation_matrix(*np.deg2rad((30.0, 40.0, 10.0)))
    v = returned_polygon(R, cube).vertices
    c = v.mean(0)
    grid = PixelGrid(240, 220, 0.02, float(c[0]), float(c[1]))
    b = {}
    for defocus in (False, True):
        system = OpticalSystem(defocus=defocus, focus_mm=3.0)
        jac = image_jacobian(R, grid, cube, optics=system)
        b[defocus] = fisher_bound(jac, 1e4, read_e=5.0).geodesic_rms
    assert 1.02 < b[True] / b[False] < 3.0, b
