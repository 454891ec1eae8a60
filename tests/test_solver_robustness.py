"""Bad inputs never end in a traceback: each gives status error and a clear message.

An "ok" answer must also be right: within a stated tolerance of the truth where the image is a
valid rendering of a known pose, and at least self-consistent (its polygon, rasterised again,
is the image's bright region) where the input is arbitrary.
"""

from __future__ import annotations

import numpy as np
import pytest
from _solver_images import ideal_image, sensor_image
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from solver.conventions import RAD_PER_ARCSEC
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.image_io import read_image
from solver.metrics import geodesic_error
from solver.raster import coverage
from solver.solve import SolveOptions, solve_array, solve_file

SMALL = CubeCorner(l=3.0)
OPT = SolveOptions(0.02, cube=SMALL)


#: Ideal (noise-free, exact-coverage) images are solved to ~1e-9 arcsec (docs/solver.md); the
#: solver's own acceptance limit for them is 0.05 arcsec (tests/test_measure.py).
IDEAL_TOL = 0.05 * RAD_PER_ARCSEC


def _self_consistent(rec, img, opt):
    """An ok answer's polygon, rasterised on the image's grid, is the image's bright region.

    The bright region is the image above the halfway level between its 1st and 99.5th
    percentiles (the solver's own split). Only pixels cut by the model polygon's edges may
    disagree: at most one per pixel of perimeter (plus the corner pixels), so a wrong pose,
    which moves whole edges, fails.
    """
    img = np.asarray(img, float)
    H, W = img.shape
    R = np.array(rec["rotation"])
    poly = returned_polygon(R, opt.cube, rec["apex_mm"])
    model = coverage(poly.vertices, W, H, opt.pixel_mm, np.array([opt.center_x, opt.center_y]))
    lo, hi = np.percentile(img, [1.0, 99.5])
    bright = img > 0.5 * (lo + hi)
    perimeter_px = np.sum(np.hypot(*np.diff(np.vstack([poly.vertices, poly.vertices[:1]]),
                                            axis=0).T)) / opt.pixel_mm
    wrong = np.count_nonzero(bright != (model > 0.5))
    assert wrong <= perimeter_px + 2 * poly.n_edges, (wrong, perimeter_px)


def _check(rec, img, opt, R_true=None):
    """The record is an error without a traceback, or an ok answer that is right."""
    assert rec["status"] in ("ok", "error")
    if rec["status"] == "error":
        assert "internal error" not in rec["error"], rec["error"]
        return
    if R_true is not None:
        assert geodesic_error(R_true, np.array(rec["rotation"])) < IDEAL_TOL
    _self_consistent(rec, img, opt)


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
    # Half the polygon cut off by the border: solved from the edges that remain, with a note;
    # too little left (a sliver): an error naming the border.
    cov, grid, R = ideal_image((10.0, 20.0, 0.0), SMALL)
    h, w = cov.shape
    p = grid.pixel_mm
    for apex_on_axis in (False, True):
        opt = SolveOptions(p, grid.center_x - w / 4 * p, grid.center_y, SMALL,
                           free_translation=not apex_on_axis)
        rec = solve_array(cov[:, : w // 2], opt)
        assert rec["status"] == "ok" and "cut by the image border" in rec["note"], rec
        assert geodesic_error(R, np.array(rec["rotation"])) < IDEAL_TOL
    opt = SolveOptions(p, grid.center_x - (w / 2 - 20) * p, grid.center_y, SMALL)
    _err(solve_array(cov[:, :40], opt), "border")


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
    cov, grid, R = ideal_image((10.0, 20.0, 0.0), SMALL)
    opt = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, SMALL)
    img = sensor_image(cov, rng)
    rec = solve_array(img, opt)
    assert rec["status"] == "ok"
    # 1e4 electrons, l = 3 mm: ~0.6 arcsec RMS; 4 arcsec is > 6 sigma (test_solve_cli's limit).
    assert geodesic_error(R, np.array(rec["rotation"])) < 4 * RAD_PER_ARCSEC
    _self_consistent(rec, img, opt)


def test_self_consistency_check_rejects_a_wrong_pose():
    # The check used on arbitrary inputs can fail: a pose 1 degree off does not pass.
    cov, grid, R = ideal_image((10.0, 20.0, 0.0), SMALL)
    opt = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, SMALL)
    rec = solve_array(cov, opt)
    _check(rec, cov, opt, R)
    wrong = dict(rec, rotation=(np.array(rec["rotation"]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(0.0175), -np.sin(0.0175)],
         [0.0, np.sin(0.0175), np.cos(0.0175)]])).tolist())
    with pytest.raises(AssertionError):
        _self_consistent(wrong, cov, opt)


@settings(max_examples=60)
@given(arrays(np.float64, st.tuples(st.integers(1, 40), st.integers(1, 40)),
              elements=st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e6, 1e6)))
def test_hypothesis_float_images_never_raise(img):
    _check(solve_array(img, OPT), img, OPT)


@settings(max_examples=40)
@given(arrays(np.uint16, st.tuples(st.integers(8, 64), st.integers(8, 64))),
       st.floats(1e-4, 1.0))
def test_hypothesis_integer_images_never_raise(img, pixel):
    opt = SolveOptions(pixel, cube=SMALL)
    _check(solve_array(img, opt), img, opt)


@settings(max_examples=30)
@given(st.integers(0, 3), st.integers(0, 3), st.integers(0, 40), st.integers(0, 40))
def test_hypothesis_cropped_and_shifted(a, b, c, d):
    cov, grid, R = ideal_image((40.0, 25.0, 7.0), SMALL)
    H, W = cov.shape
    img = np.pad(cov, ((a, b), (c, d)))[: H - 30 + 3 * a, :]
    # The image centre that keeps every pixel's world position: the image stays a valid
    # rendering of the known pose (unless the crop cuts the polygon), so "ok" must be right.
    Hn, Wn = img.shape
    p = grid.pixel_mm
    opt = SolveOptions(p, grid.center_x - (c - (Wn - W) / 2.0) * p,
                       grid.center_y + (a - (Hn - H) / 2.0) * p, SMALL)
    _check(solve_array(img, opt), img, opt, R)
    # The stale centre moves the polygon: an ok answer is then at least self-consistent.
    stale = SolveOptions(p, grid.center_x, grid.center_y, SMALL)
    _check(solve_array(img, stale), img, stale)


@settings(max_examples=30)
@given(st.integers(0, 30), st.integers(0, 30), st.integers(0, 30), st.integers(0, 30),
       st.integers(0, 40))
def test_hypothesis_padded_valid_images_are_solved_right(a, b, c, d, crop):
    # Padding with dark pixels (and the matching image centre) keeps a valid rendering of the
    # known pose; cropping rows off the bottom clips it once the crop passes the margin.
    cov, grid, R = ideal_image((130.0, 18.0, -25.0), SMALL)
    H, W = cov.shape
    img = np.pad(cov, ((a, b), (c, d)))[: H + a + b - crop, :]
    Hn, Wn = img.shape
    p = grid.pixel_mm
    opt = SolveOptions(p, grid.center_x - (c - (Wn - W) / 2.0) * p,
                       grid.center_y + (a - (Hn - H) / 2.0) * p, SMALL)
    rec = solve_array(img, opt)
    _check(rec, img, opt, R)
    if crop <= b:  # nothing of the original image was cut: it must be solved
        assert rec["status"] == "ok", rec["error"]


@settings(max_examples=25)
@given(st.floats(0.0, 359.0), st.floats(2.0, 45.0), st.floats(-60.0, 59.0),
       st.floats(0.999, 1.001), st.floats(0.999, 1.001))
def test_hypothesis_wrong_model_ok_answers_are_self_consistent(phi, theta, gamma, lf, pf):
    # A real polygon solved with a cube size and pixel pitch 0.1 % off (0.1-0.2 px over the
    # polygon): the solver accepts about half (a nearby pose explains it within its misfit
    # limit) and calls the rest a misfit; an ok answer must reproduce the image's bright region
    # under the model it assumed.
    cov, grid, _ = ideal_image((phi, theta, gamma), SMALL)
    opt = SolveOptions(grid.pixel_mm * pf, grid.center_x, grid.center_y, CubeCorner(l=3.0 * lf))
    _check(solve_array(cov, opt), cov, opt)


@pytest.mark.parametrize("method", ["paper", "edge-lines"])
def test_the_seed_methods_refuse_edges_that_do_not_fit_their_pose(method):
    # Neither method is a least-squares fit of the lines, so neither saw its own misfit: a
    # render read as the wrong hexagon gave paper (224.6, 15.0, 10.2) deg for
    # (294.1, 28.5, 34.9) with a 31 px residual and status "ok". Here l is 10 % too large: no
    # pose has these six lines (lsq refuses it too). The right l gives residuals < 1e-4 px.
    cov, grid, _ = ideal_image((30.0, 15.0, 10.0), CubeCorner(l=3.0))
    for l_mm, ok in ((3.0, True), (3.3, False)):
        opts = SolveOptions(pixel_mm=grid.pixel_mm, center_x=grid.center_x,
                            center_y=grid.center_y, cube=CubeCorner(l=l_mm), method=method)
        rec = solve_array(1000.0 * cov + 10.0, opts)
        if ok:
            assert rec["status"] == "ok" and rec["residual_px"] < 1e-4, rec
        else:
            assert rec["status"] == "error" and "do not fit" in rec["error"], rec


def test_a_flat_image_with_one_dark_pixel_is_refused_in_words():
    # Hypothesis found it: every box finds zero contrast and zero noise, and the refusal's
    # message divided by the noise (an internal ZeroDivisionError, not a reason).
    img = np.ones((8, 31))
    img[4, 2] = 0.0
    rec = solve_array(img, OPT)
    assert rec["status"] == "error" and "internal error" not in rec["error"], rec["error"]
    assert rec["error"].startswith("no returned-light polygon"), rec["error"]
