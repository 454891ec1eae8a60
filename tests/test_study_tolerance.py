"""``cornersim study tolerance``: the command line, and the physics of the biases it reports."""

import json
import subprocess
import sys

import numpy as np
import pytest

from cornersim.study.tolerance.bias import errors_arcsec, measure, solve_lsq, solve_seed
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner

POSE = (20.0, 20.0, 7.0)
R = rotation_matrix(*np.deg2rad(POSE))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "cornersim", "study", "tolerance", *args],
                          capture_output=True, text=True, timeout=300)


def test_cli_quick(tmp_path):
    out = tmp_path / "tol"
    r = _cli("--quick", "--only", "wedge,index_error", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "| wedge | 30 | arcsec | 20 | lines | lsq |" in r.stdout
    rows = json.loads((out / "tolerance.json").read_text())["rows"]
    assert {x["imperfection"] for x in rows} == {"wedge", "index_error"}
    assert len(rows) == 2 * 2 * 2  # imperfections x magnitudes x methods, one pose
    csv = (out / "tolerance.csv").read_text().splitlines()
    assert csv[0].startswith("imperfection,unit,magnitude,theta_deg,source,method")
    assert len(csv) == 1 + len(rows)
    for name in ("wedge", "index_error"):
        assert (out / f"tolerance_{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args", [["--source", "render"], ["--only", "bogus"], ["--n", "0.9"],
                                  ["--defocus", "nan"]])
def test_cli_bad_input(args, tmp_path):
    r = _cli(*args, "--out", str(tmp_path / "x"))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "x").exists()


def _bias(cube, assumed=None, defocus=0.0, method=solve_lsq, pose_R=R):
    R_est = method(measure(pose_R, cube, defocus, 1.0), assumed or CubeCorner())
    assert R_est is not None
    return errors_arcsec(pose_R, R_est)


@pytest.mark.parametrize("theta", [10.0, 20.0, 35.0])
def test_perfect_corner_has_no_bias(theta):
    # Exact lines of the ideal corner: the lsq solver stops after a Gauss-Newton step below
    # 1e-8 rad (error ~ its square) and the forward model's corners are exact to ~1e-14 mm on
    # ~10 mm edges (1e-15 rad): together far below 1e-9 arcsec (measured ~1e-10).
    Rp = rotation_matrix(*np.deg2rad((20.0, theta, 7.0)))
    e = _bias(CubeCorner(), pose_R=Rp)
    assert e["geodesic"] < 1e-9


def test_edge_chamfer_and_uncut_mount_leave_the_lines():
    # The dark bands run through the centroid inside the region; a mount that clips corners
    # leaves straight pieces on the ideal lines. Both: zero bias, to the accuracy of the
    # bisected corners next to a curved piece (~1e-12 mm over ~1 mm pieces: ~1e-7 arcsec).
    assert _bias(CubeCorner(chamfer_mm=0.3))["geodesic"] < 1e-9
    assert _bias(CubeCorner(mount_diameter_mm=22.0, mount_height_mm=2.0))["geodesic"] < 1e-6


@pytest.mark.parametrize("make", [
    lambda m: CubeCorner(dihedral_errors_arcsec=(m, m, m)),
    lambda m: CubeCorner(dihedral_errors_arcsec=(m, 0.0, 0.0)),
    lambda m: CubeCorner(wedge_arcsec=3.0 * m),
])
def test_bias_is_linear_in_small_angle_errors(make):
    # First order in the error: the slope at 1", 2" and 10" agrees to the relative size of the
    # second-order term, ~ the error in radians times a few (5e-5 at 10"); 1e-3 leaves margin
    # for the fit's rounding, and a non-linear or noisy bias would miss it.
    b = [_bias(make(m), defocus=1.0)["geodesic"] / m for m in (1.0, 2.0, 10.0)]
    assert b[0] > 0.1  # a real effect (measured 1.8-7.8 arcsec per arcsec)
    assert b[1] == pytest.approx(b[0], rel=1e-3)
    assert b[2] == pytest.approx(b[0], rel=1e-3)


@pytest.mark.parametrize("theta", [10.0, 20.0])
def test_wrong_index_biases_theta_as_refraction_predicts(theta):
    # The polygon's shape fixes the refracted tilt theta_n (sin theta = n sin theta_n); a
    # solver told n + dn reads theta + dn tan(theta) / n: theta is overestimated for dn > 0.
    # The seed's method uses the shape alone: measured 0.83-0.9 of the prediction (the rest
    # is the shape's own dependence on n); the lsq solver also fits the centroid, whose
    # dependence on theta pulls the other way (measured 0.25-0.35): sign and an upper bound.
    Rp = rotation_matrix(*np.deg2rad((20.0, theta, 7.0)))
    dn = 0.005
    predicted = dn * np.tan(np.deg2rad(theta)) / 1.51 * 180 * 3600 / np.pi
    wrong = CubeCorner(n=1.51 + dn)
    seed = _bias(CubeCorner(), wrong, method=solve_seed, pose_R=Rp)["theta"]
    lsq = _bias(CubeCorner(), wrong, pose_R=Rp)["theta"]
    assert 0.5 < seed / predicted < 1.1
    assert 0.0 < lsq / predicted < 1.0
    lower = _bias(CubeCorner(), CubeCorner(n=1.51 - dn), pose_R=Rp)["theta"]
    assert lower < 0.0
