"""``python -m solver solve``: JSON contract, exit codes, methods; import isolation."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from _solver_images import ideal_image, sensor_image

from solver.cli import main
from solver.conventions import RAD_PER_ARCSEC
from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.metrics import geodesic_error
from solver.solve import SolveOptions, solve_array, solve_features

KEYS = {"image", "status", "error", "method", "phi_deg", "theta_deg", "gamma_deg", "rotation",
        "normal", "sigma_arcsec", "residual_px", "edges_used", "note", "apex_mm",
        "apex_sigma_mm"}
SMALL = CubeCorner(l=3.0)


@pytest.fixture(scope="module")
def images(tmp_path_factory, worked_example):
    d = tmp_path_factory.mktemp("img")
    rng = np.random.default_rng(np.random.SeedSequence(5))
    cov, grid, R = ideal_image(worked_example.angles_deg, SMALL)
    png = d / "pose.png"
    cv2.imwrite(str(png), sensor_image(cov, rng))
    exr = d / "pose.exr"
    import OpenEXR

    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"Y": cov.astype(np.float32)}).write(str(exr))
    bad = d / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n not really")
    return {"png": png, "exr": exr, "bad": bad, "grid": grid, "R": R}


def _args(images, *files, extra=()):
    g = images["grid"]
    return [*map(str, files), "--pixel-size", str(g.pixel_mm), "--center-x", repr(g.center_x),
            "--center-y", repr(g.center_y), "--l", "3.0", *extra]


def _run(capsys, argv):
    rc = main(["solve", *argv])
    out = capsys.readouterr()
    return rc, [json.loads(line) for line in out.out.splitlines()], out.err


def test_ok_images_exit_0_and_contract(images, capsys):
    rc, recs, _ = _run(capsys, _args(images, images["png"], images["exr"]))
    assert rc == 0
    for rec in recs:
        assert set(rec) == KEYS
        assert rec["status"] == "ok" and rec["error"] is None and rec["method"] == "lsq"
        assert set(rec["sigma_arcsec"]) == {"phi", "theta", "gamma"}
        R = np.array(rec["rotation"])
        assert geodesic_error(images["R"], R) < 4 * RAD_PER_ARCSEC
        np.testing.assert_allclose(rec["normal"], R[:, 2])
        assert -60.0 <= rec["gamma_deg"] < 60.0 and rec["edges_used"] in (4, 6)
    assert geodesic_error(images["R"], np.array(recs[1]["rotation"])) < 0.05 * RAD_PER_ARCSEC


def test_failed_image_exit_1(images, capsys):
    rc, recs, _ = _run(capsys, _args(images, images["png"], images["bad"], "/no/such.png"))
    assert rc == 1
    assert [r["status"] for r in recs] == ["ok", "error", "error"]
    assert all(set(r) == KEYS for r in recs)
    assert "not a readable image" in recs[1]["error"]
    assert "no such file" in recs[2]["error"]


def test_paper_method_recovers_the_worked_pose(images, capsys, worked_example):
    rc, recs, _ = _run(capsys, _args(images, images["exr"], extra=("--method", "paper")))
    assert rc == 0 and recs[0]["method"] == "paper"
    phi, theta, _ = worked_example.angles_deg
    assert abs(recs[0]["phi_deg"] - phi) < 0.01 and abs(recs[0]["theta_deg"] - theta) < 0.01
    assert recs[0]["sigma_arcsec"]["phi"] is None


def test_wrong_pixel_size_is_an_error(images, capsys):
    g = images["grid"]
    argv = [str(images["exr"]), "--pixel-size", str(g.pixel_mm * 1.05), "--center-x",
            repr(g.center_x), "--center-y", repr(g.center_y), "--l", "3.0"]
    rc, recs, _ = _run(capsys, argv)
    assert rc == 1 and recs[0]["status"] == "error"


@pytest.mark.parametrize("argv", [[], ["x.png"], ["x.png", "--pixel-size", "-1"],
                                  ["x.png", "--pixel-size", "nan"],
                                  ["x.png", "--pixel-size", "0.02", "--method", "magic"],
                                  ["x.png", "--pixel-size", "0.02", "--n", "0.5"]])
def test_usage_errors_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        rc = main(["solve", *argv])
        raise SystemExit(rc)
    assert exc.value.code == 2
    assert "Traceback" not in capsys.readouterr().err


def test_free_translation_option(images, capsys):
    rc, recs, _ = _run(capsys, _args(images, images["exr"], extra=("--free-translation",)))
    assert rc == 0
    assert geodesic_error(images["R"], np.array(recs[0]["rotation"])) < 0.05 * RAD_PER_ARCSEC


def test_python_api_arrays(images, worked_example):
    g = images["grid"]
    cov, _, R = ideal_image(worked_example.angles_deg, SMALL)
    rec = solve_array(cov, SolveOptions(g.pixel_mm, g.center_x, g.center_y, SMALL))
    assert rec["status"] == "ok"
    from solver.forward import returned_polygon_batch

    b = returned_polygon_batch(np.stack([R, R]), 3.0, 1.51)
    res = solve_features(b.line_angle, b.line_offset, cube=SMALL)
    assert np.all(res.ok) and np.max(geodesic_error(R, res.R)) < 1e-6 * RAD_PER_ARCSEC


def test_note_carries_non_fatal_statuses(images, capsys, tmp_path):
    from solver.invert import AMBIGUOUS_TILT, STATUS_TEXT, THETA_ZERO

    # Plain solve and failed image: note null; the other keys unchanged.
    rc, recs, _ = _run(capsys, _args(images, images["exr"], images["bad"]))
    assert rc == 1 and [r["note"] for r in recs] == [None, None]
    assert recs[0]["status"] == "ok" and recs[1]["error"]
    # Free apex position (the default): the mirror pose needs an apex offset of 2 C(theta)
    # (~0.6 mm here), beyond --apex-max 0.1 mm: excluded, no note. With a bound that does not
    # exclude it, the mirror-pose ambiguity, the solve still ok.
    assert recs[0]["apex_sigma_mm"] is not None and max(map(abs, recs[0]["apex_mm"])) < 1e-6
    rc, recs, _ = _run(capsys, _args(images, images["exr"],
                                     extra=("--free-translation", "--apex-max", "5")))
    assert rc == 0 and recs[0]["status"] == "ok" and recs[0]["error"] is None
    assert recs[0]["note"] == STATUS_TEXT[AMBIGUOUS_TILT]
    rc, recs, _ = _run(capsys, _args(images, images["exr"], extra=("--apex-on-axis",)))
    assert rc == 0 and recs[0]["note"] is None
    assert recs[0]["apex_mm"] == [0.0, 0.0] and recs[0]["apex_sigma_mm"] is None
    # Tilt consistent with zero (noisy image of theta = 0): phi undefined, still ok.
    cov, grid, _R = ideal_image((0.0, 0.0, 10.0), SMALL)
    png = tmp_path / "flat.png"
    cv2.imwrite(str(png), sensor_image(cov, np.random.default_rng(np.random.SeedSequence(7))))
    argv = [str(png), "--pixel-size", str(grid.pixel_mm), "--center-x", repr(grid.center_x),
            "--center-y", repr(grid.center_y), "--l", "3.0"]
    rc, recs, _ = _run(capsys, [*argv, "--apex-on-axis"])
    assert rc == 0 and set(recs[0]) == KEYS and recs[0]["status"] == "ok"
    assert recs[0]["note"] == STATUS_TEXT[THETA_ZERO] and "phi is undefined" in recs[0]["note"]
    assert recs[0]["theta_deg"] < 1.0 / 3600.0
    # With the apex free, a flat corner's mirror pose (C(theta) ~ 0) is never excluded.
    rc, recs, _ = _run(capsys, argv)
    assert rc == 0 and recs[0]["note"] == STATUS_TEXT[AMBIGUOUS_TILT]


def test_note_in_batch_records(images):
    from solver.invert import AMBIGUOUS_TILT, STATUS_TEXT
    from solver.solve import solve_files

    g = images["grid"]
    paths = [images["exr"]] * 8 + [images["bad"]]  # >= 8 images: one vectorised inversion
    for free, apex_max, note in ((False, 0.1, None), (True, 0.1, None),
                                 (True, 5.0, STATUS_TEXT[AMBIGUOUS_TILT])):
        recs = solve_files(paths, SolveOptions(g.pixel_mm, g.center_x, g.center_y, SMALL,
                                               free_translation=free, apex_max_mm=apex_max))
        assert all(set(r) == KEYS for r in recs)
        assert [r["note"] for r in recs] == [note] * 8 + [None]


def test_solver_never_imports_mitsuba_drjit_or_cornersim():
    code = ("import solver, solver.measure, solver.invert, solver.crb, solver.solve, "
            "solver.image_io, solver.cli, solver.cli.solve, solver.seed_method; "
            "from solver.cli import build_parser; build_parser(); import sys; "
            "bad = [m for m in sys.modules if m.split('.')[0] in {'mitsuba', 'drjit', "
            "'cornersim'}]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_hollow_apex_on_axis_refused(tmp_path, capsys):
    """A hollow corner's polygon is centred on the apex at every tilt (n = 1: the exit point
    is the entry point reflected about the apex), so a known apex gives no start: refused
    before any work with a line that names the cause and the fix, exit 2 as for every
    refused option; the free-apex solve is not refused."""
    from solver.solve import HOLLOW_ON_AXIS

    png = tmp_path / "hollow.png"
    cv2.imwrite(str(png), np.zeros((8, 8), np.uint8))
    label = {"pixel_mm": 0.03, "image_center_mm": [0.0, 0.0], "l_mm": 4.0, "n": 1.0,
             "cube": {"hollow": True}}
    (tmp_path / "hollow.json").write_text(json.dumps(label))
    assert main(["solve", str(png), "--apex-on-axis"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and HOLLOW_ON_AXIS in err[0] and "drop --apex-on-axis" in err[0]
    with pytest.raises(SolverError, match="hollow corner"):
        SolveOptions(0.03, cube=CubeCorner(4.0, hollow=True), free_translation=False)
    SolveOptions(0.03, cube=CubeCorner(4.0, hollow=True))  # the free apex: accepted
