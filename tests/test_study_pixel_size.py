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
from solver.crb import crb_image
from solver.cube_corner import CubeCorner
from solver.pixel_grid import PixelGrid

CUBE = CubeCorner(2.0, 1.51)
POSE = rotation_matrix(*np.deg2rad([30.0, 12.0, 10.0]))


def _grid(p: float, field: float = 4.0) -> PixelGrid:
    from solver.forward import returned_polygon

    c = returned_polygon(POSE, CUBE).centroid
    n = int(round(field / p))
    return PixelGrid(n, n, p, float(c[0]), float(c[1]))


def test_bound_equals_solver_crb_without_prnu():
    # With no PRNU and no blur, the study's bound is solver.crb.crb_image: same model, same
    # derivatives; only round-off differs.
    grid = _grid(0.04)
    cov0, derivs = ps.image_derivatives(POSE, CUBE, grid)
    mine = ps.bound(POSE, cov0, derivs, 5000.0, read_e=3.0, dark_e=0.5, quant_e=2.0)
    ref = crb_image(POSE, grid, 5000.0, CUBE, dark_e=0.5, read_noise_e=3.0, quant_step_e=2.0)
    np.testing.assert_allclose([mine["phi"], mine["theta"], mine["gamma"]], ref.sigma_angles,
                               rtol=1e-6)
    assert mine["geodesic"] == pytest.approx(ref.geodesic_rms, rel=1e-6)
    # The normal moves under rotations about axes normal to it only: its bound is smaller.
    assert 0 < mine["normal"] < mine["geodesic"]


def test_bound_scaling_exponents():
    # The derivation in the module docstring: with A and the noise fixed per pixel the bound
    # goes as p^1.5; with A ~ p^2 and pure shot noise, as p^0.5. Pixel phases and the
    # polygon's corners make the finite-size images not exactly self-similar, so allow 0.1
    # (a wrong exponent would be off by 0.5 or more).
    ps_ = [0.02, 0.04, 0.08]
    fixed, shot = [], []
    for p in ps_:
        cov0, derivs = ps.image_derivatives(POSE, CUBE, _grid(p))
        fixed.append(ps.bound(POSE, cov0, derivs, 1e4)["geodesic"])
        shot.append(ps.bound(POSE, cov0, derivs, 1e4 * (p / 0.08) ** 2)["geodesic"])
    assert ps.log_slope(ps_, fixed) == pytest.approx(1.5, abs=0.1)
    assert ps.log_slope(ps_, shot) == pytest.approx(0.5, abs=0.1)
    # Read noise matters where the charge is small: it raises the small-pixel bound, so the
    # slope under constant photons falls.
    read = [ps.bound(POSE, *ps.image_derivatives(POSE, CUBE, _grid(p)),
                     1e4 * (p / 0.08) ** 2, read_e=10.0)["geodesic"] for p in ps_]
    assert ps.log_slope(ps_, read) < ps.log_slope(ps_, shot) - 0.05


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
