"""``python -m solver edge-lines`` as a real process: the JSON contract, recovery, bad input."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from solver.edge_lines.angles import pyr_from_rotation, rotation_from_pyr
from solver.edge_lines.closed_form import geodesic, in_domain
from solver.edge_lines.model import corrected_slopes, printed_slopes

ROOT = pathlib.Path(__file__).resolve().parents[1]
KEYS = ["P_deg", "Y_deg", "R_deg", "phi_deg", "theta_deg", "gamma_deg", "residual"]
#: The done-when of issue 12 (1e-9 rad), through the CLI: JSON prints floats with repr, so
#: nothing is lost on the way.
RECOVERY = 1e-9


def _run(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "solver", "edge-lines", *args],
                          capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)


def _pyr(rng, n_dom):
    """A random (P, Y, R) whose pose lies in the domain of index n_dom."""
    while True:
        P, Y = rng.uniform(-np.pi / 4, np.pi / 4, 2)
        R = rng.uniform(-np.pi, np.pi)
        if in_domain(rotation_from_pyr(P, Y, R), n_dom):
            return P, Y, R


@pytest.mark.parametrize("refraction_free", [True, False])
def test_cli_recovers_a_random_pyr(refraction_free):
    _check_random(refraction_free, 1, 100)


@pytest.mark.slow
@pytest.mark.parametrize("refraction_free", [True, False])
def test_cli_recovers_random_pyr(refraction_free):
    _check_random(refraction_free, 4, 101)


def _check_random(refraction_free: bool, count: int, key: int) -> None:
    rng = np.random.default_rng(np.random.SeedSequence([12, key, int(refraction_free)]))
    for _ in range(count):
        n = 1.0 if refraction_free else 1.51
        P, Y, R = _pyr(rng, n)
        if refraction_free:
            m = printed_slopes(P, Y, R)
            out = _run("--slopes", *map(repr, m.tolist()), "--refraction-free", "--json")
        else:
            m = corrected_slopes(P, Y, R, n)
            out = _run("--slopes", *map(repr, m.tolist()), "--n", "1.51", "--json")
        assert out.returncode == 0, out.stderr
        sols = json.loads(out.stdout)["solutions"]
        assert sols and all(list(s) == KEYS for s in sols)
        Rt = rotation_from_pyr(P, Y, R)
        got = [rotation_from_pyr(*np.deg2rad([s["P_deg"], s["Y_deg"], s["R_deg"]])) for s in sols]
        errs = geodesic(np.array(got), Rt)
        best = sols[int(np.argmin(errs))]
        assert errs.min() < RECOVERY
        # The printed (P, Y, R) are the seed's angles of the pose, not just any equivalent.
        want = np.rad2deg(pyr_from_rotation(Rt))
        assert np.allclose([best["P_deg"], best["Y_deg"], best["R_deg"]], want,
                           atol=np.rad2deg(RECOVERY))
        assert best["residual"] < 1e-12


def test_cli_refraction_free_known_pose():
    m = printed_slopes(0.2, -0.1, 0.7)
    out = _run("--slopes", *map(repr, m.tolist()), "--refraction-free")
    assert out.returncode == 0, out.stderr
    sols = json.loads(out.stdout)["solutions"]
    assert len(sols) == 2  # the pose and its half-turn about the optical axis
    best = min(sols, key=lambda s: abs(s["P_deg"] - np.rad2deg(0.2)))
    assert abs(best["P_deg"] - np.rad2deg(0.2)) < 1e-7
    assert abs(best["Y_deg"] + np.rad2deg(0.1)) < 1e-7
    assert abs(best["R_deg"] - np.rad2deg(0.7)) < 1e-7


@pytest.mark.parametrize("args", [
    ["--slopes", "0.1", "0.2"],
    ["--slopes", "0.1", "nan", "0.3"],
    ["--slopes", "inf", "0.2", "0.3"],
    ["--slopes", "0.1", "x", "0.3"],
    ["--slopes", "0.1", "0.2", "0.3", "--n", "0.5"],
    [],
])
def test_cli_bad_input_is_one_line_and_exit_2(args):
    out = _run(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in out.stderr
