"""A non-transmitting border of the entrance face (``CubeCorner.entrance_chamfer_mm``, what
``cornersim render --chamfer`` draws by default) in the three solve methods.

The border ``u`` narrows every slab by ``u`` about its centre ``B`` (docs/cube_corners.md), so
each edge of the returned polygon moves inward by ``u`` times its projection factor: 0.1 mm
is 3-5 pixels at 0.02-0.03 mm, far beyond any edge's noise. The references are the exact
forward model's lines (:func:`solver.forward.returned_polygon`, which has the border).
"""

import numpy as np
import pytest

from solver.conventions import RAD_PER_ARCSEC, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.polygon import solve_polygon_lines
from solver.forward import returned_polygon
from solver.invert import MISFIT, OK
from solver.metrics import geodesic_error
from solver.seed_method import solve_paper
from solver.solve import solve_features

POSES_DEG = ([30.0, 15.0, 10.0], [100.0, 8.0, 50.0], [200.0, 25.0, -40.0], [281.5, 13.9, 15.8])
#: The inversion's floor on exact lines (docs/solver.md: ~1e-9 arcsec on ideal images).
EXACT_ARCSEC = 1e-6


def _lines(R, cube):
    poly = returned_polygon(R, cube)
    a = poly.edge_normal_angles
    o = poly.edge_distances + np.cos(a) * poly.centroid[0] + np.sin(a) * poly.centroid[1]
    return a, o, poly


@pytest.mark.parametrize("u", [0.1, 0.3])
@pytest.mark.parametrize("angles", POSES_DEG)
def test_least_squares_with_the_border_is_exact(angles, u):
    cube = CubeCorner(12.1, entrance_chamfer_mm=u)
    R = rotation_matrix(*np.deg2rad(angles))
    a, o, _ = _lines(R, cube)
    for t in ((0.0, 0.0), None):  # known apex (fast path), free apex (general path)
        r = solve_features(a[None], o[None], cube=cube, t_xy=t, apex_max_mm=0.1)
        assert r.status[0] == OK
        assert geodesic_error(R, r.R[0]) / RAD_PER_ARCSEC < EXACT_ARCSEC
    # The same lines with the border ignored: 0.1 mm of inward shift is 1000 sigma of the
    # default line covariance (1e-4 mm), so the model does not fit.
    r = solve_features(a[None], o[None], cube=CubeCorner(12.1), t_xy=(0.0, 0.0))
    assert r.status[0] == MISFIT


@pytest.mark.parametrize("angles", POSES_DEG)
def test_seed_method_with_the_border_is_within_its_bisection_width(angles):
    cube = CubeCorner(12.1, entrance_chamfer_mm=0.1)
    R = rotation_matrix(*np.deg2rad(angles))
    a, _, poly = _lines(R, cube)
    d = poly.edge_distances[None]  # the seed's features: distances from the centroid
    sol = solve_paper(a[None], d, cube, poly.centroid[None])
    R_est = rotation_matrix(sol.phi[0], sol.theta[0], sol.gamma[0])
    # The double bisection stops at 1 arcsec brackets (docs/solver.md: noise-free 0.1-0.3").
    assert geodesic_error(R, R_est) / RAD_PER_ARCSEC < 1.0
    sol0 = solve_paper(a[None], d, CubeCorner(12.1), poly.centroid[None])
    R0 = rotation_matrix(sol0.phi[0], sol0.theta[0], sol0.gamma[0])
    assert not np.isfinite(sol0.phi[0]) or geodesic_error(R, R0) / RAD_PER_ARCSEC > 30.0


@pytest.mark.parametrize("angles", POSES_DEG)
def test_edge_lines_of_the_polygon_correct_for_the_border(angles):
    # The bordered triangle shrinks about the face's centre, not about B: CC' is not the
    # edge's line (~0.5 deg off at u = 0.1 mm, l = 12.1 mm); the solver moves the edges back
    # out by the border's image at its estimate, three passes (each ~1e-3 of the last).
    cube = CubeCorner(12.1, entrance_chamfer_mm=0.1)
    R = rotation_matrix(*np.deg2rad(angles))
    a, o, poly = _lines(R, cube)
    assert len(a) == 6
    *_, R_est = solve_polygon_lines(a, o, poly.centroid, cube)
    assert geodesic_error(R, R_est) / RAD_PER_ARCSEC < 1e-3
    *_, R0 = solve_polygon_lines(a, o, poly.centroid, CubeCorner(12.1))
    assert geodesic_error(R, R0) / RAD_PER_ARCSEC > 30.0
