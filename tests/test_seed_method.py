"""The seed paper's method over the corrected model: its equations, its example, its limits."""

import numpy as np
import pytest

from solver.conventions import RAD_PER_ARCSEC, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon_batch
from solver.metrics import geodesic_error
from solver.seed_method import (
    SEED_BRACKET,
    SEED_TOLERANCE,
    bisection_steps,
    corrected_X,
    seed_features,
    solve_paper,
    solve_seed_features,
)

DEG = np.pi / 180.0
CUBE = CubeCorner(12.1, 1.51)


def _poses(seed, count, theta_lo, theta_hi):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    return (rng.uniform(0, 2 * np.pi, count), rng.uniform(theta_lo, theta_hi, count) * DEG,
            rng.uniform(-np.pi / 3, np.pi / 3, count))


def printed_p(phi, theta):
    """The seed's projection factor as printed (garbled: it mixes the line's two axes)."""
    a = np.sqrt(np.cos(phi) ** 2 + np.sin(phi) ** 2 * np.cos(theta) ** 2)
    b = np.sqrt(np.sin(phi) ** 2 + np.cos(phi) ** 2 * np.cos(theta) ** 2)
    c = np.sin(phi) * np.cos(phi) * (np.cos(theta) ** 2 - 1) / (a * b)
    return a * np.sin(np.arccos(c))


def test_corrected_X_is_the_exact_edge_distance():
    # x_p (lower side) and y_p (150-degree side) of the exact model equal the corrected X at
    # psi = 90 deg + gamma - phi and psi - 120 deg, to rounding (~1e-14 mm on 10 mm).
    phi, theta, gamma = _poses(1, 3000, 0.0, 55.0)
    batch = returned_polygon_batch(rotation_matrix(phi, theta, gamma), CUBE.l, CUBE.n)
    f = seed_features(batch)
    psi = 0.5 * np.pi + gamma - phi
    lower, side150 = batch.active[:, 4], batch.active[:, 2]
    np.testing.assert_allclose(f["x_p"][lower], corrected_X(psi, theta, CUBE)[lower], atol=1e-12)
    np.testing.assert_allclose(f["y_p"][side150],
                               corrected_X(psi - 120 * DEG, theta, CUBE)[side150], atol=1e-12)
    # Equation (4): gamma_p = arctan(tan(psi) cos(theta)) - psi + gamma, modulo 180 degrees.
    g4 = np.arctan(np.tan(psi) * np.cos(theta)) - psi + gamma
    diff = np.mod(f["gamma_p"] - g4 + np.pi / 2, np.pi) - np.pi / 2
    np.testing.assert_allclose(diff, 0.0, atol=1e-12)


def test_printed_projection_factor_is_wrong():
    # The printed p is off from the exact edge distance by far more than the seed's own
    # 6e-4 mm measurement resolution: the correction matters.
    psi, theta = 80 * DEG, 20 * DEG
    theta_n = np.arcsin(np.sin(theta) / CUBE.n)
    printed = (CUBE.inradius - CUBE.l * np.cos(psi) * np.tan(theta_n)) * printed_p(psi, theta)
    assert abs(printed - corrected_X(psi, theta, CUBE)) > 1e-2


def test_seed_example_is_recovered_with_its_iteration_count():
    # The seed's example: x_p = X(10 deg, 20 deg), y_p = X(110 deg, 20 deg), gamma = 0.
    x_p = corrected_X(10 * DEG, 20 * DEG, CUBE)
    y_p = corrected_X(110 * DEG, 20 * DEG, CUBE)
    sol = solve_seed_features(x_p, y_p, 0.0, CUBE)
    assert sol.ok
    # Bisection to a 1-arcsec bracket: the midpoint is within half of it.
    assert abs(sol.psi - 10 * DEG) <= 0.5 * RAD_PER_ARCSEC
    assert abs(sol.theta_raw - 20 * DEG) <= 0.5 * RAD_PER_ARCSEC
    # 19 halvings of the 90-degree bracket per bisection: 19^2 = 361 (the seed: ~340, counting
    # log2(100 * 3600)^2 for a 100-degree bracket).
    assert bisection_steps(SEED_BRACKET, SEED_TOLERANCE) == 19
    assert sol.iterations == 361


def test_seed_example_pose_in_project_conventions():
    # The pose (phi, theta, gamma) = (10, 20, 0) deg of this project, through its exact image.
    R = rotation_matrix(10 * DEG, 20 * DEG, 0.0)
    batch = returned_polygon_batch(R, CUBE.l, CUBE.n)
    sol = solve_paper(batch.line_angle, batch.line_distance, CUBE, centroid=batch.centroid)
    assert sol.ok[0]
    R_est = rotation_matrix(sol.phi, sol.theta, sol.gamma)[0]
    assert geodesic_error(R, R_est) < 1.0 * RAD_PER_ARCSEC


def test_unlabelled_hexagons_are_solved_to_the_bisection_tolerance():
    phi, theta, gamma = _poses(3, 1500, 1.0, 45.0)
    R = rotation_matrix(phi, theta, gamma)
    batch = returned_polygon_batch(R, CUBE.l, CUBE.n)
    hexagon = batch.active.all(axis=1)
    sol = solve_paper(batch.line_angle[hexagon], batch.line_distance[hexagon], CUBE,
                      centroid=batch.centroid[hexagon])
    assert np.all(sol.ok)
    err = geodesic_error(R[hexagon], rotation_matrix(sol.phi, sol.theta, sol.gamma))
    # Each bisection stops within half an arcsec; the two errors combine into the rotation.
    assert np.max(err) < 1.0 * RAD_PER_ARCSEC


def test_shape_alone_leaves_the_half_turn_open():
    # Without the centroid, (phi, gamma) and (phi + 180, gamma + 180) give the same shape: the
    # seed's branch is kept and about half of random poses come out turned by 180 degrees.
    phi, theta, gamma = _poses(4, 400, 5.0, 40.0)
    R = rotation_matrix(phi, theta, gamma)
    batch = returned_polygon_batch(R, CUBE.l, CUBE.n)
    flipped = returned_polygon_batch(rotation_matrix(phi + np.pi, theta, gamma + np.pi),
                                     CUBE.l, CUBE.n)
    np.testing.assert_allclose(flipped.line_distance, batch.line_distance, atol=1e-12)
    hexagon = batch.active.all(axis=1)
    sol = solve_paper(batch.line_angle[hexagon], batch.line_distance[hexagon], CUBE)
    err = geodesic_error(R[hexagon], rotation_matrix(sol.phi, sol.theta, sol.gamma))
    wrong = np.mean(err > 1 * DEG)
    assert 0.2 < wrong < 0.8


@pytest.mark.parametrize("pose", [(29.8, 47.6, 59.85), (207.8, 49.4, -0.62)])
def test_known_failures_near_the_aperture_limit(pose):
    # Near theta ~ 48-50 deg with psi ~ 0 (mod 120 deg) the seed's curves cross more than once
    # in its bracket and the double bisection finds no sign change: reported, not wrong.
    R = rotation_matrix(*np.deg2rad(pose))
    batch = returned_polygon_batch(R, CUBE.l, CUBE.n)
    assert batch.active.all()
    sol = solve_paper(batch.line_angle, batch.line_distance, CUBE, centroid=batch.centroid)
    assert not sol.ok[0]
    assert np.isnan(sol.phi[0])
