"""Dark bands of chamfered corners: the image model, the sub-pixel band fit, the pose from the
bands, the polygon's edge fits with the bands left out, and ``solve --lines``.

Images are the exact coverage of the polygon less the three bands as strips
(:func:`solver.edge_lines.band_image.chamfered_coverage`; renders of chamfered corners:
tests/test_chamfer_rendered.py), with the solver tests' 12-bit sensor where noisy.
"""

import json

import cv2
import numpy as np
import pytest

from solver.cli import main
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import chamfered_coverage
from solver.edge_lines.band_solve import solve_bands
from solver.edge_lines.bands import measure_bands
from solver.forward import returned_polygon
from solver.forward_lines import dark_lines, returned_mask
from solver.invert import invert_lines
from solver.measure import measure_polygon
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.raster import coverage
from solver.solve import SolveOptions, features_of, solve_array

PIXEL_MM = 0.02
CUBE = CubeCorner(4.0, chamfer_mm=0.06)
POSES_DEG = ([30.0, 15.0, 10.0], [100.0, 8.0, 50.0], [200.0, 25.0, -40.0])
BRIGHT_E, READ_E, GAIN, BLACK, FULL = 1.0e4, 5.0, 3.0, 64, 4095
ARCSEC = np.pi / 180 / 3600


def _scene(angles_deg, cube=CUBE, margin_px=20):
    R = rotation_matrix(*np.deg2rad(angles_deg))
    poly = returned_polygon(R, cube)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    c = np.round((lo + hi) / 2.0 / PIXEL_MM) * PIXEL_MM
    W = int(np.ceil((hi[0] - lo[0]) / PIXEL_MM)) + 2 * margin_px
    H = int(np.ceil((hi[1] - lo[1]) / PIXEL_MM)) + 2 * margin_px
    grid = PixelGrid(W, H, PIXEL_MM, float(c[0]), float(c[1]))
    return R, grid, chamfered_coverage(R, cube, grid)


def _sensor(cov, rng):
    e = rng.poisson(BRIGHT_E * cov) + rng.normal(0.0, READ_E, cov.shape)
    return np.clip(np.rint(e / GAIN + BLACK), 0, FULL).astype(np.uint16)


def _truth(R, cube=CUBE):
    return sorted(dark_lines(R, cube), key=lambda d: d.normal_angle)


def test_strip_image_is_the_exact_membership_away_from_the_band_ends():
    # Pixels the strip model calls wholly lit must return by the exact membership test at
    # their centre and corners, and pixels it calls wholly dark inside the polygon must not,
    # except within 3 chamfer widths of where a band leaves the polygon (its ends: the
    # band there is not a strip, solver.forward_lines).
    R, grid, cov = _scene(POSES_DEG[0])
    poly = returned_polygon(R, CUBE)
    full = coverage(poly.vertices, grid.width, grid.height, PIXEL_MM,
                    (grid.center_x, grid.center_y))
    x, y = grid.pixel_centers()
    X, Y = np.meshgrid(x, y)
    ends = []
    for d in dark_lines(R, CUBE):
        for k in range(len(poly.vertices)):  # crossings of the centre line with the edges
            a, b = poly.vertices[k], poly.vertices[(k + 1) % len(poly.vertices)]
            den = d.normal @ (b - a)
            if abs(den) > 1e-12:
                s = (d.offset - d.normal @ a) / den
                if 0 <= s <= 1:
                    ends.append(a + s * (b - a))
    ends = np.array(ends)
    far = np.min(np.hypot(X[..., None] - ends[:, 0], Y[..., None] - ends[:, 1]), -1) \
        > 3 * CUBE.chamfer_mm
    lit, dark = (cov == 1.0) & far, (cov == 0.0) & (full == 1.0) & far
    assert lit.sum() > 1000 and dark.sum() > 100
    h = 0.499 * PIXEL_MM
    for dx, dy in ((0, 0), (h, h), (-h, h), (h, -h), (-h, -h)):
        w = np.stack([X + dx, Y + dy], -1)
        assert np.all(returned_mask(R, CUBE, w[lit]))
        assert not np.any(returned_mask(R, CUBE, w[dark]))


@pytest.mark.parametrize("angles", POSES_DEG[:2])
def test_band_fit_noise_free(angles):
    # The strip model is the image's exact model: the fit lands on the truth to rounding.
    # Tolerance 1e-6 px (issue 12 asks near 1e-3 px; measured ~1e-12 px).
    R, grid, cov = _scene(angles)
    bm = measure_bands(cov, grid)
    for b, d in zip(bm.bands, _truth(R), strict=True):
        assert abs(b.angle - d.normal_angle) * 200 < 1e-6  # radians times ~200 px lever
        assert abs(b.offset - d.offset) / PIXEL_MM < 1e-6
        assert abs(b.half_width - d.half_width) / PIXEL_MM < 1e-6
    assert np.allclose(bm.centroid, returned_polygon(R, CUBE).centroid, atol=1e-6 * PIXEL_MM)


def test_band_fit_noisy_errors_match_the_fisher_sigmas():
    # 12 noise draws x 3 bands: the errors of (angle, offset, half-width) over the fit's own
    # sigmas. If the model and the Fisher covariance are right, z is standard normal: the RMS
    # of 36 values lies in [0.7, 1.3] (chi-square with 36 dof: 0.76-1.22 at 99 %).
    R, grid, cov = _scene(POSES_DEG[0])
    truth = _truth(R)
    rng = np.random.default_rng(np.random.SeedSequence([12, 4, 7]))
    z = []
    for _ in range(12):
        img = _sensor(cov, rng)
        bm = measure_bands(img.astype(float), grid, quantization_step=1.0)
        for b, d in zip(bm.bands, truth, strict=True):
            err = np.array([b.angle - d.normal_angle, b.offset - d.offset,
                            b.half_width - d.half_width])
            z.append(err / np.sqrt(np.diag(b.cov)))
    rms = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all(rms > 0.7) and np.all(rms < 1.3), rms


@pytest.mark.parametrize("angles", POSES_DEG)
def test_pose_from_bands_noise_free(angles):
    # Noise-free: the bands' centre lines are the edge lines exactly; measured ~1e-14 rad,
    # tolerance 1e-8 rad (issue 12: ~1e-6 rad).
    R, grid, cov = _scene(angles)
    _, _, _, R_est = solve_bands(measure_bands(cov, grid), CUBE)
    assert geodesic_error(R, R_est) < 1e-8


def _lsq(cov, grid, mask, exclude):
    m = measure_polygon(cov, grid, fill=mask, exclude=mask if exclude else None)
    r = invert_lines(features_of([m]), CUBE, (0.0, 0.0), scale_mm=PIXEL_MM)
    assert bool(r.ok[0])
    return r.R[0]


@pytest.mark.parametrize("angles", [POSES_DEG[0], POSES_DEG[1]])
def test_lsq_with_the_bands_left_out_is_exact_and_biased_without(angles):
    # Noise-free: with the bands left out of the edge fits the polygon's lines are exact
    # (< 1e-3 arcsec; measured ~3e-9); with them in (the region still filled to find it)
    # the columns where a band meets an edge pull the lines: measured 6.5-7 arcsec.
    R, grid, cov = _scene(angles)
    mask = measure_bands(cov, grid).exclusion_mask()
    masked = geodesic_error(R, _lsq(cov, grid, mask, True)) / ARCSEC
    unmasked = geodesic_error(R, _lsq(cov, grid, mask, False)) / ARCSEC
    assert masked < 1e-3
    assert unmasked > 1.0


def test_methods_on_a_chamfered_image_and_the_default_line_source():
    R, grid, cov = _scene(POSES_DEG[1])
    base = dict(pixel_mm=PIXEL_MM, center_x=grid.center_x, center_y=grid.center_y, cube=CUBE)
    assert SolveOptions(**base).band_lines
    assert not SolveOptions(**{**base, "cube": CubeCorner(4.0)}).band_lines
    assert not SolveOptions(**base, lines="polygon").band_lines
    for method, lines, tol in (("lsq", None, 1e-8), ("edge-lines", None, 1e-8),
                               ("edge-lines", "polygon", 1e-8), ("paper", None, 2.0 * ARCSEC)):
        rec = solve_array(cov, SolveOptions(**base, method=method, lines=lines),
                          quantization_step=0.0)
        assert rec["status"] == "ok", rec["error"]
        assert geodesic_error(R, np.array(rec["rotation"])) < tol, (method, lines)
    rec = solve_array(cov, SolveOptions(**base, method="edge-lines"), quantization_step=0.0)
    assert rec["edges_used"] == 3 and rec["residual_px"] < 1e-6


def test_bands_on_an_unchamfered_image_fail_cleanly():
    cube = CubeCorner(4.0)
    R = rotation_matrix(*np.deg2rad(POSES_DEG[0]))
    _, grid, _ = _scene(POSES_DEG[0])
    cov = coverage(returned_polygon(R, cube).vertices, grid.width, grid.height, PIXEL_MM,
                   (grid.center_x, grid.center_y))
    rec = solve_array(cov, SolveOptions(PIXEL_MM, grid.center_x, grid.center_y, cube,
                                        "edge-lines", lines="bands"), quantization_step=0.0)
    assert rec["status"] == "error" and "dark band" in rec["error"]


def test_cli_lines_and_chamfer_from_the_label(tmp_path, capsys):
    R, grid, cov = _scene(POSES_DEG[2])
    path = tmp_path / "img.png"
    cv2.imwrite(str(path), np.rint(cov * 60000).astype(np.uint16))
    label = {"pixel_mm": PIXEL_MM, "image_center_mm": [grid.center_x, grid.center_y],
             "l_mm": 4.0, "n": 1.51, "cube": {"chamfer_mm": CUBE.chamfer_mm}}
    (tmp_path / "img.json").write_text(json.dumps(label))
    # 16-bit quantisation of a noise-free image: errors of a few 1e-3 arcsec at most.
    for extra in ([], ["--lines", "bands"], ["--lines", "polygon"]):
        rc = main(["solve", str(path), "--method", "edge-lines", *extra])
        rec = json.loads(capsys.readouterr().out)
        assert rc == 0, rec["error"]
        assert geodesic_error(R, np.array(rec["rotation"])) < 0.05 * ARCSEC
    # Without the label's chamfer (lines from the polygon, no bands left out) it fails: the
    # bands cut the region into pieces.
    rc = main(["solve", str(path), "--method", "edge-lines", "--chamfer", "0"])
    assert rc == 1 and "bright region" in json.loads(capsys.readouterr().out)["error"]


@pytest.mark.parametrize("argv", [["--chamfer", "-1"], ["--lines", "hough"]])
def test_cli_usage_errors(tmp_path, argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["solve", str(tmp_path / "x.png"), "--pixel-size", "0.02", *argv])
    assert exc.value.code == 2
    capsys.readouterr()


def test_band_fit_of_a_blurred_image():
    # The optics' Gaussian blur before pixel integration (the blurred box model's image):
    # reference = coverage on a 3x finer grid, a sampled Gaussian of 1 px there, binned 3x3.
    # The sampled Gaussian on the fine grid is the only approximation: measured 3e-6 px
    # (2e-7 px at 5x); tolerance 1e-4 px.
    from scipy.ndimage import gaussian_filter

    R, grid, _ = _scene(POSES_DEG[0])
    k, sigma = 3, 1.0
    fine = PixelGrid(grid.width * k, grid.height * k, PIXEL_MM / k, grid.center_x,
                     grid.center_y)
    img = gaussian_filter(chamfered_coverage(R, CUBE, fine), sigma * k, mode="constant",
                          truncate=6.0)
    img = img.reshape(grid.height, k, grid.width, k).mean(axis=(1, 3))
    bm = measure_bands(img, grid, blur_sigma_px=sigma)
    for b, d in zip(bm.bands, _truth(R), strict=True):
        assert abs(b.angle - d.normal_angle) * 200 < 1e-4
        assert abs(b.offset - d.offset) / PIXEL_MM < 1e-4
        assert abs(b.half_width - d.half_width) / PIXEL_MM < 1e-4


def test_band_fit_with_the_model_half_widths():
    # Half-widths given (the model's at the pose), not fitted: the fit keeps them exactly and
    # lands on the lines as the free fit does; the covariance has no width entry.
    R, grid, cov = _scene(POSES_DEG[1])
    truth = _truth(R)
    bm = measure_bands(cov, grid, half_widths_mm=[d.half_width for d in truth])
    for b, d in zip(bm.bands, truth, strict=True):
        assert b.half_width == pytest.approx(d.half_width, rel=1e-12)
        assert abs(b.offset - d.offset) / PIXEL_MM < 1e-6
        assert b.cov[2, 2] == 0.0
