"""Transfer functions of the circular stop: analytic, quadrature slice and FFT autocorrelation."""

import math

import numpy as np
import pytest

from solver.errors import SolverError
from solver.optics import (
    OpticalSystem,
    OpticsError,
    coherent_atf,
    defocus_phase,
    otf_autocorrelation_fft,
    otf_grid,
    otf_incoherent_focus,
    otf_slice,
)

SYS = OpticalSystem()


def test_system_defaults_and_derived_quantities():
    assert SYS.na == pytest.approx(math.sin(math.radians(0.5)), rel=1e-15)
    lam = 632.8e-6
    assert SYS.cutoff == pytest.approx(2 * SYS.na / lam, rel=1e-14)
    assert OpticalSystem(illumination="coherent").cutoff == pytest.approx(SYS.na / lam)
    assert SYS.depth_of_focus_mm == pytest.approx(lam / (2 * SYS.na**2), rel=1e-14)
    # A point half a slice off its slice centre carries exactly slice_phase_rad at the edge.
    assert SYS.edge_phase_per_mm * SYS.depth_step_mm / 2 == pytest.approx(SYS.slice_phase_rad)


@pytest.mark.parametrize("kwargs", [
    {"na": 0.0}, {"na": 1.0}, {"na": True}, {"na": "0.01"},
    {"wavelength_nm": -1.0}, {"wavelength_nm": float("nan")},
    {"illumination": "laser"}, {"slice_phase_rad": 0.0}, {"slice_phase_rad": 2.0},
])
def test_bad_parameters_give_one_line_errors(kwargs):
    with pytest.raises(OpticsError) as err:
        OpticalSystem(**kwargs)
    assert isinstance(err.value, SolverError) and "\n" not in str(err.value)


def test_quadrature_slice_reproduces_the_analytic_in_focus_otf():
    f = np.linspace(0.0, 1.1 * SYS.cutoff, 301)
    # A defocus of 1e-12 mm (phase 4e-13 rad) runs the quadrature path: Gauss-Legendre on a
    # smooth integrand is exact to round-off, so 1e-12.
    np.testing.assert_allclose(otf_slice(f, SYS, 1e-12), otf_incoherent_focus(f, SYS),
                               rtol=0, atol=1e-12)
    assert otf_incoherent_focus(0.0, SYS) == 1.0
    assert otf_incoherent_focus(SYS.cutoff, SYS) == 0.0


@pytest.mark.parametrize("z", [0.0, 2.0, 12.0])
def test_fft_autocorrelation_agrees_with_the_slice_and_is_real(z):
    # The sampled disc's staircase edge leaves an error of first order in 1/R (a coverage
    # error of at most 1/32 on ~2 pi R edge samples over the pi R^2 area per overlap edge,
    # two edges): bound 0.5 / R. Doubling R must shrink the error (it is not round-off).
    errs = []
    for r in (48, 96):
        f, otf = otf_autocorrelation_fft(SYS, z, radius_samples=r)
        c = f.size // 2
        sel = slice(c - r, c + 2 * r, 3)          # every third shift over the support
        ref = otf_slice(np.hypot(f[None, sel], f[sel, None]), SYS, z)
        got = otf[sel, sel]
        # The symmetric defocused pupil has a real OTF: the imaginary part is round-off.
        assert np.abs(got.imag).max() < 1e-12
        errs.append(np.abs(got.real - ref).max())
        assert errs[-1] < 0.5 / r
    assert errs[1] < 0.75 * errs[0]


def test_otf_is_even_in_defocus_and_grid_interpolation_matches_the_slice():
    rng = np.random.default_rng(np.random.SeedSequence(7))
    fx, fy = rng.uniform(-1.05, 1.05, (2, 500)) * SYS.cutoff
    for z in (0.7, 25.0):
        ref = otf_slice(np.hypot(fx, fy), SYS, z)
        np.testing.assert_array_equal(ref, otf_slice(np.hypot(fx, fy), SYS, -z))
        # Cubic spline in w = sqrt(1 - v) on >= 513 nodes: error ~ h^4 f''''/384 < 1e-6.
        np.testing.assert_allclose(otf_grid(fx, fy, SYS, z), ref, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(otf_grid(fx, fy, SYS, 0.0),
                                  otf_incoherent_focus(np.hypot(fx, fy), SYS))


def test_large_defocus_otf_tends_to_the_geometric_blur_disc():
    # Geometric optics: a uniform blur disc of radius z NA has OTF 2 J1(b)/b, b = 2 pi f z NA.
    # The diffraction correction at s = f lambda / NA is of order s (the neglected chord
    # shift): at s <= 0.02 it stays below 0.02.
    from scipy.special import j1
    z = 300.0
    f = np.linspace(1e-3, 0.01, 20) * SYS.cutoff
    b = 2 * math.pi * f * z * SYS.na / math.sqrt(1 - SYS.na**2)
    np.testing.assert_allclose(otf_slice(f, SYS, z), 2 * j1(b) / b, rtol=0, atol=0.02)


def test_coherent_atf_is_the_phased_circ_and_paraxial_error_is_as_stated():
    sysc = OpticalSystem(illumination="coherent")
    f = np.linspace(0.0, 1.2, 121) * sysc.pupil_cutoff
    h = coherent_atf(f, sysc, 3.0)
    inside = f <= sysc.pupil_cutoff
    np.testing.assert_allclose(np.abs(h[inside]), 1.0, rtol=0, atol=1e-15)
    assert (h[~inside] == 0).all()
    np.testing.assert_array_equal(coherent_atf(f, sysc, 0.0), inside.astype(complex))
    # Exact minus paraxial = -k z rho^4 NA^4 / 8 (1 + O(rho^2 NA^2)): ratio 1 within 1e-4.
    rho = np.linspace(0.2, 1.0, 9)
    z = 40.0
    par = OpticalSystem(paraxial=True)
    diff = defocus_phase(rho, z, SYS) - defocus_phase(rho, z, par)
    expect = -SYS.wavenumber * z * rho**4 * SYS.na**4 / 8
    np.testing.assert_allclose(diff / expect, 1.0, rtol=0, atol=1e-4)


def test_defocus_sign_is_forward_angular_spectrum_propagation():
    # z > 0: the point lies farther from the lens, so its field travels +z to the focus
    # plane: the angular spectrum gains exp(i k_z z), k_z = 2 pi sqrt(1/lambda^2 - f^2);
    # the ATF is that propagator without the piston exp(i k z).
    sysc = OpticalSystem(illumination="coherent")
    f = np.linspace(0.0, 1.0, 50) * sysc.pupil_cutoff
    z = 7.0
    kz = 2 * np.pi * np.sqrt(1 / sysc.wavelength_mm**2 - f**2)
    # k z ~ 7e4 rad: the round-off of the phase difference is ~1e-11 rad.
    np.testing.assert_allclose(coherent_atf(f, sysc, z), np.exp(1j * (kz - sysc.wavenumber) * z),
                               rtol=0, atol=1e-9)
