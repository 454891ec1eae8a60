"""``python -m solver forward`` with the options of a real cube corner."""

import json
import subprocess
import sys

import numpy as np
import pytest

from solver.cli import main

BASE = ["forward", "--phi", "10", "--theta", "20", "--gamma", "0"]


def forward(capsys, *args):
    rc = main([*BASE, *args])
    out = capsys.readouterr()
    assert rc == 0, out.err
    return json.loads(out.out)


def test_defaults_keep_the_seed_output(capsys):
    plain = forward(capsys)
    assert set(plain) == {"vertices_mm", "centroid_mm", "edges", "area_mm2"}
    # Naming the default cut asks for the real-corner keys; the polygon is the same.
    named = forward(capsys, "--cut", "triangle")
    assert set(named) == set(plain) | {"dark_lines"}
    np.testing.assert_allclose(np.sort(named["vertices_mm"], 0), np.sort(plain["vertices_mm"], 0),
                               atol=1e-12)
    assert named["area_mm2"] == pytest.approx(plain["area_mm2"], rel=1e-12)
    # Edge i ends at vertex i in both.
    for obj in (plain, named):
        v = np.array(obj["vertices_mm"])
        for i, e in enumerate(obj["edges"]):
            n = np.deg2rad(e["normal_deg"])
            normal = np.array([np.cos(n), np.sin(n)])
            for p in (v[i], v[i - 1]):
                assert normal @ (p - obj["centroid_mm"]) == pytest.approx(e["distance_mm"],
                                                                          abs=1e-9)
    for line in named["dark_lines"]:
        assert set(line) == {"normal_deg", "distance_mm", "width_mm"}
        assert 0 <= line["normal_deg"] < 180 and line["width_mm"] == 0.0
        n = np.deg2rad(line["normal_deg"])
        # Through the centroid: the image of where the apex ray crosses the entrance face.
        assert np.cos(n) * named["centroid_mm"][0] + np.sin(n) * named["centroid_mm"][1] == \
            pytest.approx(line["distance_mm"], abs=1e-12)


def test_round_cut_gives_a_boundary_polyline(capsys):
    obj = forward(capsys, "--cut", "round", "--diameter", "16", "--chamfer", "0.2")
    b = np.array(obj["boundary_mm"])
    assert b.shape[1] == 2 and len(b) > 1000
    assert 0 < obj["boundary_tolerance_mm"] < 1e-4
    assert len(obj["vertices_mm"]) == 2 and obj["edges"] == []  # the lens's two tips
    assert all(line["width_mm"] > 0.2 for line in obj["dark_lines"])  # widened by projection
    x, y = b[:, 0], b[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) == pytest.approx(
        obj["area_mm2"], rel=1e-12)


def test_every_option_is_accepted(capsys):
    obj = forward(capsys, "--cut", "hex", "--diameter", "14", "--chamfer", "0.1",
                  "--entrance-chamfer", "0.2", "--dihedral-errors", "1,-2,3", "--tx", "0.3",
                  "--ty", "-0.2", "--wedge", "60", "--wedge-azimuth", "30",
                  "--mount-diameter", "14", "--mount-x", "0.1", "--mount-y", "0.0",
                  "--mount-height", "1.5", "--n", "1.46", "--l", "11", "--center-x", "0.5")
    assert {"dark_lines", "sub_beams", "boundary_mm", "boundary_tolerance_mm"} <= set(obj)
    assert len(obj["sub_beams"]) == 6
    assert all(0 < b["deviation_arcsec"] < 60 for b in obj["sub_beams"])
    hollow = forward(capsys, "--hollow", "--cut", "round", "--theta", "5")
    assert hollow["area_mm2"] > 0


@pytest.mark.parametrize("args", [
    ["--chamfer", "9"],                                   # wider than a face
    ["--cut", "round", "--diameter", "20"],               # larger than the blank allows
    ["--diameter", "10"],                                 # a triangle has no diameter
    ["--tx", "0.5"],                                      # nor an apex offset
    ["--mount-diameter", "2", "--mount-x", "30"],         # hides everything
    ["--mount-diameter", "3", "--mount-height", "10", "--theta", "50"],  # hides it at this pose
    ["--n", "0.9"],                                       # n < 1 for a solid
    ["--hollow", "--n", "1.5"],
    ["--dihedral-errors", "1,2"],
    ["--dihedral-errors", "1,2,x"],
    ["--cut", "square"],
    ["--wedge", "-3"],
])
def test_impossible_geometry_is_one_line_exit_2(capsys, args):
    argv = list(BASE)
    if "--theta" in args:
        i = args.index("--theta")
        argv[argv.index("--theta") + 1] = args[i + 1]
        args = args[:i] + args[i + 2:]
    try:
        rc = main([*argv, *args])
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    out = capsys.readouterr()
    assert rc == 2
    assert out.out == ""
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "error" in lines[0]


def test_as_a_process():
    out = subprocess.run([sys.executable, "-m", "solver", *BASE, "--cut", "round", "--chamfer",
                          "9"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and out.stdout == "" and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
