"""Cramér–Rao bound: scaling laws, and the solver's noisy accuracy against it."""

from __future__ import annotations

import numpy as np
import pytest
from _solver_images import BRIGHT_E, GAIN_E_PER_DN, READ_E, ideal_image, sensor_image

from solver.conventions import RAD_PER_ARCSEC
from solver.crb import crb_image, rotvec_matrix
from solver.cube_corner import CubeCorner
from solver.invert import invert_lines
from solver.measure import measure_polygon
from solver.metrics import angle_errors, geodesic_error
from solver.seed_method import solve_paper
from solver.solve import features_of

SMALL = CubeCorner(l=3.0)  # a small cube corner keeps the default tests fast


def test_rotvec_matrix_is_a_rotation():
    R = rotvec_matrix([0.1, -0.2, 0.3])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)


def test_crb_scales_with_light_and_is_positive():
    _, grid, R = ideal_image((10.0, 20.0, 0.0), SMALL)
    a = crb_image(R, grid, 1e4, SMALL)
    b = crb_image(R, grid, 4e4, SMALL)
    assert np.all(np.linalg.eigvalsh(a.cov_rotvec) > 0)
    # Pure shot noise: the bound falls as 1 / sqrt(light).
    np.testing.assert_allclose(b.geodesic_rms / a.geodesic_rms, 0.5, rtol=5e-3)
    # Read noise and a free apex position only make it worse.
    assert crb_image(R, grid, 1e4, SMALL, read_noise_e=20.0).geodesic_rms > a.geodesic_rms
    assert crb_image(R, grid, 1e4, SMALL, free_translation=True).geodesic_rms > a.geodesic_rms


def _noisy_trial(angles_deg, cube, n_images, seed):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    cov, grid, R = ideal_image(angles_deg, cube)
    crb = crb_image(R, grid, BRIGHT_E, cube, read_noise_e=READ_E, quant_step_e=GAIN_E_PER_DN)
    ms = [measure_polygon(sensor_image(cov, rng), grid, quantization_step=1.0)
          for _ in range(n_images)]
    res = invert_lines(features_of(ms), cube, scale_mm=grid.pixel_mm)
    assert np.all(res.ok)
    truth = np.deg2rad(angles_deg)
    geo = geodesic_error(R, res.R)
    ae = angle_errors(tuple(truth), (res.phi, res.theta, res.gamma))
    out = {"geo": np.sqrt(np.mean(geo**2)), "crb_geo": crb.geodesic_rms}
    for i, k in enumerate(("phi", "theta", "gamma")):
        out[k] = np.sqrt(np.mean(ae[k] ** 2))
        out["crb_" + k] = crb.sigma_angles[i]
    if all(m.n_edges == 6 for m in ms):
        sp = solve_paper(np.array([m.line_angles for m in ms]),
                         np.array([m.line_distances for m in ms]), cube,
                         np.array([m.centroid for m in ms]))
        from solver.conventions import rotation_matrix

        out["seed_geo"] = np.sqrt(np.mean(geodesic_error(
            R, rotation_matrix(sp.phi, sp.theta, sp.gamma)) ** 2))
    return out


def test_noisy_small_cube_near_the_bound():
    out = _noisy_trial((40.0, 15.0, 5.0), SMALL, 12, 3)
    assert out["geo"] < 1.0 * RAD_PER_ARCSEC * 4  # the small cube's polygon is 4x smaller
    assert out["geo"] < 1.5 * 1.6 * out["crb_geo"]  # 12 images: loose statistical margin


@pytest.mark.slow
@pytest.mark.parametrize("angles_deg", [(10.0, 20.0, 0.0), (250.0, 8.0, 40.0),
                                        (130.0, 35.0, -50.0), (320.0, 45.0, 10.0)])
def test_noisy_default_cube_within_1p5_crb(angles_deg):
    out = _noisy_trial(angles_deg, CubeCorner(), 40, 99)
    assert out["geo"] < 1.0 * RAD_PER_ARCSEC
    assert out["geo"] < 1.5 * out["crb_geo"]
    for k in ("phi", "theta", "gamma"):
        assert out[k] < 1.5 * out["crb_" + k], (k, out)
