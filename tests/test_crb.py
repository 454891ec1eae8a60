"""Cramér–Rao bound: scaling laws, and the solver's noisy accuracy against it."""

from __future__ import annotations

import numpy as np
import pytest
from _solver_images import BRIGHT_E, GAIN_E_PER_DN, READ_E, ideal_image, sensor_image

from solver.conventions import RAD_PER_ARCSEC
from solver.crb import crb_image, fisher_bound, image_jacobian, optics_operator
from solver.cube_corner import CubeCorner
from solver.invert import invert_lines
from solver.measure import measure_polygon
from solver.metrics import angle_errors, geodesic_error
from solver.seed_method import solve_paper
from solver.solve import features_of

SMALL = CubeCorner(l=3.0)  # a small cube corner keeps the default tests fast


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


def _dof(cov):
    """Degrees of freedom of ``|omega|^2`` for ``omega ~ N(0, cov)``: ``tr(C)^2 / tr(C^2)``.

    ``|omega|^2`` has mean ``tr C`` and variance ``2 tr C^2``, so the RMS of ``N`` samples has
    the relative standard error ``1 / sqrt(2 N dof)`` (1 <= dof <= 3).
    """
    return float(np.trace(cov) ** 2 / np.trace(cov @ cov))


#: Allowance below the bound beyond the statistics: the bound's Gaussian approximations of the
#: Poisson and quantisation noise and the central-difference derivatives (a few per cent).
BOUND_ALLOWANCE = 0.05


def _lowest_ratio(n_samples):
    """Lowest RMS / bound ratio an efficient estimator reaches, 3 standard errors down.

    The RMS of ``n_samples`` Gaussian errors has the relative standard error
    ``1 / sqrt(2 n_samples)``; :data:`BOUND_ALLOWANCE` below that.
    """
    return 1.0 - 3.0 / np.sqrt(2.0 * n_samples) - BOUND_ALLOWANCE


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
    out = {"geo": np.sqrt(np.mean(geo**2)), "crb_geo": crb.geodesic_rms,
           "dof_geo": _dof(crb.cov_rotvec)}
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
    n_images = 48
    out = _noisy_trial((40.0, 15.0, 5.0), SMALL, n_images, 3)
    assert out["geo"] < 1.0 * RAD_PER_ARCSEC * 4  # the small cube's polygon is 4x smaller
    assert out["geo"] < 1.5 * 1.6 * out["crb_geo"]  # loose statistical margin
    # 48 images x ~2 degrees of freedom: the solver must not beat the bound (a bound twice
    # too large fails here: the ratio would be ~0.55).
    assert out["geo"] > _lowest_ratio(n_images * out["dof_geo"]) * out["crb_geo"]


@pytest.mark.slow
@pytest.mark.parametrize("angles_deg", [(10.0, 20.0, 0.0), (250.0, 8.0, 40.0),
                                        (130.0, 35.0, -50.0), (320.0, 45.0, 10.0)])
def test_noisy_default_cube_within_1p5_crb(angles_deg):
    out = _noisy_trial(angles_deg, CubeCorner(), 40, 99)
    assert out["geo"] < 1.0 * RAD_PER_ARCSEC
    assert _lowest_ratio(40 * out["dof_geo"]) * out["crb_geo"] < out["geo"] < 1.5 * out["crb_geo"]
    for k in ("phi", "theta", "gamma"):
        assert _lowest_ratio(40) * out["crb_" + k] < out[k] < 1.5 * out["crb_" + k], (k, out)


# -- the general bound: image Jacobian + Fisher bound -------------------------------------------

def _jacobian_case(pixel_mm=0.04):
    cov, grid, R = ideal_image((40.0, 15.0, 5.0), SMALL, pixel_mm=pixel_mm)
    return grid, R, image_jacobian(R, grid, SMALL, translation=True)


def test_general_bound_without_prnu_or_blur_is_crb_image():
    # One Jacobian serves every exposure; with PRNU 0 and no optics the general bound is the
    # image bound of the same pose (the same sums in the same order: round-off only).
    grid, R, jac = _jacobian_case()
    for bright, noise in ((1e4, {}), (3e3, {"read_e": 4.0, "dark_e": 2.0, "quant_e": 3.0})):
        for free in (False, True):
            mine = fisher_bound(jac, bright, free_translation=free, **noise)
            ref = crb_image(R, grid, bright, SMALL, dark_e=noise.get("dark_e", 0.0),
                            read_noise_e=noise.get("read_e", 0.0),
                            quant_step_e=noise.get("quant_e", 0.0), free_translation=free)
            np.testing.assert_allclose(mine.cov_angles, ref.cov_angles, rtol=1e-10)
            np.testing.assert_allclose(mine.cov_rotvec, ref.cov_rotvec, rtol=1e-10)
    s = fisher_bound(jac, 1e4).sigmas()
    np.testing.assert_allclose([s["phi"], s["theta"], s["gamma"]],
                               fisher_bound(jac, 1e4).sigma_angles, rtol=1e-12)
    # The normal moves under rotations about axes normal to it only: its bound is smaller.
    assert 0 < s["normal"] < s["geodesic"]
    # PRNU only adds variance.
    assert fisher_bound(jac, 1e4, prnu=0.01).geodesic_rms > fisher_bound(jac, 1e4).geodesic_rms


def test_bound_phi_is_nan_below_one_degree():
    cov, grid, R = ideal_image((40.0, 0.5, 5.0), SMALL, pixel_mm=0.04)
    s = fisher_bound(image_jacobian(R, grid, SMALL), 1e4).sigmas()
    assert np.isnan(s["phi"]) and np.isfinite(s["theta"]) and np.isfinite(s["gamma"])


def test_blur_makes_the_bound_larger():
    # A blurred edge carries less information about its position (lower slope, same noise).
    _, _, jac = _jacobian_case()
    sharp = fisher_bound(jac, 1e4, read_e=5.0).geodesic_rms
    blurred = [fisher_bound(jac, 1e4, read_e=5.0, blur=s).geodesic_rms for s in (0.75, 1.5)]
    assert sharp < blurred[0] < blurred[1]
    # The same Gaussian given as a kernel or as an operator is the same bound.
    r = int(np.ceil(4 * 1.5))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / 1.5) ** 2)
    k /= k.sum()
    as_kernel = fisher_bound(jac, 1e4, read_e=5.0, blur=np.outer(k, k)).geodesic_rms
    assert as_kernel == pytest.approx(blurred[1], rel=1e-9)
    op = optics_operator(1.5)
    assert fisher_bound(jac, 1e4, read_e=5.0, blur=op).geodesic_rms == blurred[1]


def test_doubling_the_light_at_pure_shot_noise_divides_the_bound_by_sqrt2():
    # Pure shot noise: var_i = A c_i and d mu_i / d omega = A d c_i, so F_omega scales as A
    # (the levels' rows scale as 1/sqrt(A), which does not change the omega block's inverse).
    # Exact but for the variance floor (MIN_VARIANCE) of unlit pixels, whose coverage
    # round-off (~1e-12) gives derivatives of ~1e-7 that do not scale with the light: ~1e-5
    # here. A wrong law (1/A, or no change) would be off by 40 % or more.
    _, _, jac = _jacobian_case()
    a, b = fisher_bound(jac, 5e3), fisher_bound(jac, 1e4)
    assert a.geodesic_rms / b.geodesic_rms == pytest.approx(np.sqrt(2.0), rel=1e-4)
    np.testing.assert_allclose(a.sigma_angles / b.sigma_angles, np.sqrt(2.0), rtol=1e-4)


def test_bound_input_errors():
    grid, R, _ = _jacobian_case()
    jac = image_jacobian(R, grid, SMALL)  # no translation derivatives
    with pytest.raises(ValueError, match="translation"):
        fisher_bound(jac, 1e4, free_translation=True)
    with pytest.raises(ValueError, match="odd square"):
        optics_operator(np.ones((4, 4)) / 16)
    with pytest.raises(ValueError, match="sigma"):
        optics_operator(-1.0)
    assert optics_operator(None) is None and optics_operator(0.0) is None
