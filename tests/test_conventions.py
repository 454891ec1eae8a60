"""Every convention of docs/conventions.md (and ../shared/CONVENTIONS.md) pinned by a test."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from solver.conventions import (
    RAD_PER_ARCSEC,
    angles_from_rotation,
    canonical_gamma,
    entrance_normal,
    quaternion_from_rotation,
    rot_z,
    rotation_from_quaternion,
    rotation_matrix,
    rotation_matrix_batch,
)
from solver.cube_corner import CubeCorner, edge_directions
from solver.metrics import angle_errors, geodesic_error, normal_error

DEG = np.pi / 180.0

phis = st.floats(0.0, 359.999)
thetas = st.floats(0.0, 89.0)
gammas = st.floats(-60.0, 59.999)


def test_worked_example_rotation(worked_example):
    # CONVENTIONS.md prints R to 6 decimals: agreement to half a unit in the last place.
    R = rotation_matrix(*worked_example.angles_rad)
    np.testing.assert_allclose(R, worked_example.rotation, atol=worked_example.rotation_atol,
                               rtol=0)


def test_batched_rotation_is_rotation_matrix():
    rng = np.random.default_rng(np.random.SeedSequence(31))
    phi, theta, gamma = (rng.uniform(-4.0, 4.0, 500) for _ in range(3))
    # Same product, entries in closed form: equal to a few rounding errors.
    np.testing.assert_allclose(rotation_matrix_batch(phi, theta, gamma),
                               rotation_matrix(phi, theta, gamma), atol=1e-15)


def test_rotation_is_the_documented_product():
    phi, theta, gamma = 33 * DEG, 21 * DEG, 17 * DEG
    c, s = np.cos(theta), np.sin(theta)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    expected = rot_z(phi) @ Ry @ rot_z(-phi) @ rot_z(gamma)
    np.testing.assert_allclose(rotation_matrix(phi, theta, gamma), expected, atol=1e-15)


@given(phis, thetas, gammas)
def test_rotation_is_proper_orthogonal(phi, theta, gamma):
    R = rotation_matrix(phi * DEG, theta * DEG, gamma * DEG)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


@given(phis, thetas, gammas)
def test_entrance_normal_is_R_z(phi, theta, gamma):
    R = rotation_matrix(phi * DEG, theta * DEG, gamma * DEG)
    expected = [np.sin(theta * DEG) * np.cos(phi * DEG), np.sin(theta * DEG) * np.sin(phi * DEG),
                np.cos(theta * DEG)]
    np.testing.assert_allclose(R[:, 2], expected, atol=1e-15)
    np.testing.assert_allclose(entrance_normal(phi * DEG, theta * DEG), expected, atol=1e-15)


def test_tilt_azimuth_signs():
    # phi = 0 tilts the normal towards +x, phi = 90 deg towards +y (from +x towards +y).
    assert rotation_matrix(0.0, 10 * DEG, 0.0)[0, 2] > 0
    assert rotation_matrix(90 * DEG, 10 * DEG, 0.0)[1, 2] > 0
    assert abs(rotation_matrix(90 * DEG, 10 * DEG, 0.0)[0, 2]) < 1e-15
    # The normal always points towards the instrument (+z) for theta < 90.
    assert rotation_matrix(0.0, 89 * DEG, 0.0)[2, 2] > 0


def test_roll_sign():
    # gamma > 0 turns body +x towards world +y (counter-clockwise seen from the instrument).
    R = rotation_matrix(0.0, 0.0, 30 * DEG)
    np.testing.assert_allclose(R[:, 0], [np.cos(30 * DEG), np.sin(30 * DEG), 0.0], atol=1e-15)


@given(phis, st.floats(0.01, 89.0), gammas)
def test_angles_round_trip(phi, theta, gamma):
    R = rotation_matrix(phi * DEG, theta * DEG, gamma * DEG)
    phi_e, theta_e, gamma_e = angles_from_rotation(R)
    assert theta_e == pytest.approx(theta * DEG, abs=1e-12)
    # phi is recovered to ~1e-15 / sin(theta) rad: the rounding of R over the tilt.
    dphi = np.mod(phi_e - phi * DEG + np.pi, 2 * np.pi) - np.pi
    assert abs(dphi) < 1e-13 / np.sin(theta * DEG)
    dgamma = np.mod(gamma_e - gamma * DEG + np.pi / 3, 2 * np.pi / 3) - np.pi / 3
    assert abs(dgamma) < 1e-13 / np.sin(theta * DEG)
    assert 0 <= phi_e < 2 * np.pi
    assert -np.pi / 3 <= gamma_e < np.pi / 3


@given(phis, gammas)
def test_theta_zero_reports_phi_zero(phi, gamma):
    R = rotation_matrix(phi * DEG, 0.0, gamma * DEG)
    phi_e, theta_e, gamma_e = angles_from_rotation(R)
    assert phi_e == 0.0
    assert theta_e == pytest.approx(0.0, abs=1e-15)
    assert gamma_e == pytest.approx(gamma * DEG, abs=1e-13)


@given(phis, thetas, st.floats(-180.0, 180.0), st.integers(-3, 3))
def test_symmetry_120_degrees(phi, theta, gamma, k):
    R = rotation_matrix(phi * DEG, theta * DEG, gamma * DEG)
    R_sym = R @ rot_z(120 * DEG * k)
    np.testing.assert_allclose(
        R_sym, rotation_matrix(phi * DEG, theta * DEG, (gamma + 120 * k) * DEG), atol=1e-14
    )
    a, b = angles_from_rotation(R), angles_from_rotation(R_sym)
    np.testing.assert_allclose(a, b, atol=1e-9)
    assert geodesic_error(R, R_sym) < 1e-7  # arccos-free metric: ~1e-15 rad expected


def test_canonical_gamma_range_ends():
    g = canonical_gamma(np.deg2rad([-60.0, 60.0, 59.9, 180.0, -180.0, 0.0]))
    np.testing.assert_allclose(np.rad2deg(g), [-60.0, -60.0, 59.9, -60.0, -60.0, 0.0], atol=1e-12)


@given(phis, thetas, gammas)
def test_quaternion_round_trip(phi, theta, gamma):
    R = rotation_matrix(phi * DEG, theta * DEG, gamma * DEG)
    q = quaternion_from_rotation(R)
    assert q[0] >= 0
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(rotation_from_quaternion(q), R, atol=1e-14)


def test_quaternion_known_answer():
    q = quaternion_from_rotation(rot_z(90 * DEG))
    np.testing.assert_allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)], atol=1e-15)
    # A half turn (w = 0) takes the off-diagonal branch.
    q = quaternion_from_rotation(np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(np.abs(q), [0, 1, 0, 0], atol=1e-15)


def test_body_frame():
    e = edge_directions()
    np.testing.assert_allclose(e @ e.T, np.eye(3), atol=1e-15)  # mutually orthogonal edges
    cube = CubeCorner(l=12.1)
    v = cube.entrance_vertices()
    np.testing.assert_allclose(v[:, 2], 12.1, atol=1e-14)  # entrance face in z_b = l
    assert v[0, 0] == pytest.approx(0.0, abs=1e-14) and v[0, 1] > 0  # a vertex at the top
    assert v[1, 1] == pytest.approx(v[2, 1], abs=1e-14)  # lower edge parallel to x_b
    # Inradius d = l / sqrt 2: the lower edge sits at y = -d.
    assert v[1, 1] == pytest.approx(-12.1 / np.sqrt(2), abs=1e-13)
    assert cube.inradius == pytest.approx(12.1 / np.sqrt(2))


def test_geodesic_error_known_answer():
    R = rotation_matrix(10 * DEG, 20 * DEG, 5 * DEG)
    tweak = rotation_matrix(0.0, 3 * RAD_PER_ARCSEC, 0.0)  # 3 arcsec about y
    assert geodesic_error(R, R @ tweak) == pytest.approx(3 * RAD_PER_ARCSEC, rel=1e-9)
    assert geodesic_error(R, R @ rot_z(120 * DEG)) == pytest.approx(0.0, abs=1e-15)
    assert geodesic_error(R, R @ rot_z(60 * DEG)) == pytest.approx(60 * DEG, rel=1e-12)


def test_normal_error_known_answer():
    a = rotation_matrix(0.0, 10 * DEG, 0.0)
    # The roll does not move the normal.
    b = rotation_matrix(0.0, 10 * DEG + 2 * RAD_PER_ARCSEC, 45 * DEG)
    assert normal_error(a, b) == pytest.approx(2 * RAD_PER_ARCSEC, rel=1e-6)


def test_angle_errors():
    true = (np.deg2rad([359.9, 10.0]), np.deg2rad([20.0, 0.5]), np.deg2rad([59.9, 0.0]))
    est = (np.deg2rad([0.1, 50.0]), np.deg2rad([20.001, 0.5]), np.deg2rad([-59.9, 1.0]))
    err = angle_errors(true, est)
    np.testing.assert_allclose(np.rad2deg(err["phi"][0]), 0.2, atol=1e-9)  # wrapped
    assert np.isnan(err["phi"][1])  # theta_true < 1 deg: phi is not scored
    np.testing.assert_allclose(np.rad2deg(err["theta"]), [0.001, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.rad2deg(err["gamma"]), [0.2, 1.0], atol=1e-9)  # mod 120
