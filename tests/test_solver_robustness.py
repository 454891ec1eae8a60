"""Bad inputs never end in a traceback: each gives status error and a clear message."""

from __future__ import annotations

import numpy as np
import pytest
from _solver_images import ideal_image, sensor_image
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from solver.cube_corner import CubeCorner
from solver.image_io import read_image
from solver.solve import SolveOptions, solve_array, solve_file

SMALL = CubeCorner(l=3.0)
OPT = SolveOptions(0.02, cube=SMALL)


def _err(rec, *words):
    assert rec["status"] == "error", rec
    assert rec["error"] and "\n" not in rec["error"]
    assert "internal error" not in rec["error"], rec["error"]
    for w in words:
        assert w in rec["error"], rec["error"]


def test_blank_saturated_and_tiny_images():
    _err(solve_array(np.zeros((64, 64)), OPT), "uniform")
    _err(solve_array(np.full((64, 64), 4095, np.uint16), OPT), "uniform")
    _err(solve_array(np.zeros((1, 1)), OPT), "too small")
    _err(solve_array(np.zeros((0, 5)), OPT))
    _err(solve_array(np.full((32, 32), np.nan), OPT), "non-finite")


def test_pure_noise():
    rng = np.random.default_rng(np.random.SeedSequence(1))
    _err(solve_array(rng.normal(100, 10, (200, 200)), OPT))
    _err(solve_array(rng.poisson(5, (200, 200)).astype(np.uint16), OPT))


def test_saturated_polygon():
    rng = np.random.default_rng(np.random.SeedSequence(2))
    cov, grid, _ = ideal_image((10.0, 20.0, 0.0), SMALL)
    img = np.clip(rng.poisson(3e4 * cov) + rng.normal(0, 5, cov.shape) + 100, 0, 4095)
    opt = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, SMALL)
    _err(solve_array(img.astype(np.uint16), opt), "saturated")


def test_clipped_polygon():
    cov, grid, _ = ideal_image((10.0, 20.0, 0.0), SMALL)
    h, w = cov.shape
    opt = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, SMALL)
    _err(solve_array(cov[:, : w // 2], opt), "border")


def test_wrong_pixel_size_and_wrong_centre():
    cov, grid, _ = ideal_image((10.0, 20.0, 0.0), SMALL)
    for opt in (SolveOptions(grid.pixel_mm * 1.1, grid.center_x, grid.center_y, SMALL),
                SolveOptions(grid.pixel_mm * 0.5, grid.center_x, grid.center_y, SMALL)):
        _err(solve_array(cov, opt), "fit")


def test_not_a_polygon():
    img = np.zeros((200, 200))
    cv = np.arange(200)
    img[(cv[:, None] - 100) ** 2 + (cv[None, :] - 100) ** 2 < 60**2] = 1.0  # a disc
    _err(solve_array(img, OPT))
    img = np.zeros((200, 200))
    img[50:80, 50:80] = 1.0
    img[120:150, 120:150] = 1.0  # two squares
    _err(solve_array(img, OPT))


def test_corrupt_and_non_image_files(tmp_path):
    cases = {"a.png": b"\x89PNG\r\n\x1a\n garbage", "b.tif": b"II*\x00 bad", "c.exr": b"v/1\x01xx",
             "d.txt": b"hello", "e.png": b""}
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        _err(solve_file(p, OPT))
    _err(solve_file(tmp_path, OPT), "directory")
    _err(solve_file(tmp_path / "missing.png", OPT), "no such file")
    with pytest.raises(Exception, match="no such file"):
        read_image(tmp_path / "missing.png")


def test_noisy_ok_image_still_ok():
    rng = np.random.default_rng(np.random.SeedSequence(3))
    cov, grid, _ = ideal_image((10.0, 20.0, 0.0), SMALL)
    opt = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, SMALL)
    assert solve_array(sensor_image(cov, rng), opt)["status"] == "ok"


@settings(max_examples=60)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.integers(1, 40)),
              elements=st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e6, 1e6)))
def test_hypothesis_float_images_never_raise(img):
    rec = solve_array(img, OPT)
    assert rec["status"] in ("ok", "error")
    if rec["status"] == "error":
        assert "internal error" not in rec["error"], rec["error"]


@settings(max_examples=40)
@given(arrays(np.uint16, st.tuples(st.integers(8, 64), st.integers(8, 64))),
       st.floats(1e-4, 1.0))
def test_hypothesis_integer_images_never_raise(img, pixel):
    rec = solve_array(img, SolveOptions(pixel, cube=SMALL))
    assert rec["status"] in ("ok", "error")
    if rec["status"] == "error":
        assert "internal error" not in rec["error"], rec["error"]


@settings(max_examples=30)
@given(st.integers(0, 3), st.integers(0, 3), st.integers(0, 40), st.integers(0, 40))
def test_hypothesis_cropped_and_shifted(a, b, c, d):
    cov, grid, _ = ideal_image((40.0, 25.0, 7.0), SMALL)
    img = np.pad(cov, ((a, b), (c, d)))[: cov.shape[0] - 30 + 3 * a, :]
    rec = solve_array(img, SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, SMALL))
    assert rec["status"] in ("ok", "error")
    if rec["status"] == "error":
        assert "internal error" not in rec["error"], rec["error"]
