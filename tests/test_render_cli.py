"""The ``cornersim render`` command, run for real in a subprocess."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.io import read_exr, write_exr

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cornersim", "render", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


# The geometric image (--optics ideal): these tests check the renderer, its label and its
# errors, not the optics (tests/test_render_cli_optics.py); at 0.3 mm the diffraction default
# would render 33 x 33 sub-pixels per pixel.
SMALL = ("--width", "96", "--height", "80", "--pixel-size", "0.3", "--optics", "ideal")


def test_render_writes_exr_and_label(tmp_path):
    out = tmp_path / "img.exr"
    r = _run("--phi", "10", "--theta", "20", "--gamma", "0", *SMALL, "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "rendered" in r.stdout and " s" in r.stdout
    img = read_exr(out)
    assert img.dtype == np.float32 and img.shape == (80, 96)
    label = json.loads((tmp_path / "img.json").read_text())
    for key in ("angles_deg", "R", "t_mm", "l_mm", "n", "glass", "wavelength_nm", "coatings",
                "acceptance_deg", "pixel_mm", "width", "height", "image_center_mm",
                "ideal_polygon", "spp", "integrator", "variant", "versions", "seed"):
        assert key in label
    assert label["variant"].startswith("llvm")
    assert label["ideal_polygon"]["n_edges"] == 6
    assert abs(img.sum() / label["ideal_polygon"]["area_px"] - img.max()) < 0.01 * img.max()
    assert (tmp_path / "cornersim-render.log").exists()
    # Deterministic label: a second render gives the same bytes.
    out2 = tmp_path / "img2.exr"
    assert _run("--phi", "10", "--theta", "20", "--gamma", "0", *SMALL,
                "--out", str(out2)).returncode == 0
    assert (tmp_path / "img2.json").read_text() == (tmp_path / "img.json").read_text()
    # Same image up to float32 summation order (the splats are atomic adds from 2 threads).
    np.testing.assert_allclose(read_exr(out2), img, atol=1e-6)


def test_glass_and_path_integrator(tmp_path):
    out = tmp_path / "p.exr"
    r = _run("--phi", "0", "--theta", "5", "--gamma", "0", *SMALL, "--glass", "N-BK7",
             "--wavelength", "550", "--integrator", "path", "--spp", "4", "--out", str(out))
    assert r.returncode == 0, r.stderr
    label = json.loads((tmp_path / "p.json").read_text())
    assert label["integrator"] == "path" and label["glass"] == "N-BK7"
    assert abs(label["n"] - 1.5185) < 1e-3


@pytest.mark.parametrize("bad", [
    ("--theta", "95"), ("--theta", "-1"), ("--phi", "360"), ("--gamma", "60"),
    ("--width", "0"), ("--height", "-5"), ("--pixel-size", "0"), ("--pixel-size", "-0.1"),
    ("--l", "0"), ("--spp", "0"), ("--spp", "2"), ("--n", "0.9"), ("--glass", "unobtainium"),
    ("--acceptance", "0"), ("--wavelength", "5000", "--glass", "N-BK7"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, bad):
    args = {"--phi": "10", "--theta": "20", "--gamma": "0"}
    extra = list(bad)
    for k in list(args):
        if k in extra:
            del args[k]
    flat = [x for kv in args.items() for x in kv]
    out = tmp_path / "x.exr"
    r = _run(*flat, *SMALL, *extra, "--out", str(out))  # extra last: it wins
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("target", ["missing/dir/x.exr", "file_as_dir/x.exr", "x.png"])
def test_unwritable_output_exits_2(tmp_path, target):
    (tmp_path / "file_as_dir").write_text("")
    r = _run("--phi", "10", "--theta", "20", "--gamma", "0", *SMALL,
             "--out", str(tmp_path / target))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file_as_dir"]


def test_failed_exr_write_leaves_no_file(tmp_path):
    target = tmp_path / "d.exr"
    target.mkdir()  # os.replace onto a directory fails
    with pytest.raises(CornersimError, match="cannot write"):
        write_exr(target, np.zeros((4, 4), np.float32))
    assert [p.name for p in tmp_path.iterdir()] == ["d.exr"]
    assert list(target.iterdir()) == []


def test_failed_label_after_images_leaves_no_result_set(tmp_path):
    # With --sensor the PNG is written first, then the EXR, then the label; when the label
    # cannot be written (its name is a directory), both images must be removed again: a
    # render leaves all of its files or none.
    (tmp_path / "cc.json").mkdir()
    r = _run("--phi", "10", "--theta", "20", "--gamma", "0", *SMALL, "--sensor", "default",
             "--out", str(tmp_path / "cc.exr"))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "cannot write" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cc.json"]


def test_a_sensor_whose_images_no_png_holds_is_refused_before_the_render(tmp_path):
    # The noise-free preset writes float32 DN; FILE.png cannot hold them. Refused up front
    # (was: after the whole render), leaving nothing.
    out = tmp_path / "x.exr"
    r = _run("--phi", "10", "--theta", "20", "--gamma", "0", *SMALL, "--sensor", "ideal",
             "--out", str(out))
    assert r.returncode == 2
    assert "PNG cannot hold float32" in r.stderr and "rendered" not in r.stdout
    assert list(tmp_path.iterdir()) == []
