"""The edge model with one level per sector (solver.measure.sectors, issue 14 deliverable 4).

Judged on exact-coverage images whose six sectors carry the Jones reference's levels
(tests/_sector_images.py: each sector's polygon rasterised in closed form, its trip from the
independent ray trace), against the Cramér–Rao bound of that image with the sector levels as
unknowns.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from _sector_images import BRIGHT_E, L_MM, READ_E, case_image, sector_bound_arcsec
from _solver_images import ideal_image

from solver.cli import main
from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.measure import measure_polygon
from solver.measure.sectors import SectorLevels, area_levels
from solver.metrics import geodesic_error
from solver.optics import OpticalSystem
from solver.solve import SolveOptions, measure_array, solve_measurement

ARCSEC = 206264.806
CUBE = CubeCorner(l=L_MM)


def _options(grid, **kw) -> SolveOptions:
    # The images have the apex on the axis; both models get the same inversion.
    kw.setdefault("free_translation", False)
    return SolveOptions(pixel_mm=grid.pixel_mm, center_x=grid.center_x, center_y=grid.center_y,
                        cube=CUBE, **kw)


def _error(R, m, grid) -> float:
    rec = solve_measurement(m, _options(grid), "test")
    return float(geodesic_error(R, np.array(rec["rotation"]))) * ARCSEC


def _sector_error(R, e, grid, **kw) -> float:
    return _error(R, measure_array(e, _options(grid, sector_levels=True, **kw)), grid)


def _single_error(R, e, grid) -> float:
    return _error(R, measure_polygon(e, grid, sector_model=SectorLevels(single=True)), grid)


# Isolator (PBS 0 deg + quarter-wave plate 45 deg): sectors 0.30-0.36 and 0.26-0.32, close
# enough for the single-level model to solve, so its bias can be measured (31 and 59 bounds).
@pytest.mark.parametrize("angles", [(30.0, 10.0, 10.0), (200.0, 20.0, -25.0)])
def test_sector_levels_remove_the_single_level_bias(angles):
    img, grid, R, levels = case_image(angles, "isolator")
    e = BRIGHT_E * img
    bound = sector_bound_arcsec(R, CUBE, grid, levels)
    # The single-level model moves each edge by a fraction of a pixel: measured 31 and 59
    # bounds; 10 bounds is "measurably biased" by far.
    assert _single_error(R, e, grid) > 10.0 * bound
    # The per-sector model is the image's exact model here (noise-free), so what is left is
    # the Gauss-Newton convergence: measured < 1e-3 arcsec; 0.05 bound leaves room for the
    # boundary guard's cut, nothing for a level bias.
    assert _sector_error(R, e, grid) < 0.05 * bound


@pytest.mark.parametrize("case,angles", [("crossed", (30.0, 10.0, 10.0)),
                                         ("crossed", (200.0, 20.0, -25.0)),
                                         ("parallel", (200.0, 20.0, -25.0))])
def test_sector_levels_solve_what_the_single_level_model_cannot(case, angles):
    """Levels from 0.04 to 0.89 of the beam: today's measurement refuses these images (the
    sectors' spread counts as noise, or the threshold splits the region)."""
    img, grid, R, levels = case_image(angles, case)
    e = BRIGHT_E * img
    with pytest.raises(SolverError):
        solve_measurement(measure_polygon(e, grid), _options(grid), "test")
    bound = sector_bound_arcsec(R, CUBE, grid, levels)
    assert _sector_error(R, e, grid) < 0.05 * bound  # as above: the exact model, noise-free
    # With a free apex the passes' poses come from the free inversion: the same, where the
    # inversion tells the mirror pose apart (apex_max_mm; without it the first pass may take
    # the mirror pose, whose sector boundaries differ, and the solve fails).
    if "apex_max_mm" in SolveOptions.__dataclass_fields__:
        assert _sector_error(R, e, grid, free_translation=True) < 0.05 * bound


@pytest.mark.slow
def test_sector_levels_reach_the_bound_with_noise():
    """Shot and read noise (the default sensor's 10000 e- at irradiance 1, 2.5 e- read): the
    RMS error over 12 seeds is the bound's (the done-when: within 1.5x), while the
    single-level model's is dominated by its bias."""
    img, grid, R, levels = case_image((30.0, 10.0, 10.0), "isolator")
    bound = sector_bound_arcsec(R, CUBE, grid, levels)
    rng = np.random.default_rng(np.random.SeedSequence(1414))
    errs, single = [], []
    for _ in range(12):
        e = rng.poisson(BRIGHT_E * img) + rng.normal(0.0, READ_E, img.shape)
        errs.append(_sector_error(R, e, grid))
        single.append(_single_error(R, e, grid))
    ratio = float(np.sqrt(np.mean(np.square(errs)))) / bound
    # 12 samples of a 3-dof error: the RMS ratio's sampling spread is ~1/sqrt(2 * 36) = 12 %;
    # 0.7 (3 sigma below 1) to 1.5 (the done-when).
    assert 0.7 < ratio < 1.5
    assert float(np.sqrt(np.mean(np.square(single)))) > 10.0 * bound


def test_uniform_levels_agree_with_the_single_level_model():
    """On a one-level image both models are exact: the same pose to far below the bound."""
    cov, grid, R = ideal_image((30.0, 20.0, 10.0), CUBE)
    e = BRIGHT_E * 0.9 * cov
    default = _error(R, measure_polygon(e, grid), grid)
    sector = _sector_error(R, e, grid)
    assert default < 0.05 and sector < 0.05  # arcsec; the bound is ~1.2 arcsec


def test_robust_noise_ignores_the_sector_steps():
    """area_levels' noise is the pixel noise, not the spread of the sector levels."""
    img, grid, R, _ = case_image((30.0, 10.0, 10.0), "crossed")
    rng = np.random.default_rng(np.random.SeedSequence(7))
    e = BRIGHT_E * img + rng.normal(0.0, 10.0, img.shape)
    inner = (img > 0.2).astype(np.uint8)
    inner = cv2.erode(inner, np.ones((9, 9), np.uint8))
    outer = (cv2.dilate((img > 0).astype(np.uint8), np.ones((9, 9), np.uint8)) == 0)
    _, _, s_a, s_b = area_levels(e, inner, outer.astype(np.uint8))
    assert float(np.std(e[inner > 0])) > 100.0  # the sectors' spread (0.28-0.64 of 10^4)
    # MAD of ~10^5 Gaussian differences: within 2 % of sigma = 10 (its spread is ~0.4 %).
    assert s_b == pytest.approx(10.0, rel=0.02)
    # Inside, the differences across the six boundary rays (~800 of ~40000 pairs, 2 %) are
    # outliers that raise the MAD by about 1.6 times their fraction (measured +3.7 %): 10 %
    # still tells the pixel noise from the sectors' spread (> 10 times larger).
    assert s_a == pytest.approx(10.0, rel=0.1) and s_a > 9.8


def test_cli_sector_levels(tmp_path, capsys):
    img, grid, R, levels = case_image((30.0, 10.0, 10.0), "crossed")
    png = tmp_path / "crossed.png"
    cv2.imwrite(str(png), np.rint(60000.0 * img).astype(np.uint16))
    argv = ["solve", str(png), "--pixel-size", str(grid.pixel_mm), "--center-x",
            repr(grid.center_x), "--center-y", repr(grid.center_y), "--l", str(L_MM)]
    assert main(argv) == 1  # the single-level model refuses it
    capsys.readouterr()
    assert main([*argv, "--sector-levels"]) == 0
    rec = json.loads(capsys.readouterr().out)
    err = float(geodesic_error(R, np.array(rec["rotation"]))) * ARCSEC
    # 16-bit rounding of a 60000 DN image is far below the bound (~1.7 arcsec at 10^4 e-).
    assert err < 0.1


def test_sector_levels_refuse_the_optics_fit():
    with pytest.raises(SolverError, match="geometric edge model"):
        SolveOptions(pixel_mm=0.02, sector_levels=True, optics=OpticalSystem(defocus=False))


def _two_node_image(angles_deg, cube, indices, weights):
    """Exact-coverage image of a broad source: the weighted mean of the polygons at the
    nodes' indices (the renderer's spectrum rule), on a grid around the polygon."""
    from solver.conventions import rotation_matrix
    from solver.forward import returned_polygon
    from solver.pixel_grid import PixelGrid
    from solver.raster import coverage

    R = rotation_matrix(*np.deg2rad(angles_deg))
    v = returned_polygon(R, cube).vertices
    lo, hi = v.min(0) - 0.5, v.max(0) + 0.5
    centre = np.round((lo + hi) / 2.0 / 0.02) * 0.02
    W, H = (int(x) for x in np.ceil((hi - lo) / 0.02))
    grid = PixelGrid(W, H, 0.02, float(centre[0]), float(centre[1]))
    img = sum(w * coverage(returned_polygon(R, CubeCorner(l=cube.l, n=n)).vertices, W, H,
                           0.02, centre) for n, w in zip(indices, weights, strict=True))
    return img / float(np.sum(weights)), grid, R


@pytest.mark.slow
def test_spectrum_nodes_remove_the_bandwidth_bias():
    """A 30 nm LED at 632.8 nm on N-BK7 (its 2-node rule: 620.06 and 645.54 nm, equal
    weights), l = 12.1 mm at 20 deg tilt: the dispersive edges' two steps lie 0.16 px apart,
    and a one-step fit of them is biased."""
    from solver.crb import crb_image

    indices, weights = (1.5155373258, 1.5146640687), (0.5, 0.5)
    cube = CubeCorner(l=12.1, n=1.5150891983)  # the centre wavelength's index
    img, grid, R = _two_node_image((30.0, 20.0, 10.0), cube, indices, weights)
    e = BRIGHT_E * 0.9 * img
    bound = crb_image(R, grid, BRIGHT_E * 0.9, cube, read_noise_e=READ_E).geodesic_rms * ARCSEC

    def err(**kw):
        opts = SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, cube,
                            free_translation=False, **kw)
        rec = solve_measurement(measure_array(e, opts), opts, "test")
        return float(geodesic_error(R, np.array(rec["rotation"]))) * ARCSEC

    # Measured 0.166 arcsec = 1.18 bounds (noise-free): half a bound is "measurably biased".
    assert err(sector_levels=True) > 0.5 * bound
    # The model is then exact (noise-free): what is left is the convergence (measured
    # 5e-10 arcsec); 0.05 bound.
    assert err(sector_levels=True, spectrum_nodes=(indices, weights)) < 0.05 * bound
