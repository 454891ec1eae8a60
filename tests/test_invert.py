"""Inversion of edge lines: closed-form line model, round trips, degeneracies."""

from __future__ import annotations

import numpy as np
import pytest

from solver.conventions import RAD_PER_ARCSEC, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon_batch
from solver.invert import (
    AMBIGUOUS_TILT,
    BAD_INPUT,
    MISFIT,
    OK,
    THETA_ZERO,
    LineFeatures,
    centroid_radius,
    invert_lines,
    line_model,
    theta_from_centroid_radius,
)
from solver.metrics import geodesic_error


def _poses(seed: int, n: int, theta_max_deg: float = 50.0):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    phi = rng.uniform(0, 2 * np.pi, n)
    theta = np.deg2rad(rng.uniform(0.5, theta_max_deg, n))
    gamma = rng.uniform(-np.pi, np.pi, n)
    return phi, theta, gamma, rng


def _features(R, t=None, rng=None, sa=0.0, so=0.0):
    b = returned_polygon_batch(R, 12.1, 1.51, t)
    n = len(R)
    na = rng.normal(0, sa, (n, 6)) if rng is not None else 0.0
    no = rng.normal(0, so, (n, 6)) if rng is not None else 0.0
    ang = np.where(b.active, b.line_angle + na, np.nan)
    off = np.where(b.active, b.line_offset + no, np.nan)
    return LineFeatures.from_arrays(ang, off, sigma_angle=max(sa, 1e-7),
                                    sigma_offset=max(so, 1e-6)), b


def test_line_model_matches_forward_model():
    phi, theta, gamma, rng = _poses(1, 500, 60.0)
    t = rng.normal(0, 2, (500, 2))
    b = returned_polygon_batch(rotation_matrix(phi, theta, gamma), 12.1, 1.51, t)
    lm = line_model(phi, theta, gamma - phi, 12.1, 1.51, t, derivatives=False)
    v = b.valid
    assert v.sum() > 400
    d_ang = np.angle(np.exp(1j * (lm.alpha - b.line_angle)))[v]
    assert np.max(np.abs(d_ang)) < 1e-13
    assert np.max(np.abs(lm.offset - b.line_offset)[v]) < 1e-12
    assert np.max(np.abs(lm.centroid - b.centroid)[v]) < 1e-12


def test_line_model_jacobian_matches_differences():
    phi, theta, gamma, rng = _poses(2, 200)
    t = rng.normal(0, 2, (200, 2))
    psi = gamma - phi
    lm = line_model(phi, theta, psi, 12.1, 1.51, t)
    h = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        lp = line_model(phi + d[0], theta + d[1], psi + d[2], 12.1, 1.51, t, False)
        lq = line_model(phi - d[0], theta - d[1], psi - d[2], 12.1, 1.51, t, False)
        np.testing.assert_allclose(lm.d_alpha[k], (lp.alpha - lq.alpha) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(lm.d_offset[k], (lp.offset - lq.offset) / (2 * h), atol=1e-6)


def test_centroid_radius_inverse_and_worked_example(worked_example):
    th = np.deg2rad(np.linspace(0, 80, 200))
    r = centroid_radius(th, 12.1, 1.51)
    assert np.all(np.diff(r) > 0)
    np.testing.assert_allclose(theta_from_centroid_radius(r, 12.1, 1.51), th, atol=1e-12)
    # CONVENTIONS.md worked example: |centroid| = C(theta); both centroid coordinates are
    # rounded to 5e-7 mm, so their norm to sqrt(2) * 5e-7 < 1e-6 mm.
    we = worked_example
    C = centroid_radius(we.angles_rad[1], we.l_mm, we.n)
    assert abs(C - np.hypot(*we.centroid_mm)) < np.sqrt(2.0) * we.mm_atol


def test_round_trip_exact_lines_hexagons_and_parallelograms():
    phi, theta, gamma, _ = _poses(3, 3000, 55.0)
    R = rotation_matrix(phi, theta, gamma)
    feats, b = _features(R)
    res = invert_lines(feats)
    ok = b.valid
    n_par = np.sum(b.active.sum(1) == 4)
    assert n_par > 100  # parallelograms are covered
    assert np.all(res.status[ok] == OK)
    assert np.max(geodesic_error(R[ok], res.R[ok])) < 1e-6 * RAD_PER_ARCSEC
    assert np.all(res.gamma[ok] >= -np.pi / 3) and np.all(res.gamma[ok] < np.pi / 3)


def test_noisy_lines_covariance_is_honest():
    phi, theta, gamma, rng = _poses(4, 4000)
    R = rotation_matrix(phi, theta, gamma)
    feats, b = _features(R, rng=rng, sa=2e-6, so=2e-5)
    res = invert_lines(feats)
    assert np.all(res.ok)
    err = geodesic_error(R, res.R)
    # Predicted geodesic variance from the angle covariance, via theta: compare theta alone.
    z = (res.theta - theta) / res.sigma[:, 1]
    assert 0.9 < np.std(z) < 1.1
    assert np.sqrt(np.mean(err**2)) < 2 * RAD_PER_ARCSEC


def test_theta_near_zero_is_flagged_and_still_right():
    R = rotation_matrix(np.array([0.3, 0.0]), np.array([1e-9, 0.0]), np.array([0.2, -0.4]))
    feats, _ = _features(R)
    feats = LineFeatures(feats.angle, feats.offset, feats.cov * 1e6, feats.valid)
    res = invert_lines(feats)
    assert np.all(res.status == THETA_ZERO)
    assert np.max(geodesic_error(R, res.R)) < 0.01 * RAD_PER_ARCSEC


def test_tilt_sign_ambiguity_with_free_translation():
    # The mirror pose D R Rz(60 deg) D has the same polygon shape (lines about the centroid).
    phi, theta, gamma, rng = _poses(5, 50)
    R = rotation_matrix(phi, theta, gamma)
    D = np.diag([1.0, 1.0, -1.0])
    Rm = D @ R @ rotation_matrix(0.0, 0.0, np.pi / 3) @ D
    b, bm = returned_polygon_batch(R, 12.1, 1.51), returned_polygon_batch(Rm, 12.1, 1.51)
    key = np.argsort(b.line_angle, 1)
    keym = np.argsort(bm.line_angle, 1)
    np.testing.assert_allclose(np.take_along_axis(b.line_distance, key, 1),
                               np.take_along_axis(bm.line_distance, keym, 1), atol=1e-12)
    np.testing.assert_allclose(b.centroid, -bm.centroid, atol=1e-12)  # told apart by t only
    t = rng.normal(0, 0.05, (50, 2))
    feats, _ = _features(R, t)
    res = invert_lines(feats, t_xy=None)
    assert np.all(res.status == AMBIGUOUS_TILT)
    err = np.minimum(geodesic_error(R, res.R), geodesic_error(Rm, res.R))
    assert np.max(err) < 1e-3 * RAD_PER_ARCSEC
    # Where the true offset is small against the centroid shift C(theta), the smaller-|t|
    # rule picks the truth.
    clear = centroid_radius(theta, 12.1, 1.51) > 2.0 * np.linalg.norm(t, axis=1)
    assert clear.sum() > 30
    assert np.max(geodesic_error(R[clear], res.R[clear])) < 1e-3 * RAD_PER_ARCSEC


def test_bad_input_and_misfit():
    R = rotation_matrix(0.2, 0.3, 0.1)[None]
    feats, _ = _features(R)
    three = LineFeatures(feats.angle[:, :3], feats.offset[:, :3], feats.cov[:, :3],
                         feats.valid[:, :3])
    assert invert_lines(three).status[0] == BAD_INPUT
    # Lines of a cube with another l do not fit l = 12.1.
    wrong = invert_lines(feats, cube=CubeCorner(l=11.0), scale_mm=0.02)
    assert wrong.status[0] == MISFIT
    assert np.isnan(wrong.phi[0])


@pytest.mark.parametrize("t", [(0.0, 0.0), (0.3, -0.2)])
def test_known_translation(t):
    phi, theta, gamma, _ = _poses(6, 200)
    R = rotation_matrix(phi, theta, gamma)
    feats, _ = _features(R, np.broadcast_to(t, (200, 2)))
    res = invert_lines(feats, t_xy=t)
    assert np.all(res.status == OK)
    assert np.max(geodesic_error(R, res.R)) < 1e-6 * RAD_PER_ARCSEC


def _shuffled_correlated(seed, n, t=None):
    """Noisy lines with correlated covariances, columns in random order (NaN pads anywhere)."""
    phi, theta, gamma, rng = _poses(seed, n, 55.0)
    R = rotation_matrix(phi, theta, gamma)
    b = returned_polygon_batch(R, 12.1, 1.51, t)
    sa, so, rho = 2e-6, 2e-5, 0.6
    cov = np.zeros((n, 6, 2, 2))
    cov[..., 0, 0], cov[..., 1, 1] = sa**2, so**2
    cov[..., 0, 1] = cov[..., 1, 0] = rho * sa * so
    noise = rng.multivariate_normal(np.zeros(2), cov[0, 0], (n, 6))
    ang = np.where(b.active, b.line_angle + noise[..., 0], np.nan)
    off = np.where(b.active, b.line_offset + noise[..., 1], np.nan)
    perm = np.argsort(rng.random((n, 6)), axis=1)
    ang, off = np.take_along_axis(ang, perm, 1), np.take_along_axis(off, perm, 1)
    return LineFeatures.from_arrays(ang, off, cov), b, R


@pytest.mark.parametrize("t", [(0.0, 0.0), (0.3, -0.2)])
def test_fast_path_agrees_with_general_path(t):
    from solver.invert.fast import invert_fast
    from solver.invert.general import invert_general

    n = 3000
    feats, b, R = _shuffled_correlated(7, n, np.broadcast_to(t, (n, 2)))
    assert np.sum(b.active.sum(1) == 4) > 100
    _, acc = invert_fast(feats, CubeCorner(), t, 1e-8, True, 1.0)
    assert np.all(acc[b.valid])  # the fast path proves every ordinary row
    fast = invert_lines(feats, t_xy=t)
    slow = invert_general(feats, CubeCorner(), np.broadcast_to(t, (n, 2)), 40, 1e-8, True, 1.0)
    np.testing.assert_array_equal(fast.status, slow.status)
    np.testing.assert_array_equal(fast.edges_used, slow.edges_used)
    ok = slow.ok
    assert ok.sum() > 0.9 * n
    # The same least-squares minimum (both converged far below the noise), same covariance.
    assert np.max(geodesic_error(fast.R[ok], slow.R[ok])) < 1e-3 * RAD_PER_ARCSEC
    assert np.sqrt(np.mean(geodesic_error(R[ok], fast.R[ok]) ** 2)) < 2 * RAD_PER_ARCSEC
    np.testing.assert_allclose(fast.sigma[ok], slow.sigma[ok], rtol=1e-3)
    np.testing.assert_allclose(fast.chi2[ok], slow.chi2[ok], rtol=1e-4, atol=1e-6)
    np.testing.assert_allclose(fast.residual_mm[ok], slow.residual_mm[ok], rtol=1e-4,
                               atol=1e-10)
    assert np.all(fast.gamma[ok] >= -np.pi / 3) and np.all(fast.gamma[ok] < np.pi / 3)
    # Each line matched to a model line the forward model has active (up to the 120-degree
    # symmetry, which shifts the index by 2).
    li = fast.line_index[ok]
    assert np.all((li >= 0) == feats.valid[ok])


def test_fast_path_hands_odd_rows_to_the_general_path(monkeypatch):
    import solver.invert as inv
    import solver.invert.inversion as driver
    from solver.invert.general import invert_general

    monkeypatch.setattr(driver, "FAST_CHUNK", 64)  # several blocks, odd rows in each
    n = 300
    feats, b, R = _shuffled_correlated(8, n)
    ang, off, cov, valid = (a.copy() for a in (feats.angle, feats.offset, feats.cov,
                                               feats.valid))
    rng = np.random.default_rng(np.random.SeedSequence(9))
    odd = rng.choice(n, 40, replace=False)
    three, swap, far = odd[:10], odd[10:20], odd[20:30]
    valid[three, :] &= np.arange(6) < 3  # 3 lines at most: bad input
    # One line turned by 40 degrees: not centrally symmetric any more.
    k = np.argmax(valid[swap], axis=1)
    ang[swap, k] += np.deg2rad(40.0)
    off[far] *= 1.1  # lines of a larger cube: misfit
    feats2 = LineFeatures(ang, off, cov, valid)
    res = inv.invert_lines(feats2, scale_mm=0.02)
    ref = invert_general(feats2, CubeCorner(), np.zeros((n, 2)), 40, 1e-8, True, 0.02)
    np.testing.assert_array_equal(res.status, ref.status)
    assert np.all(res.status[three] == BAD_INPUT)
    assert not np.any(res.ok[far])
    rest = np.setdiff1d(np.flatnonzero(b.valid), odd)
    assert np.all(res.status[rest] == OK)
    assert np.max(geodesic_error(res.R[rest], ref.R[rest])) < 1e-3 * RAD_PER_ARCSEC
    assert np.all(np.isnan(res.phi[~res.ok])) and np.all(np.isfinite(res.phi[res.ok]))


def test_line_parity_is_the_slab_side():
    # cos(mu_j + psi) = parity_j cos(beta_j + psi) for every psi: the fast path relies on it.
    from solver.invert.line_model import BETA, MU, PARITY

    np.testing.assert_allclose(np.cos(MU), PARITY * np.cos(BETA), atol=1e-15)
    np.testing.assert_allclose(np.sin(MU), PARITY * np.sin(BETA), atol=1e-15)


def test_general_path_in_chunks_equals_one_block(monkeypatch):
    # A free apex takes the general path; blocks of rows are solved independently.
    import solver.invert.inversion as driver

    feats, _ = _features(rotation_matrix(*_poses(12, 90)[:3]))
    whole = invert_lines(feats, t_xy=None)
    assert np.all(whole.status == AMBIGUOUS_TILT)
    monkeypatch.setattr(driver, "CHUNK", 32)
    parts = invert_lines(feats, t_xy=None)
    np.testing.assert_array_equal(parts.status, whole.status)
    np.testing.assert_array_equal(parts.R, whole.R)
