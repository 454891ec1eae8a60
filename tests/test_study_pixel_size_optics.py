"""The pixel-size study through diffraction-limited optics: floors, error bars, cameras, CLI.

The optics-aware bound itself (its 2.35x at NA 0.0087 and 0.02 mm, its approach to the
box-pixel bound) is pinned in tests/test_crb_optics.py; here the study's use of it.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cornersim.study import pixel_size as ps
from cornersim.study.pixel_size import cameras as cams
from cornersim.study.pixel_size.diffraction import floor_pitch
from cornersim.study.pixel_size.run import rms_se_arcsec
from solver.conventions import ARCSEC_PER_RAD


def test_floor_pitch_of_known_curves():
    # y = sqrt(1 + p / p0) levels off as p -> 0. The floor is the smallest value computed,
    # y0 = y(p_min), and the curve reaches 1.1 y0 where 1 + p / p0 = (1.1 y0)^2. On a grid of
    # sqrt(2) steps the log-log interpolation of this smooth curve is off by well under 1 % of
    # the pitch (its log-log curvature over one step is small).
    p0 = 0.05
    grid = list(0.001 * np.sqrt(2.0) ** np.arange(14))
    f = floor_pitch(grid, [math.sqrt(1 + p / p0) for p in grid])
    assert f["floor_pitch_mm"] == grid[0] and f["floor_at_smallest"]
    y0 = math.sqrt(1 + grid[0] / p0)
    assert f["pitch_within_mm"] == pytest.approx(p0 * ((1.1 * y0) ** 2 - 1), rel=0.01)
    # A minimum inside the range (read noise makes small pixels cost): the floor is that
    # minimum and the pitch lies above it.
    y = [math.sqrt(1 + p / p0 + (0.002 / p) ** 2) for p in grid]
    f = floor_pitch(grid, y)
    assert not f["floor_at_smallest"]
    assert f["floor_arcsec"] == pytest.approx(min(y))
    assert f["pitch_within_mm"] > f["floor_pitch_mm"]
    # A curve within 10 % everywhere has no such pitch.
    assert floor_pitch(grid, [1.0 + 0.001 * k for k in range(14)])["pitch_within_mm"] is None


def test_rms_standard_error_is_the_sampling_spread():
    # Geodesic errors of an efficient estimator: |omega| with omega ~ N(0, s^2 I_3), so
    # e^2 = s^2 chi^2_3 and se(RMS) -> RMS / sqrt(2 N 3). Over 400 repeats of N = 20 the
    # spread of the RMS must match the mean estimated se within 15 % (the spread's own
    # relative error over 400 repeats is 1 / sqrt(800) = 3.5 %, the se's bias at N = 20 a few %).
    rng = np.random.default_rng(np.random.SeedSequence(10))
    s, n = 1e-5, 20
    rms, se = [], []
    for _ in range(400):
        g = np.linalg.norm(rng.normal(0.0, s, (n, 3)), axis=1)
        rows = [{"geodesic": v} for v in g]
        rms.append(math.sqrt(np.mean(g**2)) * ARCSEC_PER_RAD)
        se.append(rms_se_arcsec(rows))
    assert np.std(rms, ddof=1) == pytest.approx(np.mean(se), rel=0.15)
    assert np.mean(se) == pytest.approx(np.mean(rms) / math.sqrt(2 * n * 3), rel=0.1)
    assert rms_se_arcsec([{"geodesic": 1e-5}]) is None  # one value has no spread


def test_camera_pitch_and_exposures():
    cam = cams.CAMERAS[1]  # 3.45 um, 10500 e-, 12 bits
    assert cams.object_pitch_mm(cam, 0.5) == pytest.approx(0.0069)
    assert cam.quant_e() == pytest.approx(10500.0 / 4095.0)
    # The scene's light per mm^2 is the preset's: at the reference pitch a lit pixel gets
    # qe * photons * level; at half the pitch a quarter; never above the well fill.
    e = cams.lit_electrons(cam, cams.SCENE_REFERENCE_MM, 0.9, 1000.0)
    assert e["scene"] == pytest.approx(0.6 * 1000.0 * 0.9)
    half = cams.lit_electrons(cam, cams.SCENE_REFERENCE_MM / 2, 0.9, 1000.0)
    assert half["scene"] == pytest.approx(e["scene"] / 4)
    assert cams.lit_electrons(cam, 1.0, 0.9, 1e6)["scene"] == e["well"] == 0.7 * 10500.0


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "cornersim", "study", "pixel-size", *args],
                          capture_output=True, text=True, timeout=300)


def _slope(x, y):
    return math.log(y[1] / y[0]) / math.log(x[1] / x[0])


def test_cli_quick_bounds_show_the_diffraction_floor(tmp_path):
    out = tmp_path / "q"
    r = _cli("--quick", "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "pixel_size.json").read_text())
    # The study's contract keys stay; the optics add theirs.
    for key in ("config", "poses_deg", "sizes", "slopes", "seconds", "explanation", "command",
                "curves", "cameras"):
        assert key in data, key
    for name in ("pixel_size.png", "pixel_size_na.png", "pixel_size_cameras.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "Floors (constant photons per mm^2)" in (out / "pixel_size.md").read_text()
    c = data["curves"]
    x = c["pixel_mm"]
    assert x == [0.01, 0.04]
    (na,) = c["na"]
    # Incoherent imaging is a linear blur of the coverage, which never adds information: every
    # optics-aware bound is at least the box-pixel one (central differences: 1e-3).
    for curve in ("electrons_per_pixel", "photons_per_mm2", "photons_per_mm2_shot"):
        assert min(np.divide(na[curve], c["box"][curve])) > 1 - 1e-3, curve
    # Constant photons per mm^2, shot noise only. Box pixels: error ~ p^0.5 (measured 0.50).
    # Through NA 0.0087 (lambda / NA = 0.073 mm, 1.8 to 7 pixels) the information per mm^2
    # saturates: the curve is nearly flat (measured 0.08). The 0.04 mm image is the 0.01 mm one
    # binned 4 x 4 over the same field, which cannot add information: slope >= 0 (Gaussian
    # approximation of the Poisson noise: 0.01 allowed).
    assert _slope(x, c["box"]["photons_per_mm2_shot"]) == pytest.approx(0.5, abs=0.1)
    assert -0.01 < _slope(x, na["photons_per_mm2_shot"]) < 0.25
    # Constant electrons per pixel: the box bound goes as p^1.5; once the PSF spans several
    # pixels each edge's information grows only as the pixel count along it, error ~ p^1
    # (measured 1.08 over 1.8 to 7 px of PSF).
    assert _slope(x, na["electrons_per_pixel"]) < _slope(x, c["box"]["electrons_per_pixel"]) - 0.2
    f = c["floors"][f"{na['na']:.6g}"]["photons_per_mm2_shot"]
    assert f["floor_arcsec"] == pytest.approx(min(na["photons_per_mm2_shot"]))
    (cam,) = data["cameras"]
    assert cam["number"] == 2 and cam["pixel_mm"] == pytest.approx(0.0069)
    for exp in ("well", "scene"):
        assert cam[exp]["optics_arcsec"] > cam[exp]["box_arcsec"] * (1 - 1e-3)
    # The well-filled camera has more light than the scene gives it at 0.0069 mm: a lower bound.
    assert cam["well"]["lit_e"] > cam["scene"]["lit_e"]
    assert cam["well"]["optics_arcsec"] < cam["scene"]["optics_arcsec"]


@pytest.mark.parametrize("args", [
    ["--optics", "diffraction", "--psf-sigma-px", "1"],
    ["--optics", "diffraction", "--na", "0"],
    ["--optics", "diffraction", "--na", "0.01,1.5"],
    ["--optics", "diffraction", "--cameras", "9"],
    ["--optics", "diffraction", "--measure-na", "0.01,0.02"],
    ["--optics", "lens"],
    ["--no-measure"],
    ["--quick", "--magnifications", "0"],
])
def test_cli_bad_optics_input(args, tmp_path):
    r = _cli(*args, "--out", str(tmp_path / "x"))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_measured_point_goes_through_the_optics():
    # One pose at 0.02 mm on a 2 mm part, rendered through NA 0.0087 and solved with the
    # solver's optical fit: its known-apex bound is the optics-aware one (the bound curve's
    # value at the same pitch, to the lit levels' difference, < 2 %), well above the box-pixel
    # bound (the factor ~2.4 of tests/test_crb_optics.py), and every frame is solved. The
    # bound it is scored against is the free-apex one (what the solver fits): a nuisance
    # parameter only widens it, by 1.14-1.17 on the optics check (docs/optics.md).
    cfg = ps.StudyConfig(sizes_mm=(0.02,), n=1, l=2.0, optics="diffraction", refine=32,
                         nas=(ps.StudyConfig.measure_na,), bound_sizes_mm=(0.02,), bound_n=1,
                         cameras=(), reference_mm=0.08)
    res = ps.pixel_size_study(cfg)
    (entry,) = res["sizes"]
    (na,) = res["curves"]["na"]
    for rule in ps.RULES:
        r = entry["rules"][rule]
        assert r["n"] == 1 and not r["failures"], r["failures"]
        known = r["crb_known_apex_arcsec"]["geodesic"]
        assert known == pytest.approx(na[rule][0], rel=0.02)
        assert known > 1.8 * res["curves"]["box"][rule][0]
        assert 1.0 <= r["crb_arcsec"]["geodesic"] / known < 1.5
    assert entry["bias"]["n"] == 1
