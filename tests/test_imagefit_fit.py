"""The whole-polygon optical fit on diffraction-limited images made independently of it."""

import numpy as np
import pytest
from scipy import stats

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.forward import returned_polygon
from solver.imagefit.fit import measure_polygon_optics
from solver.imagefit.lines import lines_of_polygon
from solver.invert import invert_lines
from solver.measure import measure_polygon
from solver.pixel_grid import PixelGrid
from solver.solve import features_of
from tests._imagefit_images import diffraction_image, hexagon, transfer

P_MM = 0.02
A_LEVEL, B_LEVEL = 1000.0, 100.0
NA = 0.0087


def _truth(vertices):
    ang, off = lines_of_polygon(vertices)
    order = np.argsort(ang)
    return ang[order], off[order]


def line_error_px(m, vertices):
    """Largest distance (pixels) between each fitted line and the true edge's two ends."""
    v = np.asarray(vertices)
    errs = []
    for i in range(len(v)):
        ends = np.stack([v[i - 1], v[i]])
        d = v[i] - v[i - 1]
        nrm = np.array([d[1], -d[0]]) / np.hypot(*d)
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (m.line_angles - np.arctan2(*nrm[::-1])))))))
        n_fit = np.array([np.cos(m.line_angles[j]), np.sin(m.line_angles[j])])
        errs.append(np.max(np.abs(ends @ n_fit - m.line_offsets[j])))
    return np.array(errs) / P_MM


@pytest.fixture(scope="module")
def hexagon_images():
    v = hexagon(3.0)
    grid = PixelGrid(384, 384, P_MM)
    return v, grid, {0: B_LEVEL + A_LEVEL * diffraction_image(v, grid, NA)}


def test_incoherent_lines_are_unbiased(hexagon_images):
    v, grid, imgs = hexagon_images
    tf, fc = transfer(NA, False)
    m = measure_polygon_optics(imgs[0], grid, tf, fc)
    # Floor 2e-5 px: the reference route's fine-grid aliasing (~1e-4 of the level at the
    # edges, alternating along them) and the two routes' different wrap-around (~1e-4 of the
    # level, smooth, mostly absorbed by the levels).
    assert np.max(line_error_px(m, v)) < 1e-4
    # The levels absorb the smooth part of the wrap-around: the copies' tails,
    # ~6 lambda / (pi^2 NA d) ~ 1e-3 of the level at d ~ 5 mm, nearly uniform over the polygon.
    assert m.bright == pytest.approx(A_LEVEL + B_LEVEL, rel=1e-3)
    assert m.dark == pytest.approx(B_LEVEL, abs=1e-3 * A_LEVEL)
    assert m.n_edges == 6 and m.line_cov_full.shape == (12, 12)


def test_the_edge_measurement_is_biased_on_the_same_image(hexagon_images):
    """Known-bad comparison: per-edge Gaussian-step fits miss the whole polygon's tails."""
    v, grid, imgs = hexagon_images
    # The Airy core's Gaussian equivalent, sigma = 0.21 lambda / NA = 0.76 px.
    m = measure_polygon(imgs[0], grid, blur_sigma_px=0.21 * 632.8e-6 / NA / P_MM)
    bias = np.max(line_error_px(m, v))
    assert 5e-3 < bias < 0.5  # measured 0.015 px: 150x the optical fit's tolerance


def test_coherent_lines():
    v = hexagon(1.0)  # small, to keep the coherent model's finer field grid cheap
    grid = PixelGrid(144, 144, P_MM)
    img = B_LEVEL + A_LEVEL * diffraction_image(v, grid, NA, coherent=True)
    tf, fc = transfer(NA, True)
    m = measure_polygon_optics(img, grid, tf, fc, coherent=True, pad_px=64)
    # Floor ~2e-3 px (measured 1.6e-3 here, 1.65e-3 for a 3 mm hexagon with pad 128):
    # coherent amplitude tails fall off only as 1 / x and interfere with the image, so the
    # periodisation of both routes (model 5.4 mm, reference 20 mm) leaves oscillating errors
    # ~1e-3 of the level at the edges (docs/imagefit.md).
    assert np.max(line_error_px(m, v)) < 3e-3


def test_reported_sigma_matches_the_scatter():
    v = hexagon(1.0)
    grid = PixelGrid(144, 144, P_MM)
    a, read_e = 1.0e4, 5.0  # electrons: shot noise (gain 1) and read noise
    clean = a * diffraction_image(v, grid, NA, fft_size=2048)
    tf, fc = transfer(NA, False)
    ang, off = _truth(v)
    truth = np.stack([ang, off], -1).ravel()
    # Start every noisy fit at the noise-free fit's lines (only to save time).
    # pad 32: the wrap-around's line bias (~2e-4 px) is 0.1 sigma, a 1 % change of chi^2.
    start = measure_polygon_optics(clean, grid, tf, fc, pad_px=32)
    noise = (read_e, 1.0)  # passed in here; test_noise_is_estimated checks the estimate
    seeds = np.random.SeedSequence(20261215).spawn(20)
    chi2_all, chi2_off = 0.0, 0.0
    for ss in seeds:
        rng = np.random.default_rng(ss)
        img = clean + rng.normal(size=clean.shape) * np.sqrt(read_e**2 + np.maximum(clean, 0))
        m = measure_polygon_optics(img, grid, tf, fc, pad_px=32, initial=start, noise=noise)
        est = np.stack([m.line_angles, m.line_offsets], -1).ravel()
        d = est - truth
        d[0::2] = np.angle(np.exp(1j * d[0::2]))
        chi2_all += d @ np.linalg.solve(m.line_cov_full, d)
        do = d[1::2]
        chi2_off += do @ np.linalg.solve(m.line_cov_full[1::2, 1::2], do)
    # Exact chi^2 laws if the reported covariance is right (12 and 6 per seed); two-sided
    # 99.9 % limits from the sample size, i.e. sigma within about [0.85, 1.15] and [0.8, 1.2].
    for chi2, dof in ((chi2_all, 12 * len(seeds)), (chi2_off, 6 * len(seeds))):
        lo, hi = stats.chi2.ppf([0.0005, 0.9995], dof)
        assert lo < chi2 < hi, (chi2, dof)


def test_noise_is_estimated():
    v = hexagon(1.0)
    grid = PixelGrid(144, 144, P_MM)
    a, read_e = 1.0e4, 5.0
    clean = a * diffraction_image(v, grid, NA, fft_size=2048)
    rng = np.random.default_rng(np.random.SeedSequence(7))
    img = clean + rng.normal(size=clean.shape) * np.sqrt(read_e**2 + np.maximum(clean, 0))
    tf, fc = transfer(NA, False)
    m = measure_polygon_optics(img, grid, tf, fc, pad_px=64)
    # Mean r^2 over ~1e4 dark and ~5e3 bright pixels (relative error sqrt(2 / n) ~ 1.5 % and
    # 2 %); the dark pixels' shot noise from the tails is taken out with the gain, whose error
    # moves s_b^2 by a few % more (seeds 7 to 9: -6 % to -1 % in sigma).
    assert m.noise_dark == pytest.approx(read_e, rel=0.1)
    assert m.noise_bright == pytest.approx(np.sqrt(a + read_e**2), rel=0.03)
    assert m.dof > 0 and 0.9 < m.chi2 / m.dof < 1.1  # 1 +- 0.01 for ~2e4 dof


def test_orientation_from_the_optical_fit():
    cube = CubeCorner(l=4.2)
    angles = np.deg2rad([30.0, 8.0, 10.0])
    poly = returned_polygon(rotation_matrix(*angles), cube)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    centre = np.round((lo + hi) / 2.0 / P_MM) * P_MM
    W, H = (int(np.ceil(s / P_MM)) + 60 for s in hi - lo)
    grid = PixelGrid(W, H, P_MM, float(centre[0]), float(centre[1]))
    img = B_LEVEL + A_LEVEL * diffraction_image(poly.vertices, grid, NA)
    tf, fc = transfer(NA, False)
    m = measure_polygon_optics(img, grid, tf, fc)
    res = invert_lines(features_of([m]), cube)
    got = np.array([res.phi[0], res.theta[0], res.gamma[0]])
    # Lines within 1e-5 px (2e-7 mm) move the angles by ~2e-7 mm / 4.2 mm ~ 0.01 arcsec, and
    # phi by that over sin(theta) = 0.14 (measured: 0.03 arcsec for phi, 0.005 the others).
    assert np.all(np.abs(got - angles) * ARCSEC_PER_RAD < 0.05), (got - angles) * ARCSEC_PER_RAD


@pytest.mark.slow
@pytest.mark.parametrize("coherent", [False, True])
def test_high_na_lines(coherent):
    """NA 0.03: the cutoff (95 /mm incoherent) is far above the pixels' Nyquist (25 /mm)."""
    na = 0.03
    v = hexagon(3.0)
    grid = PixelGrid(384, 384, P_MM)
    # 8 sub-pixels: the reference's fine-grid aliasing falls as ~fine^-2.5 (6e-3, 9e-4 of the
    # level at the edges for 4 and 8, incoherent); the coherent field needs its intensity
    # bandwidth (95 /mm) below the fine Nyquist frequency (200 /mm).
    img = B_LEVEL + A_LEVEL * diffraction_image(v, grid, na, coherent, fine=8)
    tf, fc = transfer(na, coherent)
    m = measure_polygon_optics(img, grid, tf, fc, coherent=coherent)
    # Tails and wrap-around are 3.4x smaller than at NA 0.0087 (lambda / NA); the floor is
    # the reference's aliasing, alternating along the edges.
    assert np.max(line_error_px(m, v)) < 1e-3


def test_bad_input_is_a_solver_error():
    grid = PixelGrid(64, 64, P_MM)
    tf, fc = transfer(NA, False)
    with pytest.raises(SolverError, match="pixel grid"):
        measure_polygon_optics(np.zeros((32, 64)), grid, tf, fc)
    with pytest.raises(SolverError, match="uniform"):
        measure_polygon_optics(np.zeros((64, 64)), grid, tf, fc)
    img = np.zeros((64, 64))
    img[10, 10] = np.nan
    with pytest.raises(SolverError, match="non-finite"):
        measure_polygon_optics(img, grid, tf, fc)
