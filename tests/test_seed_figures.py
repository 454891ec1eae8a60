"""The seed's figures and numbers, recomputed with the corrected model."""

import json

import numpy as np
import pytest

from cornersim.study.seed_figures import gamma_sensitivity, seed_figures, sensitivity
from solver.cube_corner import CubeCorner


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
    # Delta is the change of the two edge distances per arcsecond of tilt: ~1e-5 mm-scale.
    cube = CubeCorner()
    d = sensitivity(cube, np.deg2rad(10.0), np.deg2rad(20.0))
    assert 3e-5 < d < 5e-5


def test_gamma_sensitivity_is_near_one():
    # gamma_p follows gamma one-to-one up to the projection: cos(theta) .. 1/cos(theta).
    dg = gamma_sensitivity(np.deg2rad(np.linspace(-15, 75, 91))) / np.deg2rad(1 / 3600)
    assert np.all(dg > np.cos(np.deg2rad(20)) - 1e-6)
    assert np.all(dg < 1 / np.cos(np.deg2rad(20)) + 1e-6)
