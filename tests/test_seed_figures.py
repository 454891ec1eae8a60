"""The seed's figures and numbers, recomputed with the corrected model."""

import json

import numpy as np
import pytest

from cornersim.study.seed_figures import gamma_sensitivity, seed_figures, sensitivity
from solver.conventions import RAD_PER_ARCSEC, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon_batch
from solver.seed_method import seed_features


def test_seed_figures_written_with_their_numbers(tmp_path):
    summary = seed_figures(tmp_path, grid_points=61)
    for name in summary["figures"]:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "seed_figures.json").read_text()) == summary
    # The seed's 340 steps count log2(100 * 3600)^2; its own 90-degree bracket needs 19^2.
    assert summary["bisection_steps"] == 361
    # Mean sensitivity over [0, 60]^2 with the corrected model: 3.7e-5 mm per arcsec
    # (the seed's printed p gives its "about 5e-5"). A 61-point grid changes the mean by <1 %.
    assert summary["mean_delta_mm_per_arcsec"] == pytest.approx(3.72e-5, rel=0.02)


def test_sensitivity_matches_a_finite_difference_of_the_exact_model():
    # Delta is the change of the two edge distances x_p (lower side) and y_p (150-degree
    # side) per arcsecond of tilt. Recompute it from the exact model: the forward model's
    # polygon at the seed's angle psi = 90 deg + gamma - phi (gamma = 0) and at one
    # arcsecond more tilt. The two agree to the rounding of the edge distances (~1e-14 mm,
    # test_seed_method) over a Delta of ~4e-5 mm: 1e-6 relative leaves room for nothing else.
    cube = CubeCorner()
    psi = np.deg2rad(np.array([10.0, 35.0, 50.0]))
    theta = np.deg2rad(np.array([20.0, 5.0, 40.0]))

    def edge_distances(t):
        R = rotation_matrix(0.5 * np.pi - psi, t, np.zeros_like(t))
        f = seed_features(returned_polygon_batch(R, cube.l, cube.n))
        return f["x_p"], f["y_p"]

    (x0, y0), (x1, y1) = edge_distances(theta), edge_distances(theta + RAD_PER_ARCSEC)
    exact = np.hypot(x1 - x0, y1 - y0)
    np.testing.assert_allclose(sensitivity(cube, psi, theta), exact, rtol=1e-6)
    # The seed's scale: a few 1e-5 mm per arcsecond (its mean "about 5e-5").
    assert np.all((1e-5 < exact) & (exact < 1e-4))


def test_gamma_sensitivity_is_near_one():
    # gamma_p follows gamma one-to-one up to the projection: cos(theta) .. 1/cos(theta).
    dg = gamma_sensitivity(np.deg2rad(np.linspace(-15, 75, 91))) / np.deg2rad(1 / 3600)
    assert np.all(dg > np.cos(np.deg2rad(20)) - 1e-6)
    assert np.all(dg < 1 / np.cos(np.deg2rad(20)) + 1e-6)
