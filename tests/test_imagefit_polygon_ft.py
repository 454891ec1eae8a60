"""The analytic polygon transform against known cases and a numerical FFT of a raster."""

import numpy as np
import pytest
import scipy.fft as sfft

from solver.imagefit.polygon_ft import polygon_ft, polygon_ft_grad, signed_area
from solver.raster import coverage

RNG_SEED = 20261215


def _hexagon():
    ang = np.deg2rad([5.0, 62.0, 118.0, 183.0, 245.0, 301.0])
    r = np.array([1.0, 0.9, 1.05, 0.95, 1.1, 0.92])
    return np.stack([r * np.cos(ang), r * np.sin(ang)], -1) + [0.13, -0.21]


def test_rectangle_is_a_product_of_sincs():
    x0, y0, wx, wy = 0.3, -0.2, 2.0, 1.0
    v = np.array([[x0, y0], [x0 + wx, y0], [x0 + wx, y0 + wy], [x0, y0 + wy]])
    rng = np.random.default_rng(RNG_SEED)
    fx = np.concatenate([rng.normal(0, 2, 200), [0.0, 1e-9, 0.0, 0.5, 1e-12]])
    fy = np.concatenate([rng.normal(0, 2, 200), [0.0, 0.0, 1e-9, 0.0, -1e-12]])
    ref = (wx * wy * np.sinc(wx * fx) * np.sinc(wy * fy)
           * np.exp(-2j * np.pi * (fx * (x0 + wx / 2) + fy * (y0 + wy / 2))))
    # Double-precision rounding of O(area) terms: a few 1e-16 of the area.
    np.testing.assert_allclose(polygon_ft(v, fx, fy), ref, rtol=0, atol=1e-14)


def test_zero_frequency_is_the_area_and_small_frequencies_keep_precision():
    v = _hexagon()
    area = signed_area(v)
    assert polygon_ft(v, 0.0, 0.0) == pytest.approx(area, rel=1e-15)
    # F(f) = area - 2 pi i f . (area centroid) + O(f^2): at |f| = 1e-9 /mm the O(f^2) term is
    # ~1e-17, so the computed value must match the first-order expansion to rounding.
    x, y = v[:, 0], v[:, 1]
    cr = x * np.roll(y, -1) - np.roll(x, -1) * y
    cx = np.sum((x + np.roll(x, -1)) * cr) / (6 * area)
    cy = np.sum((y + np.roll(y, -1)) * cr) / (6 * area)
    f = np.array([1e-9, -3e-9, 1e-7])
    g = np.array([2e-9, 1e-9, 0.0])
    first = area * (1 - 2j * np.pi * (f * cx + g * cy))
    np.testing.assert_allclose(polygon_ft(v, f, g), first, rtol=1e-13)
    # Clockwise vertices with orientation -1 give the same transform.
    np.testing.assert_allclose(polygon_ft(v[::-1], f, g, orientation=-1.0), first, rtol=1e-13)


def test_against_fft_of_a_fine_raster():
    v = _hexagon()
    pf, n = 0.004, 1024  # 4.1 mm box, the polygon is ~2.2 mm across
    cov = coverage(v, n, n, pf, (0.0, 0.0))  # row 0 at the top (largest y)
    # Pixel (u, v) centre at x = (u + 0.5 - n/2) pf, y = -(v + 0.5 - n/2) pf: flip rows so that
    # the array index runs with +y, then the DFT at index k is the FT at k / (n pf) times the
    # phase of the first sample's position.
    img = cov[::-1]
    spec = sfft.fft2(img) * pf * pf
    k = sfft.fftfreq(n, pf)
    x0 = (0.5 - n / 2) * pf
    sel = np.abs(k) < 8.0  # cycles/mm, well inside the raster's Nyquist (125 /mm)
    FY, FX = np.meshgrid(k[sel], k[sel], indexing="ij")
    num = spec[np.ix_(sel, sel)] * np.exp(-2j * np.pi * (FX + FY) * x0)
    num /= np.sinc(FX * pf) * np.sinc(FY * pf)  # the raster's box pixel
    ana = polygon_ft(v, FX, FY)
    # The raster's aliases: the transform at f + j / pf (|f + j/pf| >= 242 /mm, where it
    # falls off as ~perimeter / (2 pi f)^2 ~ 1e-5 mm^2 off the edge normals) times the box sinc
    # there (<= sin(pi f pf) / pi ~ 0.03), summed over a few aliases: ~1e-6 mm^2 (the area is
    # 2.9 mm^2; measured 6e-7).
    assert np.max(np.abs(num - ana)) < 3e-6
    assert np.max(np.abs(num - ana)) > 1e-9  # an honest numerical route, not the formula


def test_vertex_derivatives_match_finite_differences():
    v = _hexagon()
    rng = np.random.default_rng(RNG_SEED)
    fx, fy = rng.normal(0, 1.5, 64), rng.normal(0, 1.5, 64)
    fx[0], fy[0] = 0.0, 0.0
    d = v[1] - v[0]
    fx[1], fy[1] = -d[1], d[0]  # perpendicular to edge 0 -> 1 (alpha = 0)
    _, dF = polygon_ft_grad(v, fx, fy)
    h = 1e-6
    for j in range(len(v)):
        for c in range(2):
            vp, vm = v.copy(), v.copy()
            vp[j, c] += h
            vm[j, c] -= h
            num = (polygon_ft(vp, fx, fy) - polygon_ft(vm, fx, fy)) / (2 * h)
            # Central difference: truncation h^2 F''' ~ 1e-12 * (2 pi f D)^3, rounding
            # 1e-16 / h ~ 1e-10.
            np.testing.assert_allclose(dF[j, c], num, rtol=0, atol=1e-8)
