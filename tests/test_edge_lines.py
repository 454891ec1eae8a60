"""The seed's first approach: orientation from the three edge lines (solver.edge_lines).

Judges: the seed's system (1) transcribed here by hand, the project's rotation conventions,
the exact forward model's polygon (solver.forward) and the independent ray trace
(solver.raytrace).
"""

import numpy as np
import pytest
from _solver_images import ideal_image

from solver.conventions import angles_from_rotation, rot_y, rotation_matrix, rotation_matrix_batch
from solver.cube_corner import CubeCorner, edge_directions
from solver.edge_lines import solve_slopes
from solver.edge_lines.angles import (
    angles_from_pyr,
    pyr_from_angles,
    pyr_from_rotation,
    rotation_from_pyr,
)
from solver.edge_lines.closed_form import geodesic, in_domain
from solver.edge_lines.model import (
    corrected_slopes,
    edge_image_vectors,
    model_line_angles,
    printed_slopes,
    wrap_line_angle,
)
from solver.edge_lines.polygon import construction_points, edge_line_angles, solve_polygon_lines
from solver.edge_lines.solve import roots_batch
from solver.errors import SolverError
from solver.forward import returned_polygon_batch
from solver.metrics import geodesic_error
from solver.raytrace import trace

DEG = np.pi / 180.0
#: Rounding of a chain of a few 3x3 products and atan2's: ~1e-15 rad; 1e-12 leaves margin
#: and still fails any wrong sign or axis (those are O(1)).
EXACT = 1e-12
#: The done-when of issue 12: the closed form recovers the pose within 1e-9 rad.
RECOVERY = 1e-9

QUADRANT_ANGLES = np.deg2rad([-150.0, -30.0, 30.0, 150.0])


def _rng(key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([12, key]))


def _random_poses(rng, count, n):
    """Random project rotations in the domain of index n (uniform normal over the hemisphere)."""
    phi = rng.uniform(0, 2 * np.pi, count)
    theta = np.arccos(rng.uniform(0, 1, count))
    gamma = rng.uniform(-np.pi, np.pi, count)
    R = rotation_matrix_batch(phi, theta, gamma)
    return R[in_domain(R, n)]


def _printed_by_hand(P, Y, R):
    """System (1) exactly as the seed prints it (m2, m3 in their split form)."""
    s2 = np.sqrt(2.0)
    m1 = (np.sin(P) * np.cos(Y) / s2 - np.sin(P) * np.sin(Y) * np.cos(R) + np.cos(P) * np.sin(R)) \
        / (np.sin(Y) / s2 + np.cos(Y) * np.cos(R))
    out = [m1]
    for off in (120 * DEG, 240 * DEG):
        den = np.sin(Y) / s2 + np.cos(Y) * np.cos(R + off)
        out.append((np.sin(P) * np.cos(Y) / s2 - np.sin(P) * np.sin(Y) * np.cos(R + off)) / den
                   + np.cos(P) * np.sin(R + off) / den)
    return np.stack(out, -1)


# --- (P, Y, R) <-> (phi, theta, gamma) -------------------------------------------------------

def test_pyr_round_trip_in_every_quadrant():
    P, R = np.meshgrid(QUADRANT_ANGLES, QUADRANT_ANGLES, indexing="ij")
    for Y in np.deg2rad([-60.0, -20.0, 20.0, 60.0]):
        Rm = rotation_from_pyr(P, Y, R)
        assert np.allclose(Rm @ np.swapaxes(Rm, -1, -2), np.eye(3), atol=EXACT)
        assert np.allclose(np.linalg.det(Rm), 1.0, atol=EXACT)
        back = pyr_from_rotation(Rm)
        for got, want in zip(back, (P, np.full_like(P, Y), R), strict=True):
            assert np.max(np.abs(got - want)) < EXACT


def test_angles_round_trip_in_every_quadrant():
    phis = np.deg2rad([20.0, 110.0, 200.0, 290.0])
    gammas = np.deg2rad([-50.0, -10.0, 10.0, 50.0])
    phi, theta, gamma = (a.ravel() for a in np.meshgrid(phis, np.deg2rad([5.0, 40.0]), gammas))
    P, Y, R = pyr_from_angles(phi, theta, gamma)
    back = angles_from_pyr(P, Y, R)
    for got, want in zip(back, (phi, theta, gamma), strict=True):
        assert np.max(np.abs(got - want)) < EXACT
    # And the other way: (P, Y, R) -> angles -> (P, Y, R) with the same roll branch.
    P2, Y2, R2 = pyr_from_angles(*angles_from_pyr(P, Y, R))
    assert np.max(np.abs(wrap_line_angle((R2 - R) / 3.0) * 3.0)) < EXACT  # R modulo 120 deg
    assert np.max(np.abs(P2 - P)) < EXACT and np.max(np.abs(Y2 - Y)) < EXACT


def test_roll_by_120_degrees_is_the_symmetry():
    P, Y, R = np.deg2rad(17.0), np.deg2rad(-23.0), np.deg2rad(41.0)
    base = np.array(angles_from_pyr(P, Y, R))
    for k in (1, 2):
        assert np.allclose(np.array(angles_from_pyr(P, Y, R + k * 120 * DEG)), base, atol=EXACT)
        # gamma + 120 deg is R + 120 deg with P and Y unchanged.
        P2, Y2, R2 = pyr_from_angles(base[0], base[1], base[2] + k * 120 * DEG)
        P1, Y1, R1 = pyr_from_angles(*base)
        assert abs(P2 - P1) < EXACT and abs(Y2 - Y1) < EXACT
        assert abs(np.angle(np.exp(1j * (R2 - R1 - k * 120 * DEG)))) < EXACT
    # And m1, m2, m3 are cycled.
    m = printed_slopes(P, Y, R)
    assert np.allclose(printed_slopes(P, Y, R + 120 * DEG), np.roll(m, -1), rtol=EXACT)


def test_pyr_known_answers():
    """The zero pose and the sense of each turn, in the project's angles."""
    phi, theta, gamma = angles_from_pyr(0.0, 0.0, 0.0)
    assert abs(theta) < EXACT and abs(gamma - 30 * DEG) < EXACT  # -90 deg, reduced mod 120
    # The first edge (m1) is horizontal in the image at the zero pose: slope 0.
    assert abs(printed_slopes(0.0, 0.0, 0.0)[0]) < EXACT
    # Pitch tilts the normal towards image +y, yaw towards image +x, by the angle itself.
    phi, theta, _ = angles_from_pyr(10 * DEG, 0.0, 0.0)
    assert abs(phi - 90 * DEG) < EXACT and abs(theta - 10 * DEG) < EXACT
    phi, theta, _ = angles_from_pyr(0.0, 10 * DEG, 0.0)
    assert abs(phi) < EXACT and abs(theta - 10 * DEG) < EXACT
    # Roll is a turn about the normal: at P = Y = 0 it adds to gamma.
    _, _, gamma = angles_from_pyr(0.0, 0.0, 25 * DEG)
    assert abs(gamma - (25 - 90 + 120) * DEG) < EXACT


# --- system (1): printed, derived, corrected -------------------------------------------------

def test_printed_system_is_the_transcription():
    rng = _rng(1)
    P, Y, R = rng.uniform(-1.2, 1.2, (3, 50))
    assert np.allclose(printed_slopes(P, Y, R), _printed_by_hand(P, Y, R), rtol=1e-12, atol=0)


def test_printed_system_is_the_orthographic_projection_of_the_edges():
    """Slope dy/dx of the image of R e_k, R from the conversions, e_k from the cube."""
    rng = _rng(2)
    P, Y, R = rng.uniform(-1.2, 1.2, (3, 50))
    Rm = rotation_from_pyr(P, Y, R)
    E = np.einsum("nij,kj->nki", Rm, edge_directions())
    direct = np.arctan(E[..., 1] / E[..., 0])
    assert np.max(np.abs(wrap_line_angle(np.arctan(printed_slopes(P, Y, R)) - direct))) < EXACT


def test_printed_pitch_turns_against_the_right_hand_rule():
    """With a right-handed pitch Ry(+P) the printed system would be wrong by O(1)."""
    P, Y, R = 20 * DEG, 10 * DEG, 30 * DEG
    A = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    S = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    Q = A @ rotation_from_pyr(0.0, Y, R) @ S.T  # Rz(Y) Rx(R) in seed coordinates
    seed_right_handed = A.T @ (rot_y(P) @ Q) @ S
    wrong = model_line_angles(seed_right_handed, None)
    printed = np.arctan(printed_slopes(P, Y, R))
    assert np.max(np.abs(wrap_line_angle(wrong - printed))) > 0.01
    assert np.max(np.abs(wrap_line_angle(np.arctan(printed_slopes(-P, Y, R)) - wrong))) < EXACT


@pytest.mark.parametrize("n", [1.0, 1.51, 1.9])
def test_corrected_system_is_the_geometry(n):
    rng = _rng(3)
    P, Y, R = rng.uniform(-0.8, 0.8, (3, 60))
    R = rng.uniform(-np.pi, np.pi, 60)
    geo = model_line_angles(rotation_from_pyr(P, Y, R), n)
    assert np.max(np.abs(wrap_line_angle(np.arctan(corrected_slopes(P, Y, R, n)) - geo))) < EXACT


def test_corrected_lines_are_the_seeds_construction_on_the_forward_polygon():
    """Lines CC', DD', EE' of the exact polygon (solver.forward): the refracted edge images."""
    cube = CubeCorner()
    R = _random_poses(_rng(4), 1000, cube.n)
    b = returned_polygon_batch(R, cube.l, cube.n)
    hexagon = np.all(b.active, axis=1)
    R, ang, off = R[hexagon], b.line_angle[hexagon], b.line_offset[hexagon]
    assert len(R) > 100
    first, second = construction_points(ang, off)
    # C' is C reflected through the centroid.
    assert np.max(np.abs(first + second - 2 * b.centroid[hexagon][:, None])) < 1e-9  # mm
    measured = edge_line_angles(ang, off)
    model = model_line_angles(R, cube.n)
    assert np.max(np.abs(wrap_line_angle(measured - model))) < 1e-11
    # Without refraction they would be wrong (by degrees at these tilts).
    assert np.max(np.abs(wrap_line_angle(measured - model_line_angles(R, None)))) > 0.05


def test_corrected_lines_are_where_the_ray_trace_changes_its_first_face():
    """Across the image of edge k the first back face a beam ray meets changes (raytrace)."""
    cube = CubeCorner()
    for angles in [(10.0, 20.0, 0.0), (230.0, 35.0, 17.0), (75.0, 8.0, -40.0)]:
        R = rotation_matrix(*np.deg2rad(angles))
        b = returned_polygon_batch(R, cube.l, cube.n)
        w = edge_image_vectors(R, cube.n)  # (3, 2): centroid towards the vertex images
        for k in range(3):
            u = w[k] / np.linalg.norm(w[k])
            perp = np.array([-u[1], u[0]])
            s = np.linalg.norm(w[k]) * cube.l * np.sqrt(3.0) * np.array([0.2, 0.5, 0.8])
            on = b.centroid[0] + s[:, None] * u
            eps = 1e-6  # mm, far above rounding, far below the distance to other edges
            left = trace(R, cube, on + eps * perp).faces[:, 0]
            right = trace(R, cube, on - eps * perp).faces[:, 0]
            assert np.all(left != right)
            assert set(left) | set(right) == {0, 1, 2} - {k}
            # And 1e-3 mm off the line on one side both rays agree.
            far = trace(R, cube, on + 1e-3 * perp).faces[:, 0]
            assert np.all(far == left)


# --- the closed form and the roots --------------------------------------------------------------

def test_closed_form_recovers_random_poses_refraction_free():
    R = _random_poses(_rng(5), 3000, 1.0)
    alpha = model_line_angles(R, None)
    roots = roots_batch(alpha, refraction_free=True)
    for Rt, r in zip(R, roots, strict=True):
        assert r.exact
        errs = geodesic(r.R, Rt)
        assert errs.min() < RECOVERY
        # Exactly the pose and its half-turn about the optical axis.
        assert len(r.R) == 2
        twin = r.R[np.argmax(errs)]
        assert geodesic(twin, np.diag([-1.0, -1.0, 1.0]) @ Rt) < RECOVERY


def test_corrected_system_recovers_random_poses():
    n = 1.51
    R = _random_poses(_rng(6), 70, n)
    roots = roots_batch(model_line_angles(R, n), n)
    worst = max(geodesic(r.R, Rt).min() for Rt, r in zip(R, roots, strict=True))
    assert worst < RECOVERY


@pytest.mark.slow
def test_corrected_system_recovers_many_random_poses():
    for n, key in [(1.51, 7), (1.8, 8)]:
        R = _random_poses(_rng(key), 1500, n)
        roots = roots_batch(model_line_angles(R, n), n)
        worst = max(geodesic(r.R, Rt).min() for Rt, r in zip(R, roots, strict=True))
        assert worst < RECOVERY


def test_solve_slopes_gives_the_seeds_angles():
    P, Y, R = 12 * DEG, -7 * DEG, 100 * DEG
    sols = solve_slopes(printed_slopes(P, Y, R), refraction_free=True)
    best = min(sols, key=lambda s: abs(s.P - P) + abs(s.Y - Y) + abs(s.R - R))
    assert abs(best.P - P) < RECOVERY and abs(best.Y - Y) < RECOVERY
    assert abs(best.R - R) < RECOVERY
    phi, theta, gamma = angles_from_pyr(P, Y, R)
    assert abs(best.phi - phi) < RECOVERY and abs(best.gamma - gamma) < RECOVERY
    assert all(s.residual < 1e-12 for s in sols)


@pytest.mark.parametrize("slopes", [[1.0, 2.0], [1.0, np.nan, 0.0], [np.inf, 0.0, 1.0]])
def test_solve_slopes_rejects_bad_input(slopes):
    with pytest.raises(SolverError):
        solve_slopes(slopes)


def test_polygon_construction_recovers_the_pose():
    cube = CubeCorner()
    R = _random_poses(_rng(9), 60, cube.n)
    b = returned_polygon_batch(R, cube.l, cube.n)
    done = 0
    for i in np.flatnonzero(np.all(b.active, axis=1))[:15]:
        _, _, _, Re = solve_polygon_lines(b.line_angle[i], b.line_offset[i], b.centroid[i], cube)
        assert geodesic_error(R[i], Re) < RECOVERY
        done += 1
    assert done >= 10


def test_half_turn_has_the_same_slopes_and_the_centroid_tells():
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad([10.0, 20.0, 0.0]))
    twin = np.diag([-1.0, -1.0, 1.0]) @ R
    assert np.allclose(model_line_angles(R, cube.n), model_line_angles(twin, cube.n), atol=EXACT)
    b = returned_polygon_batch(np.stack([R, twin]), cube.l, cube.n)
    assert np.linalg.norm(b.centroid[0] - b.centroid[1]) > 1.0  # mm: C(20 deg) ~ 1.5 mm each
    phi, theta, gamma = angles_from_rotation(twin)
    assert abs(phi - 190 * DEG) < EXACT and abs(theta - 20 * DEG) < EXACT


def test_normal_conditions_vanish_at_the_true_normal_and_give_its_roll():
    from solver.edge_lines.search import normal_conditions

    n = 1.51
    rng = _rng(10)
    phi, theta, gamma = rng.uniform(0, 2 * np.pi, 20), rng.uniform(0.05, 0.9, 20), \
        rng.uniform(-np.pi, np.pi, 20)
    alpha = model_line_angles(rotation_matrix_batch(phi, theta, gamma), n)
    det, unit, g = normal_conditions(alpha, phi, theta, n)
    assert np.max(np.abs(det)) < EXACT and np.max(np.abs(unit)) < EXACT
    assert np.max(np.abs(np.angle(np.exp(1j * (g - gamma))))) < EXACT
    # A wrong normal breaks them.
    det, unit, _ = normal_conditions(alpha, phi + 0.05, theta, n)
    assert np.min(np.abs(det) + np.abs(unit)) > 1e-6


def test_solve_method_edge_lines_on_an_ideal_image():
    """solve_array --method edge-lines on exact pixel coverage: the polygon's edges are measured
    to ~1e-9 px there (docs/solver.md), so the pose comes back far below an arcsecond; 1e-3
    arcsec still fails any wrong construction or root (those are off by degrees)."""
    from solver.solve import SolveOptions, solve_array

    cov, grid, R = ideal_image((10.0, 20.0, 0.0))
    opts = SolveOptions(pixel_mm=grid.pixel_mm, center_x=grid.center_x, center_y=grid.center_y,
                        method="edge-lines")
    rec = solve_array(cov, opts, quantization_step=0.0)
    assert rec["status"] == "ok" and rec["method"] == "edge-lines", rec["error"]
    assert all(v is None for v in rec["sigma_arcsec"].values())
    assert geodesic_error(R, np.array(rec["rotation"])) * 206264.8 < 1e-3


def test_solve_method_edge_lines_refuses_a_parallelogram():
    from solver.solve import SolveOptions, solve_array

    cov, grid, _ = ideal_image((200.0, 35.0, 17.0))  # a parallelogram (checked below)
    opts = SolveOptions(pixel_mm=grid.pixel_mm, center_x=grid.center_x, center_y=grid.center_y,
                        method="edge-lines")
    rec = solve_array(cov, opts, quantization_step=0.0)
    assert rec["status"] == "error" and "parallelogram" in rec["error"]
