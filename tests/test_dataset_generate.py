"""``cornersim generate`` and ``validate`` end to end, with the real renderer and sensor.

Images are small (320 x 320 at 0.1 mm, centred on the polygon: the 32 mm field holds it at any
tilt up to 40 degrees) so each sample renders in about 0.2 s.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from _dataset_helpers import config_from, tree_bytes

from cornersim.dataset import layout
from cornersim.dataset.generate import generate
from cornersim.errors import CornersimError

SMALL = {
    "name": "small",
    "seed": 11,
    "samples": 4,
    "render": {"width_px": 320, "height_px": 320, "pixel_mm": 0.1},
    "poses": {"theta_max_deg": 40.0},
    # The geometric image: these tests are about generate and validate, not the optics (at
    # 0.1 mm the diffraction default would render 11 x 11 sub-pixels per pixel).
    "optics": {"model": "ideal"},
}


def small_config(**changes):
    return config_from(SMALL, **changes)



@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("ref") / "ds"
    generate(small_config(), root, show_progress=False)
    return root


def test_layout_and_readers(reference):
    import cv2
    import pandas as pd

    from cornersim.io import read_exr

    files = tree_bytes(reference)
    for i in range(4):
        assert f"images/{i:06d}.png" in files and f"linear/{i:06d}.exr" in files
        assert f"labels/{i:06d}.json" in files
    img = cv2.imread(str(reference / "images/000000.png"), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == (320, 320)
    exr = read_exr(reference / "linear/000000.exr")
    assert exr.dtype == np.float32 and exr.shape == (320, 320) and exr.max() > 0.5
    table = pd.read_parquet(reference / "labels.parquet")
    assert len(table) == 4
    assert {"angles_deg_phi", "angles_deg_theta", "angles_deg_gamma", "R", "n", "pixel_mm",
            "sensor_model", "sensor_seed", "sample_index",
            "sample_noise_seed"} <= set(table.columns)
    meta = [json.loads(line) for line in (reference / "metadata.jsonl").read_text().splitlines()]
    assert [m["file_name"] for m in meta] == [f"images/{i:06d}.png" for i in range(4)]
    info = json.loads((reference / "dataset.json").read_text())
    assert info["samples"] == 4 and info["seed"] == 11
    assert {"cornersim", "mitsuba", "drjit"} <= set(info["versions"])
    assert "wall_s" in info["run"]
    label = json.loads((reference / "labels/000000.json").read_text())

    def keys(obj):
        if isinstance(obj, dict):
            for k, v in obj.items():
                yield k
                yield from keys(v)

    timing = [k for k in keys(label) if any(w in k for w in ("wall", "elapsed", "timing",
                                                                   "seconds", "date", "host"))]
    assert timing == []  # timings and host facts live in dataset.json only


def test_huggingface_imagefolder_loads(reference, monkeypatch):
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    datasets = pytest.importorskip("datasets")
    if not hasattr(datasets, "load_dataset"):  # the repo's own datasets/ folder, not HF's
        pytest.skip("Hugging Face datasets is not installed")
    ds = datasets.load_dataset("imagefolder", data_dir=str(reference), split="train")
    assert len(ds) == 4 and "angles_deg_theta" in ds.column_names


def test_same_seed_same_bytes(reference, tmp_path):
    again = tmp_path / "again"
    generate(small_config(), again, show_progress=False)
    assert tree_bytes(again) == tree_bytes(reference)


def test_other_seed_other_poses(reference, tmp_path):
    other = tmp_path / "other"
    config = small_config()
    config["seed"] = 12
    generate(config, other, n=1, show_progress=False)
    a = json.loads((reference / "labels/000000.json").read_text())["angles_deg"]
    b = json.loads((other / "labels/000000.json").read_text())["angles_deg"]
    assert a != b


def test_two_workers_equal_one(reference, tmp_path):
    two = tmp_path / "two"
    generate(small_config(), two, workers=2, show_progress=False)
    assert tree_bytes(two) == tree_bytes(reference)


@pytest.mark.slow  # Ray's start-up alone is tens of seconds
def test_ray_engine_equals_local(reference, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    generate(small_config(), out, workers=2, engine="ray", show_progress=False)
    assert tree_bytes(out) == tree_bytes(reference)


def test_resume_after_kill_equals_uninterrupted(reference, tmp_path):
    cfg_path = tmp_path / "small.toml"
    cfg_path.write_text(
        'name = "small"\nseed = 11\nsamples = 4\n[render]\nwidth_px = 320\nheight_px = 320\n'
        'pixel_mm = 0.1\n[poses]\ntheta_max_deg = 40.0\n[optics]\nmodel = "ideal"\n'
    )
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "cornersim", "generate", str(cfg_path), "--out", str(out),
           "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not layout.label_path(out, 0).exists():
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    made = sum(layout.label_path(out, i).exists() for i in range(4))
    assert 1 <= made < 4, "the kill must land mid-run for this test to mean anything"
    assert not (out / layout.METADATA_JSONL).exists()
    done = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert tree_bytes(out) == tree_bytes(reference)


def test_non_empty_dir_needs_resume(reference):
    with pytest.raises(CornersimError, match="not empty"):
        generate(small_config(), reference, show_progress=False)


def test_resume_with_another_config_is_refused(reference):
    with pytest.raises(CornersimError, match="another config"):
        generate(small_config(render={"pixel_mm": 0.12}), reference, resume=True,
                 show_progress=False)


def test_cli_bad_inputs_fail_before_work(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "cornersim", "generate", *args],
                              capture_output=True, text=True, timeout=120)

    bad = tmp_path / "bad.toml"
    bad.write_text("[cube]\ncolour = 3\n")
    out = tmp_path / "never"
    for args, expect in [
        ([str(bad), "--out", str(out)], "cube.colour"),
        ([str(tmp_path / "missing.toml"), "--out", str(out)], "cannot read"),
        ([str(bad), "--out", str(out), "-n", "0"], "cube.colour"),
    ]:
        res = run(*args)
        assert res.returncode == 2, res.stderr
        assert expect in res.stderr and len(res.stderr.strip().splitlines()) == 1
        assert not out.exists()
    good = tmp_path / "good.toml"
    good.write_text("samples = 1\n")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = run(str(good), "--out", str(blocker / "sub"))
    assert res.returncode == 2 and "cannot write" in res.stderr
    res = run(str(good), "--out", str(out), "--workers", "0")
    assert res.returncode == 2 and "--workers" in res.stderr and not out.exists()


def test_validate_scores_the_dataset(reference):
    import csv

    from cornersim.validate import ERRORS_CSV, PLOTS, REPORT, blur_sigma_px, validate
    from solver.metrics import geodesic_error
    from solver.solve import SolveOptions, solve_file

    summary = validate(reference, "lsq")
    assert summary["failures"] == []
    rows = list(csv.DictReader((reference / ERRORS_CSV).read_text().splitlines()))
    assert [int(r["index"]) for r in rows] == [0, 1, 2, 3]
    # The scores are the conventions' metrics of the solver's own answers: recompute them.
    for row in rows:
        label = json.loads((reference / f"labels/{int(row['index']):06d}.json").read_text())
        cx, cy = label["image_center_mm"]
        opts = SolveOptions(pixel_mm=label["pixel_mm"], center_x=cx, center_y=cy,
                            blur_sigma_px=blur_sigma_px(label["sensor"]))
        rec = solve_file(reference / label["sample"]["image"], opts)
        expect = float(geodesic_error(np.array(label["R"]), np.array(rec["rotation"])))
        assert float(row["geodesic_arcsec"]) == pytest.approx(np.rad2deg(expect) * 3600, rel=1e-12)
    geo = np.array([float(r["geodesic_arcsec"]) for r in rows])
    assert summary["geodesic"]["rms"] == pytest.approx(np.sqrt(np.mean(geo**2)), rel=1e-12)
    assert summary["geodesic"]["max"] == pytest.approx(geo.max(), rel=1e-12)
    assert (reference / REPORT).read_text().startswith("# Validation")
    for p in PLOTS:
        assert (reference / p).read_bytes()[:4] == b"\x89PNG"


def test_validate_cli_on_incomplete_dataset(tmp_path):
    res = subprocess.run([sys.executable, "-m", "cornersim", "validate", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and "not a cornersim dataset" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_progress_bar_on_stderr_only(tmp_path, capsys):
    """The bar shows count, rate, elapsed and eta on stderr; stdout stays empty."""
    generate(small_config(), tmp_path / "bar", n=2, show_progress=True)
    out, err = capsys.readouterr()
    assert out == ""
    final = err.replace("\r", "\n").strip().splitlines()[-1]
    assert final.startswith("generate: 100%") and "2/2" in final
    # The rate (tqdm writes "s/sample" instead of "sample/s" below one sample a second, as on
    # a loaded machine); elapsed<eta (eta 0 at the end).
    assert re.search(r"\d(sample/s|s/sample)\]", final) and "<00:00" in final, final
    generate(small_config(), tmp_path / "quiet", n=1, show_progress=False)
    assert capsys.readouterr() == ("", "")
