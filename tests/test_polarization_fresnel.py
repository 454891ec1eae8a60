"""The Fresnel amplitudes against Maxwell's boundary conditions and textbook TIR formulas."""

import numpy as np
import pytest

from solver.polarization.fresnel import amplitudes, power_transmittance, tir_retardance

#: Dielectric (partial reflection both ways), total internal reflection, and metals.
CASES = [(1.0, 1.51, 0.7), (1.51, 1.0, 0.95), (1.51, 1.0, 0.5), (1.0, 1.51, 0.02),
         (1.51, 0.1352 + 3.9858j, 0.6), (1.0, 1.3729 + 7.6177j, 0.3)]


@pytest.mark.parametrize(("n1", "n2", "cos_i"), CASES)
def test_fields_meet_the_boundary_conditions(n1, n2, cos_i):
    """Tangential E and H = k x E are continuous for s and p, with the module's bases.

    The interface is z = 0, medium 1 above; the fields are built from the coefficients alone.
    Exact algebra, so 1e-12 (double rounding of O(1) numbers).
    """
    sin_i = np.sqrt(1.0 - cos_i**2)
    z = np.array([0.0, 0.0, 1.0])
    d_i = np.array([sin_i, 0.0, -cos_i])
    d_r = np.array([sin_i, 0.0, cos_i])
    a = amplitudes(cos_i, n1, n2)
    k_t = np.array([n1 * sin_i, 0.0, -a.q2])  # complex wave vector in medium 2 (units k0)
    d_t = k_t / n2
    s = np.cross(d_i, z)
    s /= np.linalg.norm(s)
    for r, t, e_i, e_r, e_t in [(a.rs, a.ts, s, s, s),
                                (a.rp, a.tp, np.cross(d_i, s), np.cross(d_r, s),
                                 np.cross(d_t, s))]:
        E1 = e_i + r * e_r
        E2 = t * e_t
        H1 = n1 * np.cross(d_i, e_i) + r * n1 * np.cross(d_r, e_r)
        H2 = t * np.cross(k_t, e_t)
        assert np.allclose(np.cross(z, E1), np.cross(z, E2), atol=1e-12)
        assert np.allclose(np.cross(z, H1), np.cross(z, H2), atol=1e-12)


def test_dielectric_energy_is_conserved():
    cos_i = np.linspace(0.05, 1.0, 40)
    for n1, n2 in [(1.0, 1.51), (1.51, 1.0), (1.0, 1.7786)]:
        a = amplitudes(cos_i, n1, n2)
        ok = np.real(a.q2) > 0  # below the critical angle
        Ts, Tp = power_transmittance(a)
        assert np.allclose((np.abs(a.rs) ** 2 + Ts)[ok], 1.0, atol=1e-13)
        assert np.allclose((np.abs(a.rp) ** 2 + Tp)[ok], 1.0, atol=1e-13)


def test_normal_incidence_and_brewster():
    n = 1.51
    a = amplitudes(1.0, 1.0, n)
    assert a.rs == pytest.approx(-(n - 1) / (n + 1), abs=1e-15)
    assert a.rp == pytest.approx((n - 1) / (n + 1), abs=1e-15)  # rp = -rs: the p bases
    brewster = np.arctan(n)
    assert abs(amplitudes(np.cos(brewster), 1.0, n).rp) < 1e-15


def test_total_internal_reflection_phase():
    """|rs| = |rp| = 1 beyond the critical angle; arg(rp/rs) = -Delta with Born & Wolf's
    tan(Delta/2) = cos i sqrt(sin^2 i - N^2) / sin^2 i, N = 1/n; Delta's maximum is at
    sin^2 i = 2 N^2 / (1 + N^2), tan(Delta_max / 2) = (1 - N^2) / (2 N)."""
    n = 1.51
    crit = np.arcsin(1.0 / n)
    angles = np.linspace(crit + 1e-6, np.pi / 2 - 1e-6, 200)
    a = amplitudes(np.cos(angles), n, 1.0)
    assert np.allclose(np.abs(a.rs), 1.0, atol=1e-14)
    assert np.allclose(np.abs(a.rp), 1.0, atol=1e-14)
    delta = -np.angle(a.rp / a.rs)
    assert np.allclose(delta, tir_retardance(np.cos(angles), 1.0 / n), atol=1e-12)
    N = 1.0 / n
    i_max = np.arcsin(np.sqrt(2 * N * N / (1 + N * N)))
    d_max = -np.angle(amplitudes(np.cos(i_max), n, 1.0).rp / amplitudes(np.cos(i_max), n,
                                                                          1.0).rs)
    assert np.tan(d_max / 2) == pytest.approx((1 - N * N) / (2 * N), rel=1e-12)
    assert delta.max() <= d_max + 1e-12
    # Fresnel's rhomb: two reflections at 54.6 degrees in n = 1.51 make a quarter wave.
    assert np.degrees(tir_retardance(np.cos(np.radians(54.6)), N)) == pytest.approx(45.0,
                                                                                   abs=0.05)


def test_metal_reflectance_matches_the_renderers_formula():
    """The project's unpolarised conductor formula (real arithmetic) is the mean of |rs|^2 and
    |rp|^2 here; two independent writings of the same Fresnel equations."""
    from cornersim.render.coatings import fresnel_conductor

    cos_i = np.linspace(0.05, 1.0, 30)
    m = (0.1352 + 3.9858j) / 1.51
    a = amplitudes(cos_i, 1.0, m)
    ours = 0.5 * (np.abs(a.rs) ** 2 + np.abs(a.rp) ** 2)
    assert np.allclose(ours, fresnel_conductor(cos_i, m.real, m.imag), atol=1e-13)
    assert np.all(np.abs(a.rs) < 1) and np.all(np.abs(a.rp) < 1)
