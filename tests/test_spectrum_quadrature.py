"""The wavelength quadrature: exactness, the table rule, and convergence on the B-point shift."""

import math

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.polarization.options import Spectrum, parse_spectrum
from cornersim.polarization.spectrum import (
    glass_indices,
    hermite_error_bound,
    integrate,
    integrate_with_error,
    quadrature,
)
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon

LED = parse_spectrum("led:632.8:30")


def _gauss_moment(k, mu, sigma):
    """E[X^k] of a normal distribution (binomial sum of central moments (j-1)!!)."""
    total = 0.0
    for j in range(0, k + 1, 2):
        total += math.comb(k, j) * mu ** (k - j) * sigma**j * math.prod(range(j - 1, 0, -2))
    return total


def test_gauss_hermite_is_exact_to_degree_2n_minus_1():
    mu, sigma = 0.3, 0.7  # a unit-scale Gaussian keeps the moments O(1)
    s = Spectrum("led", mu, sigma * 2 * math.sqrt(2 * math.log(2)))
    for n in range(1, 7):
        lam, w = quadrature(s, n)
        assert w.sum() == pytest.approx(1.0, abs=1e-14)
        for k in range(2 * n):
            assert w @ lam**k == pytest.approx(_gauss_moment(k, mu, sigma), abs=1e-12)
        assert abs(w @ lam ** (2 * n) - _gauss_moment(2 * n, mu, sigma)) > 1e-3


def test_table_rule_of_a_sampled_gaussian_is_gauss_hermite(tmp_path):
    """A Gaussian tabulated every 0.5 nm to +-6.7 sigma: the table's Gauss nodes are the
    Gauss-Hermite ones to the table's own error (linear interpolation, h^2/8 |S''| ~ 1e-3 of
    the peak), well inside 0.02 nm."""
    lam = np.arange(547.5, 718.0, 0.5)
    power = np.exp(-0.5 * ((lam - 632.8) / LED.sigma_nm) ** 2)
    path = tmp_path / "led.csv"
    path.write_text("\n".join(f"{a},{b}" for a, b in zip(lam, power, strict=True)))
    table = parse_spectrum(str(path))
    for n in (1, 3, 5):
        (a, wa), (b, wb) = quadrature(table, n), quadrature(LED, n)
        assert np.allclose(a, b, atol=0.02) and np.allclose(wa, wb, atol=1e-4)


def test_laser_has_one_node_and_bad_counts_are_refused():
    assert quadrature(Spectrum("laser", 532.0), 5)[0].tolist() == [532.0]
    for bad in (0, 41, 2.5, True):
        with pytest.raises(CornersimError, match="wavelength nodes"):
            quadrature(LED, bad)


def test_bk7_dispersion_shifts_the_centroid_by_micrometres():
    """The issue's numbers: N-BK7 changes by about 1e-3 over 30 nm at 632.8 nm (Sellmeier:
    1.0285e-3), and that moves the centroid by about 2 um at theta = 20 deg (exact model)."""
    n = glass_indices("N-BK7", [617.8, 647.8])
    assert n[0] - n[1] == pytest.approx(1.0285e-3, abs=1e-6)
    R = rotation_matrix(*np.deg2rad([0.0, 20.0, 0.0]))
    c = [returned_polygon(R, CubeCorner(12.1, ni)).centroid for ni in n]
    # dB/dn = l sec^2(theta_n) tan(theta_n) / n in the tilt plane, times cos(theta) in the image
    th_n = np.arcsin(np.sin(np.deg2rad(20.0)) / 1.5151)
    slope = 12.1 * np.tan(th_n) / np.cos(th_n) ** 2 / 1.5151 * np.cos(np.deg2rad(20.0))
    assert np.linalg.norm(c[0] - c[1]) == pytest.approx(slope * (n[0] - n[1]), rel=0.01)
    assert 1.5e-3 < np.linalg.norm(c[0] - c[1]) < 2.5e-3


@pytest.mark.parametrize("theta", [20.0, 45.0])
def test_centroid_quadrature_converges_like_gauss_hermite(theta):
    """The spectral-mean centroid for a 30 nm LED: one node (the centre) misses by
    sigma^2 |c''| / 2 (about 2e-5 mm), and each further node gains a factor of several hundred,
    as the N! / (2N)! sigma^(2N) bound says for a function this smooth in wavelength."""
    R = rotation_matrix(*np.deg2rad([10.0, theta, 0.0]))

    def centroid(lam, n):
        return returned_polygon(R, CubeCorner(12.1, n)).centroid

    ref = integrate(centroid, LED, "N-BK7", 12)
    err = [np.abs(integrate(centroid, LED, "N-BK7", k) - ref).max() for k in range(1, 5)]
    h = 1.0  # nm; the finite difference's own error h^2 c''''/12 is far below 1 %

    def c_of(lam):
        return centroid(lam, glass_indices("N-BK7", [lam])[0])

    second = (c_of(632.8 + h) - 2 * c_of(632.8) + c_of(632.8 - h)) / h**2
    assert err[0] == pytest.approx(hermite_error_bound(LED.sigma_nm, 1, np.abs(second).max()),
                                   rel=0.02)
    for a, b in zip(err, err[1:], strict=False):
        assert 1e-5 * a < b < 1e-2 * a
    assert err[2] < 1e-9  # mm: three nodes are exact to 1e-6 um


def test_stated_error_is_the_true_error():
    """The stated error (next rule minus this one) matches the true error of the centroid's
    spectral mean to 1 % for N = 1, 2, 3 (the next rule is hundreds of times better)."""
    R = rotation_matrix(*np.deg2rad([10.0, 30.0, 0.0]))

    def centroid(lam, n):
        return returned_polygon(R, CubeCorner(12.1, n)).centroid

    ref = integrate(centroid, LED, "N-BK7", 12)
    for k in (1, 2, 3):
        value, stated = integrate_with_error(centroid, LED, "N-BK7", k)
        true = np.abs(value - ref).max()
        assert stated == pytest.approx(true, rel=0.01)
    assert integrate_with_error(centroid, Spectrum("laser", 632.8), "N-BK7")[1] == 0.0
