"""The ``python -m solver forward`` contract, run as a real process."""

import json
import subprocess
import sys

import numpy as np
import pytest


def run_solver(*args):
    return subprocess.run([sys.executable, "-m", "solver", *args], capture_output=True,
                          text=True, timeout=60)


def test_forward_json_contract(worked_example):
    phi, theta, gamma = (repr(a) for a in worked_example.angles_deg)
    out = run_solver("forward", "--phi", phi, "--theta", theta, "--gamma", gamma, "--json")
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)
    assert set(obj) == {"vertices_mm", "centroid_mm", "edges", "area_mm2"}
    assert len(obj["vertices_mm"]) == 6 and len(obj["edges"]) == 6
    assert set(obj["edges"][0]) == {"normal_deg", "distance_mm"}
    np.testing.assert_allclose(obj["centroid_mm"], worked_example.centroid_mm,
                               atol=worked_example.mm_atol)
    v = np.array(obj["vertices_mm"])
    signed_area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    assert signed_area == pytest.approx(obj["area_mm2"], rel=1e-12)  # > 0: counter-clockwise
    assert signed_area > 0


def test_forward_quadrilateral_and_options():
    out = run_solver("forward", "--phi", "40", "--theta", "35", "--gamma", "0",
                     "--l", "10", "--n", "1.46", "--json")
    assert out.returncode == 0, out.stderr
    obj = json.loads(out.stdout)
    assert len(obj["vertices_mm"]) in (4, 6)
    quad = json.loads(run_solver("forward", "--phi", "40", "--theta", "35", "--gamma", "0").stdout)
    assert len(quad["vertices_mm"]) == 4 and len(quad["edges"]) == 4


@pytest.mark.parametrize(
    "args",
    [
        ["--phi", "0", "--theta", "90", "--gamma", "0"],
        ["--phi", "0", "--theta", "-1", "--gamma", "0"],
        ["--phi", "0", "--theta", "20", "--gamma", "0", "--n", "1.0"],
        ["--phi", "0", "--theta", "20", "--gamma", "0", "--l", "0"],
        ["--phi", "90", "--theta", "62", "--gamma", "0"],  # no aperture
        ["--phi", "nan", "--theta", "20", "--gamma", "0"],
        ["--phi", "abc", "--theta", "20", "--gamma", "0"],
        ["--theta", "20", "--gamma", "0"],
    ],
)
def test_forward_bad_input_is_one_line_exit_2(args):
    out = run_solver("forward", *args)
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0]
    assert "Traceback" not in out.stderr
