"""``python -m solver solve`` takes the camera, cube and optics from the image's label.

Real renders and sensor images made by the real ``cornersim render --sensor``; the solver runs
as a subprocess, as a user would run it.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest

POSE = ("--phi", "10", "--theta", "20", "--gamma", "0")
# A 4 mm part at 0.04 mm in a 256^2 frame off the apex: the label's centre matters.
CAMERA = ("--l", "4", "--pixel-size", "0.04", "--width", "256", "--height", "256",
          "--center-x", "0.5", "--center-y", "0.1")


def _cornersim(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "cornersim", "render", *args], check=True,
                   capture_output=True, timeout=300)


def _solve(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver", "solve", *args],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    d = tmp_path_factory.mktemp("label")
    # The geometric image (--optics ideal): the flags given by hand below name no optics.
    _cornersim(*POSE, *CAMERA, "--sensor", "default", "--optics", "ideal",
               "--out", str(d / "cc.exr"))
    return d


def _record(res: subprocess.CompletedProcess) -> dict:
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_sidecar_label_replaces_the_flags(rendered):
    auto = _record(_solve(str(rendered / "cc.png")))
    by_hand = _record(_solve(str(rendered / "cc.png"), "--no-label", "--pixel-size", "0.04",
                             "--l", "4", "--center-x", "0.5", "--center-y", "0.1"))
    assert auto["status"] == "ok"
    # Same options, same image: the same answer to the last bit.
    assert auto["rotation"] == by_hand["rotation"]
    # 12-bit noise on a 4 mm part at 0.04 mm: about 1 arcsec (docs/solver.md); 10 arcsec
    # catches a wrong pixel size, centre or l, each of which costs degrees or a refusal.
    assert abs(auto["theta_deg"] - 20.0) * 3600 < 10.0


def test_dataset_layout_finds_labels_beside_images(rendered, tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    shutil.copy(rendered / "cc.png", tmp_path / "images" / "000000.png")
    shutil.copy(rendered / "cc.json", tmp_path / "labels" / "000000.json")
    rec = _record(_solve(str(tmp_path / "images" / "000000.png")))
    assert rec["status"] == "ok"


def test_flags_override_the_label(rendered):
    # The label says 0.04 mm; a flag of 0.05 mm wins, and the answer moves (or is refused).
    res = _solve(str(rendered / "cc.png"), "--pixel-size", "0.05")
    rec = json.loads(res.stdout.strip().splitlines()[-1])
    assert rec["status"] == "error" or abs(rec["theta_deg"] - 20.0) > 0.1


def test_explicit_label_file(rendered, tmp_path):
    shutil.copy(rendered / "cc.png", tmp_path / "alone.png")
    assert _solve(str(tmp_path / "alone.png")).returncode == 2  # no label, no pixel size
    rec = _record(_solve(str(tmp_path / "alone.png"), "--label", str(rendered / "cc.json")))
    assert rec["status"] == "ok"


def test_missing_pixel_size_and_corrupt_label_are_one_line(rendered, tmp_path):
    shutil.copy(rendered / "cc.png", tmp_path / "x.png")
    res = _solve(str(tmp_path / "x.png"))
    assert res.returncode == 2 and "no pixel size" in res.stderr
    (tmp_path / "x.json").write_text("{not json")
    res = _solve(str(tmp_path / "x.png"))
    assert res.returncode == 2 and "is corrupt" in res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
    (tmp_path / "x.json").write_text(json.dumps({"pixel_mm": "big"}))
    res = _solve(str(tmp_path / "x.png"))
    assert res.returncode == 2 and "not a finite number" in res.stderr


def test_a_diffraction_label_solves_with_the_optics(tmp_path):
    # Noise-free, in focus: the whole-polygon fit through the label's optics (NA 0.0087,
    # 632.8 nm). The ghost of the uncoated face (T^2 R^2 ~ 0.2 % of the level) is not in the
    # solver's model and biases a 4 mm part at 0.04 mm by about an arcsecond; 10 arcsec catches
    # a model without the optics (tens of arcsec or a refusal on such images).
    _cornersim(*POSE, *CAMERA, "--optics", "diffraction", "--defocus", "off",
               "--out", str(tmp_path / "d.exr"))
    label = json.loads((tmp_path / "d.json").read_text())
    assert label["optics"]["model"] == "diffraction"
    rec = _record(_solve(str(tmp_path / "d.exr")))
    assert rec["status"] == "ok"
    assert abs(rec["theta_deg"] - 20.0) * 3600 < 10.0
    geometric = json.loads(_solve(str(tmp_path / "d.exr"), "--optics", "ideal").stdout
                           .strip().splitlines()[-1])
    if geometric["status"] == "ok":  # the geometric edge model is biased on such images
        assert abs(geometric["theta_deg"] - 20.0) > abs(rec["theta_deg"] - 20.0)


@pytest.mark.slow  # nine optical fits (~35 s)
def test_a_batch_of_diffraction_images_uses_the_optics_too(tmp_path):
    # solve_files inverts 8 or more images in one vectorised call; its measurement must be the
    # one solve_file uses (it once ran the box-pixel edge model there, whatever the optics).
    from solver.cube_corner import CubeCorner
    from solver.optics import OpticalSystem
    from solver.solve import SolveOptions, solve_file, solve_files

    _cornersim(*POSE, *CAMERA, "--optics", "diffraction", "--defocus", "off",
               "--out", str(tmp_path / "d.exr"))
    options = SolveOptions(0.04, 0.5, 0.1, CubeCorner(4.0), optics=OpticalSystem(defocus=False))
    one = solve_file(tmp_path / "d.exr", options)
    batch = solve_files([tmp_path / "d.exr"] * 8, options)
    assert one["status"] == "ok"
    assert [r["rotation"] for r in batch] == [one["rotation"]] * 8
