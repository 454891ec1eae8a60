"""The one I/O layer: the EXR channel rule and its errors, the JSON policy."""

from __future__ import annotations

import math

import numpy as np
import OpenEXR
import pytest

from cornersim.errors import CornersimError
from cornersim.io import json_text, read_exr, write_exr, write_json
from solver.errors import SolverError
from solver.image_io import read_exr as solver_read_exr
from solver.image_io import read_image


def _exr(path, channels):
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {k: np.asarray(v, np.float32) for k, v in channels.items()}) as f:
        f.write(str(path))
    return path


@pytest.fixture
def planes():
    rng = np.random.default_rng(5)
    return {c: rng.random((6, 9)).astype(np.float32) for c in "RGBAYZ"}


def test_written_exr_reads_back_bit_exact_in_both_readers(tmp_path, planes):
    path = tmp_path / "y.exr"
    write_exr(path, planes["Y"])
    np.testing.assert_array_equal(read_exr(path), planes["Y"])
    np.testing.assert_array_equal(solver_read_exr(path), planes["Y"])
    img = read_image(path)
    assert img.quantization_step == 0.0
    np.testing.assert_array_equal(img.pixels, planes["Y"])


def test_channel_rule(tmp_path, planes):
    p = planes
    # Y wins over everything else
    both = _exr(tmp_path / "yrgb.exr", {k: p[k] for k in "RGBY"})
    np.testing.assert_array_equal(read_exr(both), p["Y"])
    # else the only channel besides alpha
    single = _exr(tmp_path / "za.exr", {"Z": p["Z"], "A": p["A"]})
    np.testing.assert_array_equal(read_exr(single), p["Z"])
    # else the mean of R, G, B (alpha ignored); float32 result of a float64 mean
    rgba = _exr(tmp_path / "rgba.exr", {k: p[k] for k in "RGBA"})
    mean = ((p["R"].astype(np.float64) + p["G"] + p["B"]) / 3).astype(np.float32)
    np.testing.assert_array_equal(read_exr(rgba), mean)
    np.testing.assert_array_equal(read_image(rgba).pixels, mean)  # the solver's images too
    # a named channel overrides the rule
    np.testing.assert_array_equal(read_exr(rgba, "G"), p["G"])


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing", "cannot read {path}: No such file or directory"),
        ("text", "{path} is not an OpenEXR file"),
        ("ambiguous", "{path}: cannot choose a channel among R, Z (name one)"),
        ("absent", "{path} has no channel 'Q' (channels: R, Z)"),
    ],
)
def test_errors_are_one_line_and_the_same_in_solver_and_cornersim(tmp_path, planes, case,
                                                                  message):
    path = tmp_path / f"{case}.exr"
    channel = None
    if case == "text":
        path.write_text("not an image")
    elif case in ("ambiguous", "absent"):
        _exr(path, {"R": planes["R"], "Z": planes["Z"]})
        channel = "Q" if case == "absent" else None
    expected = message.format(path=path)
    with pytest.raises(SolverError) as solver_err:
        solver_read_exr(path, channel)
    with pytest.raises(CornersimError) as ours:
        read_exr(path, channel)
    assert str(solver_err.value) == str(ours.value) == expected


def test_json_policy_sorted_indented_strict(tmp_path):
    assert json_text({"b": [1, 2.5], "a": {"d": None, "c": True}}) == (
        '{\n  "a": {\n    "c": true,\n    "d": null\n  },\n  "b": [\n    1,\n    2.5\n  ]\n}\n')
    assert json_text({"b": 1, "a": "x"}, indent=None) == '{"a": "x", "b": 1}'
    for bad in (math.nan, math.inf, -math.inf):
        target = tmp_path / "bad.json"
        with pytest.raises(CornersimError, match="Out of range float values"):
            write_json(target, {"x": [1.0, bad]})
        assert list(tmp_path.iterdir()) == []  # nothing written, no temporary file
    with pytest.raises(CornersimError, match="not JSON serializable"):
        json_text({"x": object()})
