"""Renders at the edges of the parameter space: they render (an empty or tiny image) or are
refused up front with one line, never an abort, a crash or a memory blow-up (issue 13, items
9, 10 and 14)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.io import read_exr
from cornersim.render import RenderParams
from cornersim.render.budget import MAX_RENDER_BYTES, estimate

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The geometric image (--optics ideal): these are the renderer's limits (the diffraction
# optics' own, the supersampled grid's size, are tests/test_render_cli_optics.py's).
POSE = ("--phi", "10", "--theta", "20", "--gamma", "0", "--width", "64", "--height", "64",
        "--optics", "ideal")


def _cli(*args: str) -> subprocess.CompletedProcess:
    # A memory cap (4 GB of address space) turns a blow-up into a failure, not a killed host.
    cap = "import resource; resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30)); "
    code = cap + "import sys; from cornersim.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("extra", [("--pixel-size", "30"), ("--l", "1e-12")])
def test_a_polygon_smaller_than_a_cell_renders_an_empty_image(tmp_path, extra):
    # Was: Dr.Jit aborted (exit 134) on the empty set of cells that hit the glass.
    out = tmp_path / "x.exr"
    r = _cli("render", *POSE, *extra, "--out", str(out))
    assert r.returncode == 0, r.stderr
    img = read_exr(out)
    assert img.shape == (64, 64)
    # At --pixel-size 30 the 28 mm silhouette covers about one pixel; whatever light returns
    # is at most the whole beam over that pixel and its neighbours (irradiance <= 1).
    assert np.all(img >= 0) and float(img.sum()) <= 4.0


@pytest.mark.parametrize(("extra", "words"), [
    (("--tx", "1e30"), "--tx must be a number in [-10000, 10000] mm, got 1e+30"),
    (("--center-x", "1e30"), "--center-x must be a number in [-10000, 10000] mm"),
    (("--l", "1e12"), "GB"),
    (("--pixel-size", "0.001"), "GB"),  # was killed at 24 GB
    (("--refine", "4096"), "--refine must be a power of two <= 1024, got 4096"),
    (("--refine", "1048576"), "--refine must be a power of two <= 1024"),  # was a segfault
    (("--seed", "4294967296"), "--seed must be an integer in [0, 4294967295]"),
])
def test_impossible_renders_are_refused_up_front(tmp_path, extra, words):
    r = _cli("render", *POSE, *extra, "--out", str(tmp_path / "x.exr"))
    assert r.returncode == 2, (r.returncode, r.stderr[-500:])
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr[-500:]
    assert words in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_memory_refusal_gives_the_estimate():
    p = RenderParams(phi_deg=10, theta_deg=20, width=64, height=64, pixel_mm=0.001)
    # 7.2e8 cells at 85 bytes (cornersim.render.budget): about 62 GB.
    with pytest.raises(CornersimError, match=r"about 6\d\.\d GB .* 2\.79e\+04 x 2\.58e\+04 pixels"):
        p.validate()


def test_the_estimate_scales_with_the_cell_size_and_admits_ordinary_renders():
    base = estimate(RenderParams(phi_deg=10, theta_deg=20))
    half = estimate(RenderParams(phi_deg=10, theta_deg=20, pixel_mm=0.01))
    # Cells of half the side: 4x the coarse cells (+3 cells of margin per side), 2x edge cells.
    assert 3.9 < half["coarse_cells"] / base["coarse_cells"] < 4.0
    assert half["edge_cells"] / base["edge_cells"] == pytest.approx(2.0)
    # The measurement the constants came from (docs in cornersim.render.budget): 1.8e6
    # coarse cells at these parameters; the estimate is its bounding box plus margins.
    assert 1.8e6 < base["coarse_cells"] < 1.9e6
    # Ordinary renders stay inside the budget: the default frame with 16 spp, refine 128 on
    # the pixel-size study's 4 mm cube corner, and the largest frame.
    for p in (RenderParams(phi_deg=10, theta_deg=20, spp=16),
              RenderParams(phi_deg=30, theta_deg=40, l=4.0, refine=128),
              RenderParams(width=16384, height=16384)):
        p.validate()
        assert estimate(p)["bytes"] < MAX_RENDER_BYTES


def _config(tmp_path, text: bytes):
    path = tmp_path / "c.toml"
    path.write_bytes(b"samples = 1\n" + text)
    return path


def test_generate_with_a_pixel_larger_than_the_glass_makes_a_dataset(tmp_path):
    # Was: exit 134 and a stub dataset.
    cfg = _config(tmp_path, b"[render]\nwidth_px = 16\nheight_px = 16\npixel_mm = 100\n"
                  b"[optics]\nmodel = \"ideal\"\n")  # the renderer's limit, not the optics'
    out = tmp_path / "ds"
    r = _cli("generate", str(cfg), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr[-500:]
    info = json.loads((out / "dataset.json").read_text())
    assert info["samples"] == 1 and (out / "labels" / "000000.json").is_file()


@pytest.mark.parametrize(("text", "words"), [
    (b"seed = 4294967296\n", "config key seed must be an integer in [0, 4294967295]"),
    (b'name = "\xff\xfe"\n', "is not UTF-8 text"),
])
def test_bad_configs_are_one_line(tmp_path, text, words):
    cfg = _config(tmp_path, text)
    r = _cli("generate", str(cfg), "--out", str(tmp_path / "ds"), "--quiet")
    assert r.returncode == 2, r.stderr[-500:]
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr[-500:]
    assert words in r.stderr
    assert not (tmp_path / "ds").exists()


@pytest.mark.slow
def test_the_estimate_matches_the_measured_peak_memory(tmp_path):
    # A render of 7.2e6 coarse cells (0.01 mm pixels over the 28 mm silhouette), estimated
    # at 0.76 GB (measured: 0.94 GB). The estimate's constants reproduce their measurements
    # within ~10 %; the child's peak also holds Python, Mitsuba and the LLVM JIT (~0.13 GB),
    # hence [0.8, 1.4].
    # The estimate is of the geometric render of these parameters: --optics ideal (through
    # the default optics the render traces the camera's cells on a finer grid).
    p = RenderParams(phi_deg=10, theta_deg=20, width=64, height=64, pixel_mm=0.01)
    est = estimate(p)["bytes"]
    code = ("import resource, subprocess, sys; subprocess.run(sys.argv[1:], check=True); "
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)")
    r = subprocess.run([sys.executable, "-c", code, sys.executable, "-m", "cornersim", "render",
                        *POSE, "--pixel-size", "0.01", "--optics", "ideal",
                        "--out", str(tmp_path / "x.exr")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300, check=True)
    peak = int(r.stdout.split()[-1])
    assert 0.8 < peak / est < 1.4, (peak, est)
