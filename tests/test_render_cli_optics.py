"""``cornersim render``'s optics and camera options, run for real in a subprocess."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from cornersim.io import read_exr

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
POSE = ("--phi", "10", "--theta", "20", "--gamma", "0", "--l", "2")
SMALL = ("--width", "48", "--height", "48")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cornersim", "render", *POSE, *SMALL, *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_diffraction_render_labels_its_optics(tmp_path):
    out = tmp_path / "d.exr"
    r = _run("--pixel-size", "0.08", "--optics", "diffraction", "--na", "0.01",
             "--illumination", "coherent", "--defocus", "off", "--focus-mm", "0.5",
             "--fill-factor", "0.8", "--out", str(out))
    assert r.returncode == 0, r.stderr
    label = json.loads((tmp_path / "d.json").read_text())
    optics = label["optics"]
    assert optics["model"] == "diffraction"
    # The --na given is the system's NA exactly: no round trip through an angle.
    assert (optics["na"], optics["illumination"], optics["defocus"]) == (0.01, "coherent", False)
    assert (optics["focus_mm"], optics["fill_factor"]) == (0.5, 0.8)
    # One stop: the renderer's acceptance is asin(NA).
    assert label["acceptance_deg"] == pytest.approx(math.degrees(math.asin(0.01)), rel=1e-12)
    # The camera's grid, not the supersampled one.
    assert (label["pixel_mm"], label["width"], label["height"]) == (0.08, 48, 48)
    assert read_exr(out).shape == (48, 48)


def test_sensor_pitch_and_magnification_give_the_pixel_size(tmp_path):
    out = tmp_path / "m.exr"
    r = _run("--sensor-pitch-um", "5", "--magnification", "0.0625", "--optics", "ideal",
             "--out", str(out))
    assert r.returncode == 0, r.stderr
    # 5 um / 0.0625 = 80 um in object space.
    assert json.loads((tmp_path / "m.json").read_text())["pixel_mm"] == pytest.approx(0.08)


@pytest.fixture(scope="module")
def default_and_ideal(tmp_path_factory):
    """The same pose rendered with no optics option, and with ``--optics ideal``."""
    d = tmp_path_factory.mktemp("default")
    runs = {name: _run("--pixel-size", "0.08", *extra, "--out", str(d / f"{name}.exr"))
            for name, extra in (("default", ()), ("ideal", ("--optics", "ideal")))}
    for r in runs.values():
        assert r.returncode == 0, r.stderr
    return d, runs


def test_ideal_and_acceptance_keep_the_geometric_image(default_and_ideal, tmp_path):
    d, _ = default_and_ideal
    b = tmp_path / "b.exr"
    assert _run("--pixel-size", "0.08", "--optics", "ideal", "--acceptance", "0.5",
                "--out", str(b)).returncode == 0
    assert np.array_equal(read_exr(d / "ideal.exr"), read_exr(b))
    assert json.loads((d / "ideal.json").read_text())["optics"] == {"model": "ideal"}


def test_the_default_is_the_diffraction_limited_incoherent_image(default_and_ideal):
    # The physical default (issue 10, item 6): diffraction at the default stop (NA = sin 0.5
    # deg, also the renderer's acceptance), incoherent light, defocus on, focused through B.
    d, runs = default_and_ideal
    assert "optics diffraction" in runs["default"].stdout
    label = json.loads((d / "default.json").read_text())
    optics = label["optics"]
    assert optics["model"] == "diffraction"
    assert optics["na"] == pytest.approx(math.sin(math.radians(0.5)), rel=1e-12)
    assert (optics["illumination"], optics["defocus"], optics["focus_mm"]) == (
        "incoherent", True, 0.0)
    assert (optics["fill_factor"], optics["wavelength_nm"]) == (1.0, 632.8)
    assert label["acceptance_deg"] == pytest.approx(0.5, rel=1e-12)
    # The Airy blur (lambda / (2 NA) = 36 um, half a pixel) spreads each edge over more
    # pixels: the blurred image differs from the box-pixel one by a sizeable part of the level.
    diff, geo = read_exr(d / "default.exr"), read_exr(d / "ideal.exr")
    assert np.max(np.abs(diff - geo)) > 0.05 * geo.max()


@pytest.mark.parametrize(("args", "message"), [
    (("--optics", "diffraction", "--na", "2"), "--na must be in (0, 1)"),
    (("--na", "0.01", "--acceptance", "0.5"), "not allowed with"),
    (("--sensor-pitch-um", "5"), "go together"),
    (("--sensor-pitch-um", "5", "--magnification", "0.1", "--pixel-size", "0.02"),
     "not both"),
    (("--sensor-pitch-um", "-5", "--magnification", "0.1"), "--sensor-pitch-um must be"),
    (("--optics", "diffraction", "--fill-factor", "0"), "fill factor"),
    (("--optics", "diffraction", "--focus-mm", "nan"), "focus"),
    (("--optics", "blurry"), "invalid choice"),
    # 6000 px at 0.02 mm renders 3 x 3 finer: named as such, not as a --width of 18000.
    (("--optics", "diffraction", "--width", "6000", "--height", "48", "--pixel-size", "0.02"),
     "6000 x 3 = 18000 px per side exceeds 16384"),
])
def test_bad_optics_options_fail_in_one_line(tmp_path, args, message):
    out = tmp_path / "x.exr"
    r = _run(*args, "--out", str(out))
    assert r.returncode == 2
    assert message in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) <= 3  # argparse prints usage + the one line
    assert list(tmp_path.iterdir()) == []
