"""lsq on round and hex cuts (solver.outline): the outline's pixels, the dark bands, the bound.

Images here are the exact forward model's coverage (solver.forward_cut.returned_region at
16384 directions, far finer than the solver's model polyline) with the solver tests' 12-bit
sensor where noisy. tests/test_outline_renders.py solves real Mitsuba renders.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.cli import main
from solver.conventions import rotation_matrix
from solver.crb_cut import crb_cut
from solver.cube_corner import CubeCorner
from solver.forward_cut import returned_region
from solver.outline.model import SparsePixels, polygon_coverage_at, unit_image
from solver.outline.solve import ROLL_UNOBSERVABLE
from solver.pixel_grid import PixelGrid
from solver.raster import coverage
from solver.solve import SolveOptions, solve_array

ARCSEC = np.pi / 180 / 3600
#: A small round corner: l = 2 mm, a 2.4 mm circle, 0.04 mm pixels, 96 x 96 (~60 px across).
ROUND = CubeCorner(2.0, cut="round", diameter_mm=2.4)
HEX = CubeCorner(2.0, cut="hex", diameter_mm=2.4)
GRID = PixelGrid(96, 96, 0.04, 0.1, 0.0)
POSE_DEG = (30.0, 12.0, 5.0)
T_XY = (0.012, -0.007)
BRIGHT_E, READ_E, GAIN, BLACK, FULL = 1.0e4, 5.0, 3.0, 64, 4095


def _exact(cube, angles_deg=POSE_DEG, t_xy=T_XY, grid=GRID):
    R = rotation_matrix(*np.deg2rad(angles_deg))
    reg = returned_region(R, cube, t_xy, 16384)
    # The column-local closed form (equal to solver.raster.coverage, first test): fast.
    pix = SparsePixels.of_mask(grid, np.ones((grid.height, grid.width), bool))
    cov = np.zeros((grid.height, grid.width))
    cov[pix.v, pix.u] = polygon_coverage_at(reg.boundary, pix)
    return R, cov


def _sensor(cov, rng):
    e = rng.poisson(BRIGHT_E * cov) + rng.normal(0.0, READ_E, cov.shape)
    return np.clip(np.rint(e / GAIN + BLACK), 0, FULL).astype(np.uint16)


def _errors_arcsec(rec, angles_deg=POSE_DEG):
    out = [(rec["phi_deg"] - angles_deg[0]) * 3600, (rec["theta_deg"] - angles_deg[1]) * 3600]
    if rec["gamma_deg"] is not None:
        out.append((np.mod(rec["gamma_deg"] - angles_deg[2] + 60, 120) - 60) * 3600)
    return np.array(out)


def test_column_local_coverage_is_raster_coverage():
    # The solver's sparse coverage against solver.raster's whole-grid closed form: the same
    # formula summed over fewer edges, so equal to rounding (measured 2e-11).
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    reg = returned_region(R, ROUND, T_XY, 512)
    full = coverage(reg.boundary, GRID.width, GRID.height, GRID.pixel_mm, (0.1, 0.0))
    pix = SparsePixels.of_mask(GRID, np.ones((96, 96), bool))
    mine = polygon_coverage_at(reg.boundary, pix)
    assert np.max(np.abs(mine - full[pix.v, pix.u])) < 1e-9


def test_model_polyline_area_matches_the_exact_boundary():
    # The model's 512-direction polyline, arc-corrected, against the 16384-direction one:
    # the area per boundary pixel differs by 2e-7 px, measured (the inscribed polyline alone:
    # 3e-5, which biased the tilt by up to 2 arcsec at l = 4 mm); tolerance 2e-6.
    R, cov = _exact(ROUND)
    pix = SparsePixels.of_mask(GRID, np.ones((96, 96), bool))
    model = unit_image(R, T_XY, ROUND, pix)
    n_edge = np.count_nonzero((cov > 0) & (cov < 1))
    assert abs(model.sum() - cov[pix.v, pix.u].sum()) / n_edge < 2e-6


def test_round_noise_free_gives_phi_theta_and_no_roll():
    # Exact image (levels 0.1 and 0.9): the fitted model differs from it only by its polyline
    # (above), measured errors 0.01 arcsec; tolerance 0.1 arcsec (against a bound of ~17 and 3
    # arcsec at the noisy test's light). The roll is unobservable: null, with the reason.
    R, cov = _exact(ROUND)
    rec = solve_array(0.1 + 0.8 * cov, SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=ROUND))
    assert rec["status"] == "ok", rec
    assert np.all(np.abs(_errors_arcsec(rec)) < 0.1), rec
    assert rec["gamma_deg"] is None and rec["rotation"] is None
    assert rec["sigma_arcsec"]["gamma"] is None
    assert ROLL_UNOBSERVABLE in rec["note"]
    assert np.allclose(rec["normal"], R[:, 2], atol=0.1 * ARCSEC)
    assert np.allclose(rec["apex_mm"], T_XY, atol=1e-5)  # 1e-5 mm = 2.5e-4 px


def test_hex_noise_free_gives_the_roll_modulo_60():
    R, cov = _exact(HEX)
    rec = solve_array(0.1 + 0.8 * cov, SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=HEX))
    assert rec["status"] == "ok", rec
    err = _errors_arcsec(rec)
    err[2] = (np.mod(err[2] / 3600 + 30, 60) - 30) * 3600  # the outline's 60-degree symmetry
    # Straight edges: the model is exact; measured < 1e-3 arcsec.
    assert np.all(np.abs(err) < 0.01), rec
    assert "modulo 60 deg" in rec["note"]


def test_crb_of_a_round_cut_has_no_roll_and_a_chamfer_gives_it():
    R, _ = _exact(ROUND)
    plain = crb_cut(R, GRID, BRIGHT_E, ROUND, read_noise_e=READ_E, quant_step_e=GAIN)
    assert plain.observable == ("phi", "theta") and np.isnan(plain.sigma[2])
    assert np.all(np.isfinite(plain.sigma[:2])) and np.all(plain.sigma[:2] > 0)
    # Pure shot noise: four times the light halves the bound (F scales with the light).
    shot = [crb_cut(R, GRID, k * BRIGHT_E, ROUND).sigma[:2] for k in (1, 4)]
    np.testing.assert_allclose(shot[1] / shot[0], 0.5, rtol=1e-3)
    assert np.all(plain.sigma[:2] > shot[0])  # read noise and quantisation only add
    chamfered = CubeCorner(2.0, cut="round", diameter_mm=2.4, chamfer_mm=0.06)
    ch = crb_cut(R, GRID, BRIGHT_E, chamfered, read_noise_e=READ_E, quant_step_e=GAIN)
    assert ch.observable == ("phi", "theta", "gamma") and np.all(np.isfinite(ch.sigma))


def test_noisy_round_sigma_is_the_bound():
    # The fit's sigma is the inverse Fisher matrix of the same model with the measured noise:
    # it must equal the Cramér-Rao bound (free apex) to the levels' estimated spreads (a few
    # per cent over ~1000 pixels each); measured ratios 0.97-1.05 (16 draws, the slow test
    # below: mean 1.01 and 1.04). One draw.
    R, cov = _exact(ROUND)
    bound = crb_cut(R, GRID, BRIGHT_E, ROUND, read_noise_e=READ_E, quant_step_e=GAIN,
                    t_xy=T_XY, free_translation=True)
    rng = np.random.default_rng(np.random.SeedSequence([7, 1]))
    for _ in range(1):
        rec = solve_array(_sensor(cov, rng), SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=ROUND))
        assert rec["status"] == "ok", rec
        sig = np.array([rec["sigma_arcsec"]["phi"], rec["sigma_arcsec"]["theta"]]) * ARCSEC
        assert np.all((sig / bound.sigma[:2] > 0.9) & (sig / bound.sigma[:2] < 1.1)), sig


@pytest.mark.slow  # ~1-5 s per draw
def test_noisy_round_errors_over_the_bound():
    # 16 draws x 2 angles: errors over the Cramér-Rao bound. An efficient unbiased fit has a
    # standard-normal z: the RMS of 32 values lies in [0.73, 1.25] at 99 % (chi-square, 32
    # dof); below, 5 % more for the bound's Gaussian approximation of the Poisson and
    # quantisation noise (tests/test_crb.py); above, 20 % for the fit's measured noise model.
    R, cov = _exact(ROUND)
    bound = crb_cut(R, GRID, BRIGHT_E, ROUND, read_noise_e=READ_E, quant_step_e=GAIN,
                    t_xy=T_XY, free_translation=True)
    rng = np.random.default_rng(np.random.SeedSequence([7, 2]))
    z = []
    for _ in range(16):
        rec = solve_array(_sensor(cov, rng), SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=ROUND))
        assert rec["status"] == "ok", rec
        z.append(_errors_arcsec(rec) * ARCSEC / bound.sigma[:2])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.73 - 0.05 < rms < 1.25 * 1.2, rms


def test_cli_cut_option_selects_the_round_path(tmp_path, capsys):
    # --cut round --diameter D, as `python -m solver forward`, on an image without a label.
    import cv2

    _, cov = _exact(ROUND)
    path = tmp_path / "round.png"
    cv2.imwrite(str(path), np.rint(64 + 3000 * cov).astype(np.uint16))
    args = ["solve", str(path), "--pixel-size", "0.04", "--center-x", "0.1", "--l", "2"]
    assert main(args) == 1  # the triangle's lines: refused
    capsys.readouterr()
    assert main(args + ["--cut", "round", "--diameter", "2.4"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["gamma_deg"] is None and ROLL_UNOBSERVABLE in rec["note"]
    assert np.all(np.abs(_errors_arcsec(rec)) < 1.0), rec  # 12-bit rounding of the levels
    assert main(args + ["--cut", "triangle", "--diameter", "2.4"]) == 2
    assert "diameter_mm is for round and hex cuts" in capsys.readouterr().err


def test_known_apex_small_tilt_starts_from_the_centroid():
    # At 0.3 deg the outline is nearly a circle and its moments start the tilt at 0, from
    # where the fit fell into the mirror branch (phi + 180); with the apex known the centroid
    # (B's image, C(theta) towards phi) starts it instead. Errors: theta 0.01 arcsec; phi
    # 0.9 arcsec (times sin 0.3 deg: 5e-3 arcsec of the normal). Tolerances 10x.
    angles = (250.0, 0.3, 0.0)
    R, cov = _exact(ROUND, angles, (0.0, 0.0))
    rec = solve_array(0.1 + 0.8 * cov, SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=ROUND,
                                                    free_translation=False))
    assert rec["status"] == "ok", rec
    err = _errors_arcsec(rec, angles)
    assert abs(err[0]) < 10.0 and abs(err[1]) < 0.1, err
    assert rec["apex_mm"] == [0.0, 0.0] and rec["apex_sigma_mm"] is None


# Images through diffraction optics: tests/test_outline_optics.py (the optics' model, its
# bound, the refusal of coherent light).
