"""``cornersim render``'s real-corner options (those of ``python -m solver forward``): the label
holds the whole description; bad combinations are one-line errors with exit status 2 and
nothing on disk."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# The geometric image (--optics ideal): these tests check the real corner's label and errors.
SMALL = ("--phi", "20", "--theta", "10", "--gamma", "0", "--l", "2", "--width", "48",
         "--height", "48", "--pixel-size", "0.08", "--round-trips", "1", "--optics", "ideal")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cornersim", "render", *SMALL, *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow  # 4 s with Dr.Jit's kernel cache warm, ~25 s cold
def test_render_label_holds_the_real_corner(tmp_path):
    out = tmp_path / "hex.exr"
    r = _run("--cut", "hex", "--diameter", "2.4", "--chamfer", "0.05", "--dihedral-errors",
             "2,-3,1", "--wedge", "10", "--wedge-azimuth", "30", "--out", str(out))
    assert r.returncode == 0, r.stderr
    label = json.loads((tmp_path / "hex.json").read_text())
    cube = label["cube"]
    assert cube["cut"] == "hex" and cube["diameter_mm"] == 2.4
    assert cube["chamfer_mm"] == 0.05 and cube["entrance_chamfer_mm"] == 0.05
    assert cube["dihedral_errors_arcsec"] == [2.0, -3.0, 1.0]
    assert cube["wedge_arcsec"] == 10.0 and cube["wedge_azimuth_deg"] == 30.0
    assert cube["mount_diameter_mm"] is None and cube["l"] == 2.0
    assert cube["apex_offset_mm"] == [0.0, 0.0] and cube["hollow"] is False
    assert label["returned_region"]["area_px"] > 100
    assert len(label["dark_lines"]) == 3
    assert label["refine"] >= 2
    beams = label["sub_beams"]
    assert len(beams) == 6 and all(b["accepted"] for b in beams)
    assert sorted(tuple(b["faces"]) for b in beams) == sorted(
        [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)])


@pytest.mark.parametrize("args, message", [
    (("--hollow",), "mirrors are metal"),
    (("--hollow", "--coating", "silver", "--n", "1.5"), "hollow cube corner has n = 1"),
    (("--cut", "round", "--diameter", "50"), "does not fit the blank"),
    (("--dihedral-errors", "1,2"), "three numbers"),
    (("--cut", "round", "--integrator", "path"), "need --integrator specular"),
])
def test_real_corner_errors(tmp_path, args, message):
    out = tmp_path / "x.exr"
    r = _run(*args, "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists() and not (tmp_path / "x.json").exists()


@pytest.mark.slow  # a render (kernel compile when cold) and a solve in two processes: ~15 s
def test_hollow_corner_renders_and_solves_from_its_label(tmp_path):
    # The solver takes the whole corner from the label (hollow: n = 1, no refraction), so the
    # noise-free hollow image solves. Tolerance: the exact-area render of a 96 x 96 px image of
    # 0.04 mm pixels recovers the pose to ~1e-4 deg (the ideal corner's own render accuracy);
    # the tilt sign of a hollow corner with a free apex is ambiguous (its centroid is the apex
    # image at every tilt), so the note must say so.
    out = tmp_path / "hollow.exr"
    r = subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", "20", "--theta",
                        "10", "--gamma", "0", "--l", "2", "--width", "96", "--height", "96",
                        "--pixel-size", "0.04", "--hollow", "--coating", "aluminium",
                        "--optics", "ideal", "--out", str(out)], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = subprocess.run([sys.executable, "-W", "error", "-m", "solver", "solve", str(out)],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert s.returncode == 0, s.stdout + s.stderr
    rec = json.loads(s.stdout)
    assert rec["status"] == "ok"
    assert abs(rec["theta_deg"] - 10.0) < 1e-3

    def off(a: float, b: float, period: float) -> float:
        return abs((a - b + period / 2) % period - period / 2)

    true = off(rec["phi_deg"], 20.0, 360.0) + off(rec["gamma_deg"], 0.0, 120.0)
    mirror = off(rec["phi_deg"], 200.0, 360.0) + off(rec["gamma_deg"], 60.0, 120.0)
    assert min(true, mirror) < 2e-3  # the pose or its mirror, nothing in between
    assert "mirror pose" in rec["note"]
