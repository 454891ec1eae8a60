"""Edge spread function: against independent physics (Struve LSF, Airy PSF, Si) and its tail."""

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import j1, sici, struve

from solver.optics import EdgeSpread, OpticalSystem, OpticsError, esf_exact, lsf_exact

INC = OpticalSystem()
COH = OpticalSystem(illumination="coherent")
KNA = INC.wavenumber * INC.na          # v = k NA x


@pytest.fixture(scope="module")
def esf_inc():
    return EdgeSpread(INC)


@pytest.fixture(scope="module")
def esf_coh():
    return EdgeSpread(COH)


def _struve_esf(x):
    """ESF = 1/2 + int_0^v H1(2t) / (pi t^2) dt: the Struve-function LSF of a circular pupil."""
    v = KNA * x
    val, _ = quad(lambda t: struve(1, 2 * t) / (math.pi * t * t), 0.0, abs(v), limit=400,
                  epsabs=1e-13, epsrel=1e-13)
    return 0.5 + math.copysign(val, v)


def test_incoherent_focus_esf_matches_the_struve_line_spread_function(esf_inc):
    xs = np.array([-0.05, -0.012, 0.0, 0.003, 0.01, 0.02, 0.04, 0.1, 0.3])
    ref = np.array([_struve_esf(x) for x in xs])
    # Direct quadrature: Gauss-Legendre on a smooth integrand, error ~1e-13; 1e-10 leaves
    # room for quad's own error. The table adds its spline error, ~step^4 ESF''''/384 = 4e-8.
    np.testing.assert_allclose(esf_exact(xs, INC), ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(esf_inc.value(xs), ref, rtol=0, atol=1e-7)


def test_incoherent_lsf_is_the_airy_psf_integrated_along_the_edge():
    # LSF(x) = 2 int_0^inf PSF(x, y) dy with the unit-energy Airy PSF
    # (k NA)^2 / (4 pi) (2 J1(v) / v)^2: composite Gauss-Legendre (8000 panels of 8 nodes,
    # ~30 per Airy ring) up to Y = 20 mm, plus the ring-averaged tail 1 / (2 pi^2 k NA Y^2)
    # (~1.5e-6 of LSF(0); its neglected oscillation is ~1/(k NA Y) smaller). Tolerance 1e-6.
    big_y = 20.0
    t, w = np.polynomial.legendre.leggauss(8)
    edges = np.linspace(0.0, big_y, 8001)
    half = 0.5 * np.diff(edges)
    y = ((edges[:-1] + edges[1:]) / 2)[:, None] + half[:, None] * t[None, :]
    wy = half[:, None] * w[None, :]
    for x in (0.004, 0.02, 0.05):
        v = KNA * np.hypot(x, y)
        psf = (KNA**2 / (4 * math.pi)) * (2 * j1(v) / v) ** 2
        ref = 2 * ((psf * wy).sum() + 1 / (2 * math.pi**2 * KNA * big_y**2))
        assert lsf_exact(np.array([x]), INC)[0] == pytest.approx(ref, rel=1e-6)


def test_gaussian_sigma_has_the_edge_slope_of_the_esf(esf_inc, esf_coh):
    for sysm, tab in ((INC, esf_inc), (COH, esf_coh)):
        slope = 1 / (sysm.gaussian_sigma_mm * math.sqrt(2 * math.pi))
        assert lsf_exact(np.array([0.0]), sysm)[0] == pytest.approx(slope, rel=1e-10)
        assert tab.derivative(np.array([0.0]))[0] == pytest.approx(slope, rel=1e-8)


@pytest.mark.parametrize("z", [0.0, 3.0])
def test_coherent_edge_is_a_quarter_and_matches_si(esf_coh, z):
    tab = esf_coh if z == 0 else EdgeSpread(COH, z=z)
    # E(0) = 1/2 for any symmetric transfer: I = 1/4 at the geometric edge.
    assert tab.value(np.array([0.0]))[0] == pytest.approx(0.25, abs=1e-12)
    assert esf_exact(np.array([0.0]), COH, z)[0] == pytest.approx(0.25, abs=1e-12)
    if z:
        return
    # In focus: first maximum where Si' = sin(t)/t = 0, t = pi: x = lambda / (2 NA), value
    # (1/2 + Si(pi)/pi)^2 = 1.18699. Found on the spline; the tolerances are its errors.
    x_peak = brentq(lambda x: tab.derivative(np.array([x]))[0], 0.2 * 0.0363, 1.5 * 0.0363,
                    xtol=1e-14)
    assert x_peak == pytest.approx(COH.wavelength_mm / (2 * COH.na), rel=1e-6)
    si_pi = sici(math.pi)[0]
    assert tab.value(np.array([x_peak]))[0] == pytest.approx((0.5 + si_pi / math.pi) ** 2,
                                                             abs=1e-8)
    # The quadrature path (a 1e-12 mm defocus) against the closed Si form.
    xs = np.linspace(-0.3, 0.3, 41)
    np.testing.assert_allclose(esf_exact(xs, COH, 1e-12), esf_exact(xs, COH), atol=1e-11)


def test_incoherent_tail_constant_and_the_number_at_0_7_mm(esf_inc):
    # 1 - ESF ~ C / x with C = lambda / (pi^3 NA), relative correction of order u^(-3/2),
    # u = 4 pi NA x / lambda (from the (1 - v)^(3/2) end of the MTF; its coefficient is
    # ~1.3, bound 2). At 0.7 mm: 0.334 %, not the ~1 % of lambda / (pi^2 NA x).
    c = esf_inc.tail_constant
    assert c == pytest.approx(INC.wavelength_mm / (math.pi**3 * INC.na), rel=1e-15)
    x = np.linspace(0.2, 5.0, 97)
    u = 4 * math.pi * INC.na * x / INC.wavelength_mm
    ratio = (1 - esf_exact(x, INC)) * x / c
    assert (np.abs(ratio - 1) < 2 * u**-1.5).all()
    deficit = 1 - esf_inc.value(np.array([0.7]))[0]
    assert 0.0033 < deficit < 0.0034
    assert deficit == pytest.approx(c / 0.7, rel=2 * (4 * math.pi * INC.na * 0.7
                                                     / INC.wavelength_mm) ** -1.5)
    # Defocus leaves the leading term (set by the OTF slope at zero frequency) alone; the
    # correction grows with the edge phase phi (heuristic bound 2 (1 + phi) u^(-3/2)).
    z = 5.0
    phi = z * INC.edge_phase_per_mm
    far = x > 1.0
    ratio_z = (1 - esf_exact(x[far], INC, z)) * x[far] / c
    assert (np.abs(ratio_z - 1) < 2 * (1 + phi) * u[far] ** -1.5).all()


@pytest.mark.parametrize("system,z", [(INC, 0.0), (INC, 4.0), (COH, 0.0), (COH, 4.0)])
def test_table_matches_direct_quadrature_inside_and_in_the_tail(system, z):
    tab = EdgeSpread(system, z=z)
    rng = np.random.default_rng(np.random.SeedSequence(11))
    x = np.concatenate([rng.uniform(-0.4, 0.4, 200), [-tab.x_max, tab.x_max]])
    # Spline error ~4e-8 (see the Struve test); 2e-7 covers the coherent ESF's larger
    # fourth derivative (the intensity of a field band-limited to NA / lambda).
    np.testing.assert_allclose(tab.value(x), esf_exact(x, system, z), rtol=0, atol=2e-7)
    # Derivative: Hermite interpolation error ~step^3 max|ESF''''| / 72, relative 1e-5.
    lsf_peak = abs(lsf_exact(np.array([0.0]), system, z)[0])
    np.testing.assert_allclose(tab.derivative(x), lsf_exact(x, system, z), rtol=0,
                               atol=1e-5 * lsf_peak)
    # Tail: leading asymptote (coherent: to second order) within 1e-7 beyond the table.
    xt = np.array([1.02, 1.3, 2.0]) * tab.x_max
    xt = np.concatenate([xt, -xt])
    np.testing.assert_allclose(tab.value(xt), esf_exact(xt, system, z), rtol=0, atol=1e-7)


@pytest.mark.parametrize("fill", [1.0, 0.5])
def test_pixel_integrated_esf_is_the_box_mean(esf_inc, fill):
    pitch = 0.02
    a = pitch * math.sqrt(fill)
    x = np.array([-0.05, -0.011, 0.0, 0.004, 0.03])
    ref = [quad(lambda t: esf_exact(np.array([t]), INC)[0], xi - a / 2, xi + a / 2,
                epsabs=1e-13)[0] / a for xi in x]
    # The box mean of the spline cannot err more than the spline (< 1e-7, Struve test).
    np.testing.assert_allclose(esf_inc.pixel(x, pitch, fill), ref, rtol=0, atol=1e-7)
    # A box reaching past the table uses the tail; continuity across x_max to 1e-7.
    edge = esf_inc.x_max
    inside, outside = esf_inc.pixel(np.array([edge - a / 2 - 1e-9, edge - a / 2 + 1e-9]),
                                    pitch, fill)
    assert outside == pytest.approx(inside, abs=1e-7)
    # Its x-derivative (for Gauss-Newton edge fits) against a central difference of the
    # antiderivative form: step 1e-6 mm, truncation ~h^2 ESF''' ~ 1e-8, round-off ~1e-10.
    h = 1e-6
    num = (esf_inc.pixel(x + h, pitch, fill) - esf_inc.pixel(x - h, pitch, fill)) / (2 * h)
    np.testing.assert_allclose(esf_inc.pixel_derivative(x, pitch, fill), num, rtol=0,
                               atol=1e-6)


def test_bad_table_and_pixel_arguments(esf_inc):
    with pytest.raises(OpticsError):
        EdgeSpread(INC, step=0.0)
    with pytest.raises(OpticsError):
        esf_inc.pixel(np.zeros(3), 0.02, fill_factor=0.0)
    with pytest.raises(OpticsError):
        esf_inc.pixel(np.zeros(3), -1.0)
