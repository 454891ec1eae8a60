"""The six sub-beams of a corner with dihedral-angle errors against the ray trace."""

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import ARCSEC, CubeCorner
from solver.forward_dihedral import ORDERS, sub_beam_exit, sub_beams, telecentric_image
from solver.raytrace_cube import trace_cube

#: Exact model against the traced path: float64 on ~10 mm (rounding ~1e-14): 1e-9 mm, rad.
TOL_MM = 1e-9
TOL_RAD = 1e-9

CUBES = [
    CubeCorner(dihedral_errors_arcsec=(2.0, -3.0, 5.0)),
    CubeCorner(cut="round", hollow=True, dihedral_errors_arcsec=(10.0, 0.0, 0.0)),
    CubeCorner(cut="hex", wedge_arcsec=900, wedge_azimuth_deg=20,
               dihedral_errors_arcsec=(-4.0, 6.0, 1.0)),
]
POSES = [(0.0, 0.0, 0.0), (30.0, 20.0, 10.0), (200.0, 30.0, -40.0), (123.0, 12.0, 55.0)]


@pytest.mark.parametrize("cube", CUBES, ids=["solid", "hollow_round", "hex_wedge"])
@pytest.mark.parametrize("pose", POSES, ids=lambda p: "phi{:.0f}_th{:.0f}_g{:.0f}".format(*p))
def test_sub_beams_match_ray_trace(cube, pose):
    R = rotation_matrix(*np.deg2rad(pose))
    w = np.random.default_rng(0).uniform(-8, 8, (20000, 2))
    tr = trace_cube(R, cube, w)
    seen = 0
    for beam in sub_beams(R, cube):
        sel = tr.returned & np.all(tr.faces[:, :3] == beam.faces, axis=1)
        if not sel.any():
            continue
        seen += 1
        np.testing.assert_allclose(tr.exit_direction[sel], np.broadcast_to(
            beam.direction, (sel.sum(), 3)), atol=TOL_RAD)
        points, directions = sub_beam_exit(R, cube, w[sel], beam.faces)
        np.testing.assert_allclose(points, tr.exit_point[sel, :2], atol=TOL_MM)
        np.testing.assert_allclose(directions, tr.exit_direction[sel], atol=TOL_RAD)
    assert seen >= 4


@pytest.mark.parametrize("cube", CUBES, ids=["solid", "hollow_round", "hex_wedge"])
def test_first_order_directions(cube):
    # The first-order directions miss the exact ones by second-order terms: products of two
    # face-normal changes (each at most delta_max), through the three reflections and the
    # refraction (n <= 1.51): well inside 20 delta_max^2 (measured below ~9 delta_max^2).
    delta = np.max(np.abs(cube.dihedral_errors_arcsec)) * ARCSEC
    for pose in POSES:
        R = rotation_matrix(*np.deg2rad(pose))
        for beam in sub_beams(R, cube):
            err = np.linalg.norm(beam.first_order - beam.direction)
            assert err < 20 * delta**2
            # ... while the first-order change itself is of order delta, not zero.
            assert np.linalg.norm(beam.first_order - [0, 0, 1]) > 0.1 * delta


@pytest.mark.parametrize("hollow, n", [(True, 1.0), (False, 1.51)])
def test_one_dihedral_error_at_normal_incidence(hollow, n):
    # Yoder's result: with one dihedral angle off by delta, each of the six beams deviates by
    # (2/3) sqrt(6) n delta at normal incidence, to first order.
    delta_arcsec = 10.0
    cube = CubeCorner(hollow=hollow, dihedral_errors_arcsec=(0.0, delta_arcsec, 0.0))
    beams = sub_beams(np.eye(3), cube)
    expected = 2.0 / 3.0 * np.sqrt(6.0) * n * delta_arcsec
    dev = np.array([b.deviation_arcsec for b in beams])
    # Second order: ~ delta^2 / delta = delta = 5e-5 relative.
    np.testing.assert_allclose(dev, expected, rtol=2e-4)


def test_ideal_faces_give_one_beam_along_z():
    for pose in POSES:
        R = rotation_matrix(*np.deg2rad(pose))
        for beam in sub_beams(R, CubeCorner(cut="round")):
            # Rounding of three reflections and two refractions: ~1e-15.
            np.testing.assert_allclose(beam.direction, [0, 0, 1], atol=1e-14)
            assert beam.deviation_arcsec < 1e-9
    assert len(ORDERS) == 6


def test_telecentric_image():
    d = np.array([[np.sin(1e-4), 0.0, np.cos(1e-4)], [0.0, -np.sin(0.02), np.cos(0.02)]])
    shift, ok = telecentric_image(d, defocus_mm=2.0, acceptance_deg=1.0)
    np.testing.assert_allclose(shift, [[2 * np.tan(1e-4), 0.0], [0.0, -2 * np.tan(0.02)]],
                               rtol=1e-14)
    assert ok.tolist() == [True, False]  # 0.02 rad = 1.15 deg is outside 1 deg
