"""``python -m solver solve`` on real Mitsuba renders of round and hex cuts (`cornersim render`).

Each render (l = 2 mm, 0.02 mm pixels, 128 x 128, primary light) goes through both command
lines; the solver takes the corner from the label's ``cube``. The errors are judged against
the Cramér-Rao bound of the image at the solver tests' light (1e4 electrons a lit pixel, 5 e-
read noise, 3 e-/DN; :func:`solver.crb_cut.crb_cut`, free apex): the noise-free render's error
(the renderer's and the model's own) must be a small part of it, and with that sensor's noise
added to the render each error must lie within 4 bounds (9 errors: a chance of 6e-4 that an
efficient fit fails).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.cli import main as solver_main
from solver.crb_cut import crb_cut
from solver.image_io import read_image
from solver.outline.solve import ROLL_UNOBSERVABLE
from solver.pixel_grid import PixelGrid
from solver.sidecar import cube_of, label_values, read_label

POSE = ("--phi", "20", "--theta", "10", "--gamma", "7")
ANGLES = np.array([20.0, 10.0, 7.0])
#: Primary light only (``--round-trips 1``, as tests/test_render_cuts.py): the solver's model has
#: no second round trip, whose faint ghost (0.17 % of the level at this pose) moves the default
#: render's fit by up to a quarter bound (hex: 0.17, 0.16, 0.24 bounds; docs/cube_corners.md).
#: The geometric image (--optics ideal): the bounds here are the box-pixel ones.
SMALL = ("--l", "2", "--width", "128", "--height", "128", "--pixel-size", "0.02",
         "--round-trips", "1", "--optics", "ideal")
CUBES = {
    "round-chamfer": ("--cut", "round", "--diameter", "2.0", "--chamfer", "0.06"),
    "round": ("--cut", "round", "--diameter", "2.0"),
    "hex": ("--cut", "hex", "--diameter", "2.0"),
}
BRIGHT_E, READ_E, GAIN, BLACK, FULL = 1.0e4, 5.0, 3.0, 64, 4095
#: The noise-free render's error against the bound: the renderer's boundary sampling (< 2e-3
#: of a pixel per boundary pixel) and the model polyline's (1e-5 px) move the fit by far less
#: than the noise (measured: at most 0.025 bounds, docs/cube_corners.md section 11).
NOISE_FREE_FRACTION = 0.25
#: Errors of the noisy images, in bounds (module docstring).
NOISY_BOUNDS = 4.0


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    from cornersim.cli import main as cornersim_main

    out = {}
    folder = tmp_path_factory.mktemp("cuts")
    for name, cube in CUBES.items():
        path = folder / f"{name}.exr"
        assert cornersim_main(["render", *POSE, *SMALL, *cube, "--out", str(path)]) == 0
        out[name] = path
    return out


def _solve(path, capsys, *extra):
    capsys.readouterr()
    code = solver_main(["solve", str(path), *extra])
    rec = json.loads(capsys.readouterr().out)
    assert code == 0 and rec["status"] == "ok", rec
    return rec


def _errors(rec):
    """Errors (rad) of phi, theta and, when given, gamma modulo 120 (hex: modulo 60)."""
    e = [rec["phi_deg"] - ANGLES[0], rec["theta_deg"] - ANGLES[1]]
    if rec["gamma_deg"] is not None:
        e.append(np.mod(rec["gamma_deg"] - ANGLES[2] + 60.0, 120.0) - 60.0)
    return np.deg2rad(e)


def _bound(path):
    label = read_label(path.with_suffix(".json"))
    cube = cube_of({"l": 2.0, "n": 1.51, **label_values(label)})
    grid = PixelGrid(128, 128, 0.02)
    return crb_cut(np.array(label["R"]), grid, BRIGHT_E, cube, read_noise_e=READ_E,
                   quant_step_e=GAIN, free_translation=True), label


def _noisy(path, tmp_path, seed):
    """The render through the solver tests' 12-bit sensor (level 1 = BRIGHT_E), a 16-bit PNG
    with the render's label beside it."""
    import cv2

    img = read_image(path).pixels.astype(float)
    level = float(np.median(img[img > 0.5 * img.max()]))
    rng = np.random.default_rng(np.random.SeedSequence([seed, 11]))
    e = rng.poisson(BRIGHT_E * np.clip(img / level, 0.0, None)) + rng.normal(0, READ_E,
                                                                          img.shape)
    dn = np.clip(np.rint(e / GAIN + BLACK), 0, FULL).astype(np.uint16)
    out = tmp_path / f"noisy{seed}.png"
    cv2.imwrite(str(out), dn)
    out.with_suffix(".json").write_bytes(path.with_suffix(".json").read_bytes())
    return out


def _check_noisy(path, tmp_path, capsys, bound, k):
    for seed in range(3):
        rec = _solve(_noisy(path, tmp_path, seed), capsys)
        err = _errors(rec)
        assert len(err) == k
        assert np.all(np.abs(err) < NOISY_BOUNDS * bound.sigma[:k]), (err, bound.sigma)


@pytest.mark.slow  # a render (~10 s) and four solves
def test_round_cut_with_chamfer_solves_all_three_angles(renders, tmp_path, capsys):
    bound, label = _bound(renders["round-chamfer"])
    assert bound.observable == ("phi", "theta", "gamma")
    rec = _solve(renders["round-chamfer"], capsys)
    assert rec["note"] is None and rec["edges_used"] == 2 + 3  # two arcs, three bands
    err = _errors(rec)
    assert np.all(np.abs(err) < NOISE_FREE_FRACTION * bound.sigma), (err, bound.sigma)
    assert np.allclose(rec["rotation"], label["R"], atol=NOISE_FREE_FRACTION
                       * float(np.max(bound.sigma)))
    _check_noisy(renders["round-chamfer"], tmp_path, capsys, bound, 3)


@pytest.mark.slow
def test_round_cut_without_chamfer_reports_the_roll_unobservable(renders, tmp_path, capsys):
    bound, label = _bound(renders["round"])
    assert bound.observable == ("phi", "theta") and np.isnan(bound.sigma[2])
    rec = _solve(renders["round"], capsys)
    assert rec["gamma_deg"] is None and rec["rotation"] is None
    assert rec["sigma_arcsec"]["gamma"] is None and ROLL_UNOBSERVABLE in rec["note"]
    err = _errors(rec)
    assert np.all(np.abs(err) < NOISE_FREE_FRACTION * bound.sigma[:2]), (err, bound.sigma)
    normal = np.array(label["R"])[:, 2]
    assert np.degrees(np.arccos(min(1.0, np.dot(rec["normal"], normal)))) * 3600 < 1.0
    _check_noisy(renders["round"], tmp_path, capsys, bound, 2)


@pytest.mark.slow
def test_hex_cut_solves(renders, tmp_path, capsys):
    bound, _ = _bound(renders["hex"])
    rec = _solve(renders["hex"], capsys)
    assert "modulo 60 deg" in rec["note"]
    err = _errors(rec)
    err[2] = np.mod(err[2] + np.pi / 6, np.pi / 3) - np.pi / 6  # the outline's 60-deg symmetry
    assert np.all(np.abs(err) < NOISE_FREE_FRACTION * bound.sigma), (err, bound.sigma)


@pytest.mark.slow  # a render (~5 s) and four solves (~5 s each)
def test_round_cut_through_the_default_optics_solves_within_the_bound(tmp_path, capsys):
    # The default optics (incoherent, NA sin 0.5 deg, 632.8 nm, defocus across the face) and
    # the default render (the ghost's round trips in it): the outline fit models both
    # (solver.outline.optics). Bound: crb_cut through the label's optics. The noise-free
    # render's error must be a small part of it (measured -0.0009 and -0.017 bounds of phi
    # and theta, -0.017 and -0.047 arcsec: the renderer's boundary sampling and the smooth
    # wrap-around of the two periodic windows), each noisy error within 4 bounds.
    from cornersim.cli import main as cornersim_main
    from solver.optics import OpticalSystem

    path = tmp_path / "round-optics.exr"
    small = ("--l", "2", "--width", "128", "--height", "128", "--pixel-size", "0.02")
    assert cornersim_main(["render", *POSE, *small, *CUBES["round"], "--out", str(path)]) == 0
    label = read_label(path.with_suffix(".json"))
    values = label_values(label)
    assert label["optics"]["model"] == "diffraction" and values["optics"]["defocus"]
    system = OpticalSystem(**values["optics"])
    cube = cube_of({"l": 2.0, "n": 1.51, **values})
    img = read_image(path).pixels.astype(float)
    level = float(np.median(img[img > 0.5 * img.max()]))
    bound = crb_cut(np.array(label["R"]), PixelGrid(128, 128, 0.02), BRIGHT_E, cube,
                    read_noise_e=READ_E, quant_step_e=GAIN, free_translation=True,
                    system=system)
    rec = _solve(path, capsys)
    assert rec["gamma_deg"] is None and ROLL_UNOBSERVABLE in rec["note"]
    err = _errors(rec)
    assert np.all(np.abs(err) < NOISE_FREE_FRACTION * bound.sigma[:2]), (err, bound.sigma)
    assert level > 0.5
    _check_noisy(path, tmp_path, capsys, bound, 2)
