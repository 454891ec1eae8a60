"""The pixel-size study: its bound, its scaling, its outputs and its command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.study import pixel_size as ps
from solver.conventions import rotation_matrix
from solver.crb import crb_image, fisher_bound, image_jacobian
from solver.cube_corner import CubeCorner
from solver.pixel_grid import PixelGrid

CUBE = CubeCorner(2.0, 1.51)
POSE = rotation_matrix(*np.deg2rad([30.0, 12.0, 10.0]))


def _grid(p: float, field: float = 4.0) -> PixelGrid:
    from solver.forward import returned_polygon

    c = returned_polygon(POSE, CUBE).centroid
    n = int(round(field / p))
    return PixelGrid(n, n, p, float(c[0]), float(c[1]))


def test_study_bound_uses_the_sensor_noise_and_psf():
    # The study's bound is solver.crb.fisher_bound with the sensor's noise terms; its optics
    # are the sensor's Gaussian PSF (sampled taps, mirror edges), so passing that PSF as an
    # operator gives the same bound to round-off.
    from cornersim.sensor.psf import convolve_separable, gaussian_taps

    sensor = ps.sensor_for(ps.base_sensor(ps.StudyConfig()), "electrons_per_pixel", 0.04, 0.08)
    noise = ps.noise_terms(sensor)
    assert noise["prnu"] == sensor.prnu_percent / 100.0
    assert noise["quant_e"] == pytest.approx(1.0 / sensor.system_gain_dn_per_e)
    jac = image_jacobian(POSE, _grid(0.04), CUBE)
    for sigma in (0.75, 1.3):
        mine = fisher_bound(jac, 5000.0, **noise, blur=sigma)
        ref = fisher_bound(jac, 5000.0, **noise,
                           blur=lambda im, s=sigma: convolve_separable(im, gaussian_taps(s)))
        np.testing.assert_allclose(mine.cov_rotvec, ref.cov_rotvec, rtol=1e-10)
    # Without PRNU and blur it is the image bound of solver.crb.crb_image.
    ref = crb_image(POSE, _grid(0.04), 5000.0, CUBE, dark_e=0.5, read_noise_e=3.0,
                    quant_step_e=2.0)
    mine = fisher_bound(jac, 5000.0, read_e=3.0, dark_e=0.5, quant_e=2.0).sigmas()
    np.testing.assert_allclose([mine["phi"], mine["theta"], mine["gamma"]], ref.sigma_angles,
                               rtol=1e-10)


def test_bound_scaling_exponents():
    # The derivation in the module docstring: with A and the noise fixed per pixel the bound
    # goes as p^1.5; with A ~ p^2 and pure shot noise, as p^0.5. Pixel phases and the
    # polygon's corners make the finite-size images not exactly self-similar, so allow 0.1
    # (a wrong exponent would be off by 0.5 or more).
    ps_ = [0.02, 0.04, 0.08]
    fixed, shot, read = [], [], []
    for p in ps_:
        jac = image_jacobian(POSE, _grid(p), CUBE)
        fixed.append(fisher_bound(jac, 1e4).geodesic_rms)
        shot.append(fisher_bound(jac, 1e4 * (p / 0.08) ** 2).geodesic_rms)
        read.append(fisher_bound(jac, 1e4 * (p / 0.08) ** 2, read_e=10.0).geodesic_rms)
    assert ps.log_slope(ps_, fixed) == pytest.approx(1.5, abs=0.1)
    assert ps.log_slope(ps_, shot) == pytest.approx(0.5, abs=0.1)
    # Read noise matters where the charge is small: it raises the small-pixel bound, so the
    # slope under constant photons falls.
    assert ps.log_slope(ps_, read) < ps.log_slope(ps_, shot) - 0.05


def test_solver_meets_the_study_bound_on_many_frames():
    # The study's bound (its sensor's noise terms, its lit-pixel charge) against the solver's
    # geodesic RMS over 40 noise frames of one pose at the smallest pitch, where the solver's
    # corner exclusions cost least. The RMS of 40 frames x ~1.9 degrees of freedom has a
    # relative standard error of 1 / sqrt(2 * 40 * 1.9) = 0.08: the ratio lies above
    # 1 - 3 * 0.08 - 0.05 (the bound's Gaussian approximations) = 0.71, so a bound twice too
    # large (ratio ~0.58) fails. Above: the statistics (+0.24), the corner exclusions and the
    # noise-free floor (~0.5 arcsec against a 1.35 arcsec bound) allow up to 1.6.
    from cornersim.render import RenderParams, render
    from cornersim.scoring import record_errors
    from cornersim.sensor import apply_sensor
    from solver.solve import SolveOptions, solve_array

    p, n_frames = 0.02, 40
    cfg = ps.StudyConfig(sizes_mm=(p, 0.08), n=1, l=3.0, seed=3, refine=32)
    poses = ps.study_poses(cfg)
    field, centres = ps.layout(cfg, poses)
    pose, centre, W = poses[0], centres[0], ps.width_px(field, p)
    R = rotation_matrix(*np.deg2rad(pose))
    img, _ = render(RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2],
                                 l=cfg.l, n=cfg.index, pixel_mm=p, width=W, height=W,
                                 center=centre, refine=cfg.refine))
    sensor = ps.sensor_for(ps.base_sensor(cfg), "electrons_per_pixel", p, 0.08)
    cube = CubeCorner(cfg.l, cfg.index)
    level = float(np.median(img[img > 0.5 * float(img.max())]))
    bound = fisher_bound(image_jacobian(R, PixelGrid(W, W, p, *centre), cube),
                         level * sensor.electrons_at_unit_irradiance, **ps.noise_terms(sensor))
    opts = SolveOptions(pixel_mm=p, center_x=centre[0], center_y=centre[1], cube=cube)
    geo = []
    for k in range(n_frames):
        rec = solve_array(apply_sensor(img, sensor, ps.frame_seed(cfg.seed, k, p, 0))[0], opts)
        assert rec["status"] == "ok", rec["error"]
        geo.append(record_errors(R, rec)["geodesic"])
    c = bound.cov_rotvec
    dof = np.trace(c) ** 2 / np.trace(c @ c)
    lowest = 1.0 - 3.0 / np.sqrt(2.0 * n_frames * dof) - 0.05
    ratio = np.sqrt(np.mean(np.square(geo))) / bound.geodesic_rms
    assert lowest < ratio < 1.6, (ratio, lowest)


def test_exposure_rules_and_seeds():
    cfg = ps.StudyConfig()
    base = ps.base_sensor(cfg)
    assert base.psf == "none"
    e_small = ps.sensor_for(base, "electrons_per_pixel", 0.01, 0.08)
    e_large = ps.sensor_for(base, "electrons_per_pixel", 0.08, 0.08)
    assert e_small.electrons_at_unit_irradiance == e_large.electrons_at_unit_irradiance
    ph_small = ps.sensor_for(base, "photons_per_mm2", 0.01, 0.08)
    ph_large = ps.sensor_for(base, "photons_per_mm2", 0.08, 0.08)
    # Photons per mm^2 equal: per pixel they go as the pixel area.
    assert ph_small.photons_per_pixel / 0.01**2 == pytest.approx(ph_large.photons_per_pixel
                                                                  / 0.08**2)
    assert ph_large.photons_per_pixel == e_large.photons_per_pixel
    blurred = ps.base_sensor(ps.StudyConfig(psf_sigma_px=1.0))
    assert (blurred.psf, blurred.psf_sigma_px) == ("gaussian", 1.0)
    # Noise seeds: a frame's seed depends on its pose, pitch and rule only.
    seeds = {ps.frame_seed(0, i, p, r) for i in range(3) for p in (0.01, 0.02) for r in (0, 1)}
    assert len(seeds) == 12
    assert ps.frame_seed(5, 1, 0.02, 0) == ps.frame_seed(5, 1, 0.020000000001, 0)


def test_config_errors():
    for kw in ({"sizes_mm": (0.01, -0.02)}, {"sizes_mm": ()}, {"n": 0}, {"l": 0.0},
               {"theta_max_deg": 0.0}, {"psf_sigma_px": 0.5}, {"refine": 3},
               {"sizes_mm": (0.01, 0.01)}):
        with pytest.raises(CornersimError):
            ps.StudyConfig(**kw).validate()
    cfg = ps.StudyConfig(sizes_mm=(0.01, 0.08), n=2, l=2.0, field_mm=3.0)
    with pytest.raises(CornersimError, match="too small"):
        ps.layout(cfg, ps.study_poses(cfg))
    cfg = ps.StudyConfig(sizes_mm=(0.0001,), n=2, l=2.0)
    with pytest.raises(CornersimError, match="pixels per side"):
        ps.layout(cfg, ps.study_poses(cfg))


@pytest.fixture(scope="module")
def small_study():
    # Three pitches an octave apart on a small cube corner, 3 poses: 9 renders, ~10 s (the
    # renderer's default refinement, 32, is faster than the study's 128).
    cfg = ps.StudyConfig(sizes_mm=(0.02, 0.04, 0.08), n=3, l=3.0, seed=3, refine=32)
    return cfg, ps.pixel_size_study(cfg)


def test_study_results(small_study, tmp_path):
    cfg, res = small_study
    assert [e["pixel_mm"] for e in res["sizes"]] == [0.02, 0.04, 0.08]
    field = res["config"]["field_mm"]
    for e in res["sizes"]:
        assert e["width_px"] == round(field / e["pixel_mm"])  # same physical field
        assert e["bias"]["n"] == cfg.n
        for rule in ps.RULES:
            r = e["rules"][rule]
            assert r["n"] == cfg.n and not r["failures"], r["failures"]
            # RMS over 3 poses of an efficient estimator over the bound: sqrt(chi^2_9 / 9)
            # (3 rotation components x 3 poses) lies in [0.44, 1.62] with 99 % probability.
            # The solver leaves out corner pixels and has a noise-free floor (ratios up to
            # ~1.8 at 0.08 mm in the full study), so allow up to 2.5 above; nothing may beat
            # the bound by much.
            assert 0.44 < r["ratio_geodesic"] < 2.5, (e["pixel_mm"], rule, r)
    by = {e["pixel_mm"]: e["rules"] for e in res["sizes"]}
    # At the reference (largest) pitch the two rules are the same exposure.
    assert by[0.08]["photons_per_mm2"]["bright_electrons"] == pytest.approx(
        by[0.08]["electrons_per_pixel"]["bright_electrons"])
    assert by[0.02]["photons_per_mm2"]["bright_electrons"] == pytest.approx(
        by[0.08]["electrons_per_pixel"]["bright_electrons"] / 16.0, rel=1e-3)
    # Slopes: the bound's within 0.15 of the shot-limited exponents (read noise lowers the
    # constant-photons one where the charge is small). The measured ones from 3 poses scatter
    # by ~25 % per point (slope sigma ~0.25, the difference's ~0.35, expected ~1), so only
    # their order is tested.
    s = res["slopes"]
    assert s["electrons_per_pixel"]["crb_geodesic"] == pytest.approx(1.5, abs=0.15)
    assert s["photons_per_mm2"]["crb_geodesic"] == pytest.approx(0.5, abs=0.15)
    assert s["electrons_per_pixel"]["measured_geodesic"] > \
        s["photons_per_mm2"]["measured_geodesic"] + 0.3
    assert s["electrons_per_pixel"]["sizes_fitted_mm"] == [0.02, 0.04, 0.08]
    paths = ps.write_outputs(res, tmp_path / "out", "cmd")
    assert [p.name for p in paths] == ["pixel_size.json", "pixel_size.md", "pixel_size.png"]
    data = json.loads(paths[0].read_text())
    assert data["slopes"] == json.loads(json.dumps(res["slopes"]))
    assert "| 0.04 |" in paths[1].read_text()
    assert paths[2].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cornersim", "study", "pixel-size", *args],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def test_cli_runs(tmp_path):
    out = tmp_path / "study"
    r = _cli("--sizes", "0.04,0.08", "-n", "2", "--l", "3", "--seed", "1", "--refine", "32",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "[4/4]" in r.stderr  # progress
    assert "Log-log slopes" in r.stdout
    data = json.loads((out / "pixel_size.json").read_text())
    assert [e["pixel_mm"] for e in data["sizes"]] == [0.04, 0.08]
    assert data["command"].startswith("cornersim study pixel-size --sizes 0.04,0.08")
    assert (out / "pixel_size.png").stat().st_size > 1000


@pytest.mark.parametrize("args", [
    ["--sizes", "0.01,abc"],
    ["--sizes", "0.01,-0.02"],
    ["--sizes", "0"],
    ["-n", "0"],
    ["--theta-max", "70"],
    ["--sizes", "0.01,0.08", "--l", "2", "--field-mm", "3"],
])
def test_cli_bad_input(args, tmp_path):
    r = _cli(*args, "--out", str(tmp_path / "x"))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "error" in r.stderr
    assert not (tmp_path / "x").exists()  # nothing written


def test_slopes_fit_only_where_measured():
    # A pitch where every solve failed leaves the fit of both the errors and the bound.
    assert ps.log_slope([0.01, 0.02, 0.04], [None, 1.0, 2.0]) == pytest.approx(1.0)
    assert ps.log_slope([0.01, 0.02], [None, 1.0]) is None
