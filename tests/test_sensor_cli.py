"""`cornersim sense` run as a real process on real files."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from cornersim.io import write_exr


def sense(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "cornersim", "sense", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


@pytest.fixture()
def scene(tmp_path):
    irr = np.zeros((48, 64), np.float32)
    irr[10:40, 12:50] = 0.9
    exr = tmp_path / "frame.exr"
    write_exr(exr, irr)
    return exr, irr


def test_writes_16_bit_png_and_label(scene, tmp_path):
    exr, irr = scene
    exr.with_suffix(".json").write_text(json.dumps({"pose": {"theta_deg": 20.0}, "id": 7}))
    out = tmp_path / "out" / "frame.png"
    out.parent.mkdir()
    res = sense(exr, "--out", out, "--seed", 3)
    assert res.returncode == 0, res.stderr
    img = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == irr.shape
    # bright area: 0.9 * 1e4 e- * 0.38 DN/e- + 64 DN = 3484 DN (shot noise sigma ~36 DN)
    assert abs(float(img[20:30, 20:40].mean()) - 3484) < 30
    assert abs(float(img[:5, :5].mean()) - 64) < 3
    label = json.loads(out.with_suffix(".json").read_text())
    assert label["pose"] == {"theta_deg": 20.0} and label["id"] == 7
    assert label["sensor"]["seed"] == 3
    assert label["sensor"]["parameters"]["name"] == "default"
    assert label["sensor"]["parameters"]["system_gain_dn_per_e"] == 0.38
    assert sorted(p.name for p in out.parent.iterdir()) == ["frame.json", "frame.png"]
    from cornersim.png import read_sbit

    assert read_sbit(out.read_bytes()) == (12,)  # 12 significant bits in the 16-bit PNG
    # same seed: the same bytes; another seed: another frame
    again = tmp_path / "again.png"
    assert sense(exr, "--out", again, "--seed", 3).returncode == 0
    assert again.read_bytes() == out.read_bytes()
    other = tmp_path / "other.png"
    assert sense(exr, "--out", other, "--seed", 4).returncode == 0
    assert not np.array_equal(cv2.imread(str(other), cv2.IMREAD_UNCHANGED), img)


def test_8_bit_png_tiff_and_label_without_input_label(scene, tmp_path):
    exr, irr = scene
    png = tmp_path / "low.png"
    assert sense(exr, "--out", png, "--sensor", "lowcost8").returncode == 0
    assert cv2.imread(str(png), cv2.IMREAD_UNCHANGED).dtype == np.uint8
    from cornersim.png import read_sbit

    assert read_sbit(png.read_bytes()) is None  # 8 bits fill the 8-bit PNG
    assert set(json.loads(png.with_suffix(".json").read_text())) == {"sensor"}
    tif = tmp_path / "ideal.tiff"
    res = sense(exr, "--out", tif, "--sensor", "ideal", "--exposure-scale", 2)
    assert res.returncode == 0, res.stderr
    img = cv2.imread(str(tif), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.float32
    np.testing.assert_allclose(img, 2 * irr, rtol=1e-6)  # ideal: exposure-scaled irradiance
    cam = tmp_path / "cam.toml"
    cam.write_text("base = 'default'\nbits = 16\nsystem_gain_dn_per_e = 2.0\n")
    out16 = tmp_path / "cam.tif"
    assert sense(exr, "--out", out16, "--sensor", cam).returncode == 0
    img16 = cv2.imread(str(out16), cv2.IMREAD_UNCHANGED)
    assert img16.dtype == np.uint16 and img16.max() > 4095  # 16-bit range in use


def _bad_exr(tmp_path, value):
    irr = np.ones((8, 8), np.float32)
    irr[2, 3] = value
    path = tmp_path / "bad.exr"
    write_exr(path, irr)
    return path


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("nan", "non-finite"),
        ("negative", "negative"),
        ("preset", "unknown sensor preset 'nosuch' (known presets: default, ideal, lowcost8)"),
        ("bits", "sensor parameter 'bits' must be an integer in [1, 16], got 17"),
        ("key", "unknown sensor key 'gain'"),
        ("missing", "cannot read"),
        ("notexr", "is not an OpenEXR file"),
        ("ideal_png", "use .tif or .tiff"),
        ("suffix", "unsupported format '.jpg'"),
        ("seed", "--seed must be >= 0"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_no_output(scene, tmp_path, case, message):
    exr, _ = scene
    out = tmp_path / "res" / "o.png"
    out.parent.mkdir()
    args = [exr, "--out", out]
    if case == "nan":
        args[0] = _bad_exr(tmp_path, np.nan)
    elif case == "negative":
        args[0] = _bad_exr(tmp_path, -0.5)
    elif case == "preset":
        args += ["--sensor", "nosuch"]
    elif case in ("bits", "key"):
        toml = tmp_path / "cam.toml"
        toml.write_text("base = 'default'\n" + ("bits = 17\n" if case == "bits" else "gain = 1\n"))
        args += ["--sensor", toml]
    elif case == "missing":
        args[0] = tmp_path / "absent.exr"
    elif case == "notexr":
        args[0] = tmp_path / "text.exr"
        args[0].write_text("not an image")
    elif case == "ideal_png":
        args += ["--sensor", "ideal"]
    elif case == "suffix":
        args[2] = out = out.with_suffix(".jpg")
    elif case == "seed":
        args += ["--seed", "-1"]
    res = sense(*args)
    assert res.returncode == 2
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("cornersim sense: error: "), res.stderr
    assert message in lines[0]
    assert list(out.parent.iterdir()) == []  # no image, no label, no temporary file
