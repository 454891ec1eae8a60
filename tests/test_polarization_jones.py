"""The six trips' Jones matrices against known physics of the cube corner."""

import numpy as np
import pytest
from scipy.optimize import brentq

from solver.conventions import rotation_matrix
from solver.cube_corner import EDGE_AZIMUTHS
from solver.polarization.elements import retarder
from solver.polarization.fresnel import tir_retardance
from solver.polarization.jones import (
    TRIPS,
    retarder_decomposition,
    trip_interfaces,
    trip_matrices,
    trip_matrix,
)

N = 1.51
#: Poses (phi, theta, gamma in degrees) at which all three back faces reflect totally (n 1.51).
TIR_POSES = [(0.0, 0.0, 0.0), (10.0, 20.0, 0.0), (95.0, 30.0, 7.0), (200.0, 12.0, -40.0)]
#: Perfect conductor: rs = -1 + O(1/|m|), so 1e9 i is exact to ~1e-9.
PERFECT = 1e9j


def _R(pose):
    return rotation_matrix(*np.deg2rad(pose))


def _tir_everywhere(R):
    return all(abs(abs(f.amp.rs) - 1.0) < 1e-14
               for f in trip_interfaces(R, TRIPS[0], N, None, "ar")[1:-1])


@pytest.mark.parametrize("pose", TIR_POSES)
def test_lossless_trip_is_unitary(pose):
    """TIR and an ideal AR face lose nothing: J J^H = I (rounding only)."""
    R = _R(pose)
    assert _tir_everywhere(R)
    for J in trip_matrices(R, N, None, "ar").values():
        assert np.allclose(J @ J.conj().T, np.eye(2), atol=1e-13)


def test_normal_incidence_fresnel_faces_scale_by_T_squared():
    """At theta = 0 the entrance face is isotropic: J J^H = T^2 I, T = 4n / (1 + n)^2."""
    T = 4 * N / (1 + N) ** 2
    for J in trip_matrices(np.eye(3), N, None, "fresnel").values():
        assert np.allclose(J @ J.conj().T, T**2 * np.eye(2), atol=1e-13)


@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (30.0, 25.0, 10.0), (250.0, 50.0, -20.0)])
def test_perfect_mirrors_preserve_polarization(pose):
    """Three perfect mirrors invert the field's direction twice over: J = I in the lab axes,
    hollow (no entrance face) or solid behind an ideal AR face."""
    R = _R(pose)
    for J in trip_matrices(R, 1.0, PERFECT, "none").values():
        assert np.allclose(J, np.eye(2), atol=1e-8)
    for J in trip_matrices(R, N, PERFECT, "ar").values():
        assert np.allclose(J, np.eye(2), atol=1e-8)


@pytest.mark.parametrize(("back", "entrance"), [(None, "fresnel"), (0.1352 + 3.9858j, "fresnel"),
                                                (1.3729 + 7.6177j, "ar")])
def test_reversed_trip_is_the_transpose(back, entrance):
    """Reciprocity: the trip (c, b, a) runs the light backwards through (a, b, c), with the same
    beam directions in and out, so its matrix is the transpose in the lab axes (exact)."""
    for pose in TIR_POSES[1:]:
        Js = trip_matrices(_R(pose), N, back, entrance)
        for trip, J in Js.items():
            assert np.allclose(Js[trip[::-1]], J.T, atol=1e-13)


def test_normal_incidence_is_three_linear_retarders():
    """At theta = 0 each reflection is a perfect mirror times a linear retarder of retardance
    pi - Delta (Delta the TIR phase at cos i = 1/sqrt 3) whose axis, mapped back to the input,
    is normal to the face's edge azimuth; the mirrors together are the identity, so
    J(a, b, c) = L_c L_b L_a up to a phase (docs/polarization.md)."""
    for n in (1.3, 1.51, 1.7786):
        rho = np.pi - tir_retardance(1 / np.sqrt(3), 1 / n)
        for trip, J in trip_matrices(np.eye(3), n, None, "ar").items():
            M = np.eye(2, dtype=complex)
            for k in trip:
                M = retarder(rho, EDGE_AZIMUTHS[k] + np.pi / 2) @ M
            c = np.trace(M.conj().T @ J) / 2
            assert abs(abs(c) - 1) < 1e-12
            assert np.allclose(J, c * M, atol=1e-12)


def test_normal_incidence_retardance_formula():
    """Player's single-linear-retarder form: with the axes of the three retarders 60 degrees
    apart, the product has sin(delta / 2) = cos^3(Delta / 2) (derived in docs/polarization.md),
    the same for all six trips."""
    for n in (1.25, 1.4, 1.51, 1.7, 2.0, 3.0):
        Delta = tir_retardance(1 / np.sqrt(3), 1 / n)
        expected = 2 * np.arcsin(np.cos(Delta / 2) ** 3)
        for J in trip_matrices(np.eye(3), n, None, "fresnel").values():
            assert retarder_decomposition(J)[0] == pytest.approx(expected, abs=1e-12)


def test_index_of_the_quarter_wave_corner():
    """sin(delta/2) = cos^3(Delta/2) = 1/sqrt 2 gives n^2 = 3 / (6 - 4 * 2^(1/3)), n = 1.767476.
    (Player's abstract prints 1.76476, where delta is 90.10 deg; the issue's "~1.765".)"""
    def delta_minus_90(n):
        return retarder_decomposition(trip_matrix(np.eye(3), TRIPS[0], n, None, "ar"))[0] - (
            np.pi / 2)

    root = brentq(delta_minus_90, 1.6, 1.9, xtol=1e-13)
    assert root == pytest.approx(np.sqrt(3 / (6 - 4 * 2 ** (1 / 3))), abs=1e-10)
    assert root == pytest.approx(1.767476, abs=1e-6)


@pytest.mark.parametrize("pose", TIR_POSES[1:])
def test_rotation_times_linear_retarder_rebuilds_the_trip(pose):
    """Every lossless trip is a rotation times a linear retarder (Player)."""
    for J in trip_matrices(_R(pose), N, None, "ar").values():
        delta, alpha, psi = retarder_decomposition(J)
        rot = np.array([[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]])
        M = rot @ retarder(delta, psi)
        c = np.trace(M.conj().T @ J) / 2
        assert abs(abs(c) - 1) < 1e-12 and np.allclose(J, c * M, atol=1e-12)


def test_a_metal_corner_loses_light_and_is_not_unitary():
    """Silver at 632.8 nm: every singular value below 1, above R_min^3 of a single face."""
    m = 0.1352 + 3.9858j
    for J in trip_matrices(_R((10.0, 20.0, 0.0)), N, m, "ar").values():
        sv = np.linalg.svd(J, compute_uv=False)
        assert np.all(sv < 1) and np.all(sv > 0.9**1.5)
        assert not np.allclose(J @ J.conj().T, np.eye(2), atol=1e-3)


@pytest.mark.parametrize("metal", [0.1352 + 3.9858j, 1.3729 + 7.6177j])
def test_normal_incidence_metal_corner_is_three_diattenuating_retarders(metal):
    """The same factorisation with a metal: each face is a perfect mirror times
    diag(-rs, rp) in its (s, p) axes, so J = D_c D_b D_a exactly at theta = 0 (AR face)."""
    from solver.polarization.elements import rotation
    from solver.polarization.fresnel import amplitudes

    a = amplitudes(1 / np.sqrt(3), N, metal)
    for trip, J in trip_matrices(np.eye(3), N, metal, "ar").items():
        M = np.eye(2, dtype=complex)
        for k in trip:
            r = rotation(EDGE_AZIMUTHS[k] + np.pi / 2)
            M = r @ np.diag([-a.rs, a.rp]) @ r.T @ M
        assert np.allclose(J, M, atol=1e-13)
