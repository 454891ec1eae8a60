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


def _default_optics_round(tmp_path, capsys, apex=(0.0, 0.0)):
    """The round cut rendered by default (optics, ghost) with its apex at ``apex`` (mm),
    solved noise-free and with the sensor's noise; returns the noise-free record, its errors
    (rad), the bound and the noisy errors over their bounds (3 images x phi, theta)."""
    from cornersim.cli import main as cornersim_main
    from solver.optics import OpticalSystem

    path = tmp_path / "round-optics.exr"
    small = ("--l", "2", "--width", "128", "--height", "128", "--pixel-size", "0.02",
             "--tx", repr(apex[0]), "--ty", repr(apex[1]))
    assert cornersim_main(["render", *POSE, *small, *CUBES["round"], "--out", str(path)]) == 0
    label = read_label(path.with_suffix(".json"))
    values = label_values(label)
    assert label["optics"]["model"] == "diffraction" and values["optics"]["defocus"]
    assert np.allclose(label["t_mm"][:2], apex)
    system = OpticalSystem(**values["optics"])
    cube = cube_of({"l": 2.0, "n": 1.51, **values})
    img = read_image(path).pixels.astype(float)
    level = float(np.median(img[img > 0.5 * img.max()]))
    assert level > 0.5
    bound = crb_cut(np.array(label["R"]), PixelGrid(128, 128, 0.02), BRIGHT_E, cube,
                    read_noise_e=READ_E, quant_step_e=GAIN, t_xy=apex, free_translation=True,
                    system=system)
    rec = _solve(path, capsys)
    assert rec["gamma_deg"] is None and ROLL_UNOBSERVABLE in rec["note"]
    z = []
    for seed in range(3):
        err = _errors(_solve(_noisy(path, tmp_path, seed), capsys))
        assert len(err) == 2
        z.extend(err / bound.sigma[:2])
    return rec, _errors(rec), bound, np.array(z)


@pytest.mark.slow  # a render (~5 s) and four solves (~5 s each)
def test_round_cut_through_the_default_optics_solves_within_the_bound(tmp_path, capsys):
    # The default optics (incoherent, NA sin 0.5 deg, 632.8 nm, defocus across the face) and
    # the default render (the ghost's round trips in it): the outline fit models both
    # (solver.outline.optics). Bound: crb_cut through the label's optics. The noise-free
    # render's error must be a small part of it (measured -0.0016 and -0.024 bounds of phi
    # and theta, -0.030 and -0.066 arcsec: the renderer's boundary sampling and the smooth
    # wrap-around of the two periodic windows; -0.017 and -0.047 arcsec when the optics' fit
    # ran at the mirror pose, whose apex was then 2.1 bounds off), each noisy error within 4
    # bounds.
    _, err, bound, z = _default_optics_round(tmp_path, capsys)
    assert np.all(np.abs(err) < NOISE_FREE_FRACTION * bound.sigma[:2]), (err, bound.sigma)
    assert np.all(np.abs(z) < NOISY_BOUNDS), z


#: Apex of the off-axis round cut, mm (|t| = 0.094 mm, issue 12's "up to 0.1 mm"; 4.7 px).
OFF_AXIS_APEX = (0.08, -0.05)
#: Lower limit of the RMS of the 6 noisy errors over their bounds: an efficient fit's
#: ``chi2_6 / 6`` falls below 0.2**2 with a chance of 3e-4; below it the bound would be too
#: large (or the noise not the sensor's) and the upper checks would pass for nothing.
NOISY_RMS_MIN = 0.2


@pytest.mark.slow  # a render (~5 s) and four solves (~5 s each)
def test_off_axis_round_cut_through_the_default_optics_solves_with_its_apex(tmp_path, capsys):
    # Issue 12: the apex 0.094 mm off the axis. The outline model moves its region, bands and
    # depth map with the apex (solver.outline.optics); the bound is crb_cut at that apex.
    # Noise-free: the angles' errors a small part of the bound as on the axis, the fitted apex
    # within a quarter of its bound (measured -0.001 and -0.019 bounds of phi and theta, apex
    # 0.006 and 0.004 bounds; before the optics' fit started at the reported pose, not its
    # mirror: apex 2.1 bounds off, tests/test_outline_mirror.py); noisy: each error within 4
    # bounds, their RMS above NOISY_RMS_MIN.
    rec, err, bound, z = _default_optics_round(tmp_path, capsys, OFF_AXIS_APEX)
    assert np.all(np.abs(err) < NOISE_FREE_FRACTION * bound.sigma[:2]), (err, bound.sigma)
    d = np.array(rec["apex_mm"][:2]) - OFF_AXIS_APEX
    assert np.all(np.abs(d) < NOISE_FREE_FRACTION * bound.sigma_t), (d, bound.sigma_t)
    assert np.all(np.abs(z) < NOISY_BOUNDS), z
    assert np.sqrt(np.mean(z**2)) > NOISY_RMS_MIN, z
