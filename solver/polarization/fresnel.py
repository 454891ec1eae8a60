"""Complex Fresnel amplitude coefficients of a smooth interface (docs/polarization.md).

Time dependence ``exp(-i omega t)``, so a wave ``exp(i (k . r - omega t))`` and an absorbing
medium has index ``n + i k`` with ``k > 0`` (the convention of ``cornersim/render/coatings.py``).
The s and p basis vectors are ``s`` (normal to the plane of incidence, shared by all three waves)
and ``p = d x s`` for each wave of direction ``d`` (so ``(s, p, d)`` is right-handed). In that
basis the coefficients are

    rs = (q1 - q2) / (q1 + q2),                    ts = 2 q1 / (q1 + q2),
    rp = (n2^2 q1 - n1^2 q2) / (n2^2 q1 + n1^2 q2), tp = 2 n1 n2 q1 / (n2^2 q1 + n1^2 q2),

with ``q1 = n1 cos(i)`` and ``q2 = n2 cos(t) = sqrt(n2^2 - n1^2 sin^2 i)`` (the root with
``Im q2 >= 0``: the transmitted wave decays; beyond the critical angle it is evanescent). At
normal incidence ``rp = -rs`` (the p basis vectors of incident and reflected wave point opposite
ways). ``tests/test_polarization_fresnel.py`` checks these against Maxwell's boundary
conditions directly.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray


class Amplitudes(NamedTuple):
    """s and p amplitude coefficients of one interface (complex arrays)."""

    rs: NDArray[np.complex128]
    rp: NDArray[np.complex128]
    ts: NDArray[np.complex128]
    tp: NDArray[np.complex128]
    q1: NDArray[np.complex128]
    q2: NDArray[np.complex128]


def normal_wavenumber(cos_i: ArrayLike, n1: complex, n2: complex) -> NDArray[np.complex128]:
    """``q2 = n2 cos(t) = sqrt(n2^2 - n1^2 sin^2 i)``, the root that decays into medium 2.

    Parameters
    ----------
    cos_i : array_like
        Cosine of the angle of incidence, in [0, 1].
    n1, n2 : complex
        Indices of the incident and the other medium (``Im >= 0``).
    """
    c = np.asarray(cos_i, float)
    arg = np.complex128(n2) ** 2 - np.complex128(n1) ** 2 * (1.0 - c * c) + 0.0j
    q2 = np.sqrt(arg)
    # A negative real argument carrying a signed zero imaginary part could give -i|q|.
    return np.where(q2.imag < 0.0, -q2, q2)


def amplitudes(cos_i: ArrayLike, n1: complex, n2: complex) -> Amplitudes:
    """Fresnel amplitude coefficients for light in medium ``n1`` meeting medium ``n2``.

    Parameters
    ----------
    cos_i : array_like
        Cosine of the angle of incidence, in [0, 1].
    n1 : complex
        Index of the medium the light comes from (real for the glass or air here).
    n2 : complex
        Index of the other medium: real (dielectric; total internal reflection where
        ``n1 sin i > n2``) or ``n + i k`` (metal).

    Returns
    -------
    Amplitudes
        ``rs, rp, ts, tp`` in the basis of the module docstring, and ``q1, q2``.
    """
    n1c, n2c = np.complex128(n1), np.complex128(n2)
    q1 = n1c * np.asarray(cos_i, float)
    q2 = normal_wavenumber(cos_i, n1c, n2c)
    ds = q1 + q2
    dp = n2c * n2c * q1 + n1c * n1c * q2
    return Amplitudes((q1 - q2) / ds, (n2c * n2c * q1 - n1c * n1c * q2) / dp, 2.0 * q1 / ds,
                      2.0 * n1c * n2c * q1 / dp, q1, q2)



def unpolarised_reflectance(cos_i: ArrayLike, n1: float, n2: float) -> NDArray[np.float64]:
    """Unpolarised power reflectance ``(|r_s|^2 + |r_p|^2) / 2`` of :func:`amplitudes`
    (1 at total reflection).

    Parameters
    ----------
    cos_i : array_like
        Cosine of the angle of incidence, in [0, 1].
    n1, n2 : float
        Index of the medium the light comes from and of the other one.
    """
    c = np.asarray(cos_i, float)
    amp = amplitudes(c, n1, n2)
    r = 0.5 * (np.abs(amp.rs) ** 2 + np.abs(amp.rp) ** 2)
    return np.where(n1 * n1 * (1.0 - c * c) >= n2 * n2, 1.0, r)


def power_transmittance(amp: Amplitudes) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Power transmittances ``(Ts, Tp) = q2 / q1 (|ts|^2, |tp|^2)`` of a dielectric interface.

    ``t`` are ratios of electric-field amplitudes, and the flux of a wave through the interface
    is ``Re(n cos) |E|^2`` for both polarisations when the indices are real (the only case this
    package needs: transmission through the entrance face).
    """
    ratio = np.real(amp.q2) / np.real(amp.q1)
    return ratio * np.abs(amp.ts) ** 2, ratio * np.abs(amp.tp) ** 2


def tir_retardance(cos_i: ArrayLike, n_rel: float) -> NDArray[np.float64]:
    """Textbook phase difference ``|delta_p - delta_s|`` of total internal reflection, radians.

    ``tan(Delta / 2) = cos(i) sqrt(sin^2 i - n_rel^2) / sin^2 i`` (Born & Wolf, Principles of
    Optics, section 1.5.4), ``n_rel = n2 / n1 < 1``; defined beyond the critical angle.
    """
    c = np.asarray(cos_i, float)
    s2 = 1.0 - c * c
    return 2.0 * np.arctan(c * np.sqrt(np.maximum(s2 - n_rel * n_rel, 0.0)) / s2)
