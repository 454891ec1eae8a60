"""Sub-pixel polygon measurement: edge profile, ideal-image accuracy, noisy accuracy."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from _solver_images import ideal_image, random_angles, sensor_image

from solver.conventions import RAD_PER_ARCSEC
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.invert import OK, invert_lines
from solver.measure import edge_profile, measure_polygon
from solver.metrics import geodesic_error
from solver.raster import coverage
from solver.solve import features_of


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0, 71.0])
def test_edge_profile_is_the_exact_box_pixel_coverage(angle_deg):
    a = np.deg2rad(angle_deg)
    nrm = np.array([np.cos(a), np.sin(a)])
    s = np.linspace(-1.2, 1.2, 41) + 0.0123  # off the profile's kinks
    # Coverage of the unit pixel centred at the origin by {n . x <= s}: a huge polygon.
    t = np.array([-nrm[1], nrm[0]])
    exact = []
    for si in s:
        p0 = si * nrm
        big = [p0 - 50 * t, p0 + 50 * t, p0 + 50 * t - 100 * nrm, p0 - 50 * t - 100 * nrm]
        exact.append(coverage(np.array(big), 1, 1, 1.0)[0, 0])  # counter-clockwise
    F, f = edge_profile(s, np.full_like(s, abs(nrm[0])), np.full_like(s, abs(nrm[1])))
    np.testing.assert_allclose(F, exact, atol=1e-9)
    h = 1e-5
    Fp, _ = edge_profile(s + h, abs(nrm[0]), abs(nrm[1]))
    Fm, _ = edge_profile(s - h, abs(nrm[0]), abs(nrm[1]))
    np.testing.assert_allclose(f, (Fp - Fm) / (2 * h), atol=1e-5)


def test_blurred_profile_is_monotonic_and_symmetric():
    s = np.linspace(-3, 3, 61)
    F, f = edge_profile(s, 0.8, 0.6, sigma=0.7)
    assert np.all(np.diff(F) > 0) and np.all(f >= 0)
    np.testing.assert_allclose(F + F[::-1], 1.0, atol=1e-12)


def _solve_ideal(angles_deg, cube=None):
    cov, grid, R = ideal_image(angles_deg, cube)
    m = measure_polygon(cov, grid)
    res = invert_lines(features_of([m]), cube, scale_mm=grid.pixel_mm)
    return m, res, R


def test_worked_example_lines_from_the_ideal_image(worked_example):
    m, res, R = _solve_ideal(worked_example.angles_deg)
    poly = returned_polygon(R)
    assert m.n_edges == 6
    np.testing.assert_allclose(m.line_angles, np.sort(poly.edge_normal_angles), atol=1e-10)
    order = np.argsort(poly.edge_normal_angles)
    np.testing.assert_allclose(m.line_distances, poly.edge_distances[order], atol=1e-9)
    # Measured centroid within the document's rounding plus the measurement's 1e-9 mm.
    np.testing.assert_allclose(m.centroid, worked_example.centroid_mm,
                               atol=worked_example.mm_atol + 1e-9)
    assert res.status[0] == OK


@pytest.mark.parametrize(
    "angles_deg",
    [(10.0, 20.0, 0.0), (200.0, 0.5, 33.0), (300.0, 45.0, -20.0), (75.0, 38.0, 170.0)],
)
def test_ideal_images_within_0p05_arcsec(angles_deg):
    m, res, R = _solve_ideal(angles_deg)
    assert res.status[0] == OK
    assert geodesic_error(R, res.R[0]) < 0.05 * RAD_PER_ARCSEC


def test_ideal_parallelogram():
    # (300, 45, -20) deg with the default cube is a parallelogram: check one we know is.
    for ang in [(0.0, 45.0, 0.0), (300.0, 45.0, -20.0), (90.0, 48.0, 0.0)]:
        m, res, R = _solve_ideal(ang)
        if m.n_edges == 4:
            assert res.status[0] == OK
            assert geodesic_error(R, res.R[0]) < 0.05 * RAD_PER_ARCSEC
            return
    pytest.fail("no parallelogram among the poses tried")


@pytest.mark.slow
def test_ideal_images_random_poses():
    rng = np.random.default_rng(np.random.SeedSequence(2024))
    worst = 0.0
    for ang in random_angles(rng, 25):
        m, res, R = _solve_ideal(ang)
        assert res.status[0] == OK, ang
        worst = max(worst, geodesic_error(R, res.R[0]))
    assert worst < 0.05 * RAD_PER_ARCSEC


def test_noisy_images_quick():
    rng = np.random.default_rng(np.random.SeedSequence(11))
    cov, grid, R = ideal_image((10.0, 20.0, 0.0))
    ms = [measure_polygon(sensor_image(cov, rng), grid, quantization_step=1.0) for _ in range(4)]
    res = invert_lines(features_of(ms), scale_mm=grid.pixel_mm)
    assert np.all(res.status == OK)
    err = geodesic_error(R, res.R)
    assert np.sqrt(np.mean(err**2)) < 1.0 * RAD_PER_ARCSEC
    # The propagated sigmas are of the size of the errors.
    assert np.all(res.sigma < 1.0 * RAD_PER_ARCSEC)


def test_dark_frame_and_scale_do_not_matter():
    rng = np.random.default_rng(np.random.SeedSequence(12))
    cov, grid, R = ideal_image((30.0, 15.0, 10.0), CubeCorner(l=4.0))
    dark = rng.uniform(0, 50, cov.shape)
    m = measure_polygon(1234.5 * cov + dark, grid, dark_frame=dark)
    res = invert_lines(features_of([m]), CubeCorner(l=4.0), scale_mm=grid.pixel_mm)
    assert res.status[0] == OK
    assert geodesic_error(R, res.R[0]) < 0.05 * RAD_PER_ARCSEC


def _exact_blurred_image(angles_deg, cube, pixel_mm, sigma_px, ss=8):
    """Noise-free camera image: Gaussian PSF on the irradiance *before* pixel integration.

    The coverage is supersampled ``ss``-fold, blurred with the Gaussian sampled at ``sigma_px
    * ss`` fine pixels (aliasing ~exp(-2 pi^2 (sigma ss)^2), nil) and binned; the fine boxes
    make up the coarse box exactly, so this is box pixel (x) continuous Gaussian to ~1e-7 of
    the contrast (checked against the closed-form straight-edge profile).
    """
    _, grid, R = ideal_image(angles_deg, cube, pixel_mm)
    W, H = grid.width, grid.height
    poly = returned_polygon(R, cube)
    fine = coverage(poly.vertices, W * ss, H * ss, pixel_mm / ss,
                    (grid.center_x, grid.center_y))
    s = sigma_px * ss
    k = np.arange(-int(np.ceil(6 * s)), int(np.ceil(6 * s)) + 1)
    taps = np.exp(-0.5 * (k / s) ** 2)
    taps /= taps.sum()
    blurred = cv2.sepFilter2D(fine, cv2.CV_64F, taps, taps, borderType=cv2.BORDER_CONSTANT)
    return blurred.reshape(H, ss, W, ss).mean(axis=(1, 3)), grid, R


@pytest.mark.parametrize("sigma_px", [1.0, 1.5])
@pytest.mark.parametrize("angles_deg", [(10.0, 20.0, 0.0), (200.0, 0.5, 33.0)])
def test_exact_blurred_small_polygons(angles_deg, sigma_px):
    # l = 4 mm at 0.08 mm: a polygon ~100 px across, 2 x 3 sigma of its edges blurred. The
    # edge model is exact for these images, so the bound is the ideal images' 0.05 arcsec
    # (observed <= 0.011 arcsec over 8 random poses at 1 px). Before the level areas grew with
    # the blur, every such image at 1.5 px failed ("saturated": blur tails in the dark area).
    # (A sampled-tap blur applied after pixel integration is a different image: 24-32 arcsec.)
    cube = CubeCorner(l=4.0)
    img, grid, R = _exact_blurred_image(angles_deg, cube, 0.08, sigma_px)
    m = measure_polygon(2700.0 * img + 100.0, grid, blur_sigma_px=sigma_px)
    res = invert_lines(features_of([m]), cube, scale_mm=grid.pixel_mm)
    assert res.status[0] == OK
    assert geodesic_error(R, res.R[0]) < 0.05 * RAD_PER_ARCSEC
