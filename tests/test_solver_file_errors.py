"""Damaged or misleading image files get a message that names the real cause (issue 13,
items 13 and 19), and stdout carries nothing but the JSON lines."""

from __future__ import annotations

import dataclasses
import json
import os
import struct
import subprocess
import sys
import zlib

import cv2
import numpy as np
import pytest
from _solver_images import ideal_image

import solver.cli as solver_cli
from cornersim.io import write_exr
from solver.cube_corner import CubeCorner
from solver.solve import SolveOptions, solve_array, solve_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = CubeCorner(l=3.0)


def _solve_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "solver", "solve", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def image():
    cov, grid, _ = ideal_image((10.0, 20.0, 0.0), SMALL)
    opt = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, SMALL)
    return cov.astype(np.float32), opt


def test_truncated_exr_is_named_corrupt_and_stdout_stays_json(tmp_path, image):
    # Was: libOpenEXR's "Warning: ..." on stdout and the message "file has 0 parts".
    cov, opt = image
    good = tmp_path / "good.exr"
    write_exr(good, np.tile(cov, (4, 1)))  # several chunks, so a cut lands inside the data
    data = good.read_bytes()
    for keep in (len(data) // 2, len(data) - 10, 40):
        bad = tmp_path / f"cut{keep}.exr"
        bad.write_bytes(data[:keep])
        r = _solve_cli(str(bad), "--pixel-size", "0.02")
        lines = r.stdout.splitlines()
        assert len(lines) == 1, r.stdout
        rec = json.loads(lines[0])  # nothing but the record on stdout
        assert rec["status"] == "error"
        assert "corrupt or truncated" in rec["error"] and str(bad) in rec["error"]
        assert "0 parts" not in rec["error"]
        assert r.stderr == "", r.stderr


def test_png_claiming_a_huge_size_says_so(tmp_path):
    # Was: "internal error: ... (-215:Assertion failed) pixels <= CV_IO_MAX_IMAGE_PIXELS".
    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF))

    header = struct.pack(">IIBBBBB", 100000, 100000, 8, 0, 0, 0, 0)
    path = tmp_path / "huge.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
                     + chunk(b"IDAT", zlib.compress(b"\0" * 1001)) + chunk(b"IEND", b""))
    rec = solve_file(path, SolveOptions(0.02))
    assert rec["status"] == "error"
    assert "claims more pixels (100000 x 100000)" in rec["error"]
    assert "Assertion" not in rec["error"] and "internal error" not in rec["error"]


def test_negative_irradiance_is_named(tmp_path, image):
    # A negated irradiance image: was reported as a saturated (or clipped) polygon only.
    cov, opt = image
    path = tmp_path / "neg.exr"
    write_exr(path, -cov)
    rec = solve_file(path, opt)
    assert rec["status"] == "error"
    assert rec["error"].startswith("the image has ") and "negative pixel values" in rec["error"]
    # A good image is not touched by the hint.
    write_exr(path, cov)
    assert solve_file(path, opt)["status"] == "ok"


def test_a_blurred_image_suggests_the_blur_option():
    # The full-size cube corner at 0.06 mm pixels, blurred by 1.5 px, with noise of 1 % of
    # the step (which also keeps the flat top from reading as saturated): its edges are too
    # well measured for the box-pixel model to pass the misfit test.
    cube = CubeCorner()
    cov, grid, _ = ideal_image((10.0, 20.0, 0.0), cube, pixel_mm=0.06)
    opt = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, cube)
    rng = np.random.default_rng(np.random.SeedSequence(5))
    noise = (0.01 * rng.standard_normal(cov.shape)).astype(np.float32)
    blurred = cv2.GaussianBlur(cov.astype(np.float32), (0, 0), 1.5) + noise
    # With the apex on the axis: a misfit, with the hint. With the apex free (the default) the
    # fit absorbs part of the blur's bias (RMS residual 0.047 px, under the misfit floor of
    # 0.05 px): solved, but the chi-square test flags it, names the causes, scales sigma, and
    # gives the same hint.
    rec = solve_array(blurred, dataclasses.replace(opt, free_translation=False))
    assert rec["status"] == "error" and "do not fit" in rec["error"]
    assert "--blur" in rec["error"]
    rec = solve_array(blurred, opt)
    assert rec["status"] == "ok" and "chi-square" in rec["note"] and "--blur" in rec["note"]
    # With the blur in the edge model it solves; an unblurred misfit (wrong pixel size) gets
    # no blur hint, since its edges fit box pixels.
    assert solve_array(blurred, dataclasses.replace(opt, blur_sigma_px=1.5))["status"] == "ok"
    wrong = solve_array(cov + noise, dataclasses.replace(opt, pixel_mm=opt.pixel_mm * 1.1,
                                                         free_translation=False))
    assert wrong["status"] == "error" and "--blur" not in wrong["error"]


def test_a_missing_subcommand_module_fails_loudly(monkeypatch):
    # Was: the sub-command silently vanished from the CLI.
    monkeypatch.setattr(solver_cli, "SUBCOMMAND_MODULES", ("forward", "no_such_command"))
    with pytest.raises(ModuleNotFoundError, match="no_such_command"):
        solver_cli.build_parser()
