"""Optics PSF: flux conservation, the Gaussian edge-spread function, the Airy pattern."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cornersim.sensor.model import SensorParams
from cornersim.sensor.psf import (
    airy_kernel,
    apply_psf,
    bessel_j1,
    convolve_separable,
    gaussian_taps,
)

BASE = SensorParams(photons_per_pixel=1.0)


def _bessel_j0(x: float) -> float:
    """J0 by the trapezoidal rule on the periodic integral (independent of the module's J1)."""
    t = np.linspace(0, 2 * np.pi, 4096, endpoint=False)
    return float(np.mean(np.cos(x * np.sin(t))))


@pytest.mark.parametrize(
    "psf",
    [
        {"psf": "gaussian", "psf_sigma_px": 0.75},
        {"psf": "gaussian", "psf_sigma_px": 3.0},
        {"psf": "gaussian", "psf_sigma_px": 20.0},  # kernel wider than the image
        {"psf": "airy", "f_number": 10.0},
        {"psf": "airy", "f_number": 150.0},
    ],
)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_psf_conserves_flux_even_with_light_on_the_border(psf, dtype):
    p = dataclasses.replace(BASE, **psf)
    img = np.random.default_rng(1).random((37, 52)).astype(dtype)
    img[0, :] = 5.0  # bright border rows and columns
    img[:, -1] = 5.0
    out = apply_psf(img, p)
    assert out.shape == img.shape and out.min() > -1e-9
    # float32: each output pixel carries ~6e-8 relative round-off; the sum far less
    rtol = 1e-6 if (dtype == np.float32 and psf["psf"] == "gaussian") else 1e-12
    assert out.sum(dtype=np.float64) == pytest.approx(img.sum(dtype=np.float64), rel=rtol)
    assert not np.allclose(out, img)  # it did blur


def test_rows_of_the_separable_blur_match_the_full_blur():
    img = np.random.default_rng(2).random((50, 30))
    taps = gaussian_taps(1.7)
    full = convolve_separable(img, taps)
    for rows in (slice(0, 7), slice(20, 33), slice(44, 50)):
        np.testing.assert_array_equal(convolve_separable(img, taps, rows), full[rows])


def test_gaussian_taps_have_the_right_variance():
    # the sampled Gaussian's variance differs from sigma^2 by ~exp(-2 pi^2 sigma^2): < 1e-8
    for sigma in (1.0, 2.5):
        taps = gaussian_taps(sigma)
        k = np.arange(taps.size) - taps.size // 2
        assert taps.sum() == pytest.approx(1.0, abs=1e-15)
        assert np.sum(taps * k**2) == pytest.approx(sigma**2, rel=1e-3)  # 4-sigma truncation


def test_gaussian_psf_on_an_edge_gives_the_erfc_edge_spread():
    """A vertical edge at x_e (sub-pixel) blurred by sigma = 2 px.

    Truth: the pixel average of ESF(x) = 0.5 erfc((x_e - x) / (sigma sqrt 2)) (light on the
    right). The discrete convolution of box-averaged samples is a midpoint rule, exact up to
    p^2/24 max|ESF''| = 0.242 / (24 sigma^2) = 0.0025 for sigma = 2 px; tolerance 0.004.
    """
    sigma, x_edge, w = 2.0, 40.3, 80
    u = np.arange(w)
    frac = np.clip(u + 1 - x_edge, 0.0, 1.0)  # box average of the step over each pixel
    img = np.tile(frac, (16, 1))
    out = apply_psf(img, dataclasses.replace(BASE, psf="gaussian", psf_sigma_px=sigma))

    def esf_integral(x):  # antiderivative of 0.5 erfc((x_e - x) / (sigma sqrt 2))
        z = (x - x_edge) / sigma
        phi = 0.5 * math.erfc(-z / math.sqrt(2))
        return sigma * (z * phi + math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi))

    truth = np.array([esf_integral(i + 1) - esf_integral(i) for i in u])
    inner = slice(15, 65)  # beyond 12 sigma of the mirrored borders
    err = np.abs(out[8, inner] - truth[inner])
    assert err.max() < 0.004, err.max()
    # the test can tell a 5 % wrong sigma: the ESF slope changes by 0.012 at x_e +- sigma
    wrong = apply_psf(img, dataclasses.replace(BASE, psf="gaussian", psf_sigma_px=1.05 * sigma))
    assert np.abs(wrong[8, inner] - truth[inner]).max() > 0.004


def test_bessel_j1_matches_tabulated_values():
    x = np.array([0.0, 1.0, 3.8317059702075125, 5.0, 20.0, 24.9, 25.1, 100.0])
    # reference values computed with scipy.special.j1 (either side of the method switch at 25)
    ref = np.array([0.0, 0.44005058574493355, 0.0, -0.3275791375914653, 0.0668331241758502,
                    -0.1348556995314088, -0.11463478413442246, -0.0771453520141123])
    np.testing.assert_allclose(bessel_j1(x), ref, atol=1e-8)


def test_airy_kernel_has_its_dark_ring_and_encircled_energy():
    # lambda N = 632.8e-6 mm * 300 = 0.19 mm = 9.5 px: a well-sampled pattern
    lam_n_px = 632.8e-6 * 300 / 0.02
    k = airy_kernel(632.8, 300.0, 0.02)
    r = k.shape[0] // 2
    assert k.sum() == pytest.approx(1.0, abs=1e-12)
    profile = k[r, r:]
    first_zero = 1.2196698912665045 * lam_n_px  # 3.8317 / pi lambda N
    i_min = int(np.argmin(profile[: int(1.6 * lam_n_px)]))
    assert abs(i_min - first_zero) <= 1.0  # pixel grid resolution
    # energy within x = 10.17 (third dark ring), relative to the kernel (which holds 99.5 %)
    radius_px = 10.173468135062722 / np.pi * lam_n_px
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    inside = k[np.hypot(xx, yy) <= radius_px].sum() * 0.995
    x = 10.173468135062722
    ee = 1 - _bessel_j0(x) ** 2 - float(bessel_j1(np.array([x]))[0]) ** 2
    # pixelation of the circle boundary: the ring at the dark zero holds little energy
    assert inside == pytest.approx(ee, abs=0.01)
