"""Jones vectors and matrices of the source states and the return-path elements (image axes).

Components along the image axes +x, +y (docs/conventions.md); angles in radians, measured in
the image plane from +x toward +y. The same lab components describe the beam going out (along
-z) and coming back (along +z), so a wave plate has the same matrix in both passes. Time
dependence ``exp(-i omega t)``: a phase delay is a factor ``exp(+i phi)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Coherency matrix of unpolarised light of unit irradiance.
UNPOLARIZED: NDArray[np.complex128] = 0.5 * np.eye(2, dtype=complex)


def linear_state(angle: float) -> NDArray[np.complex128]:
    """Unit Jones vector of light polarised along ``angle`` (``0``: along +x)."""
    return np.array([np.cos(angle), np.sin(angle)], dtype=complex)


def circular_state() -> NDArray[np.complex128]:
    """Unit Jones vector ``(1, i) / sqrt(2)``: the field turns from +x toward +y in time.

    With ``exp(-i omega t)`` the real field is ``(cos wt, sin wt) / sqrt 2``.
    """
    return np.array([1.0, 1.0j]) / np.sqrt(2.0)


def coherency(state: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """Coherency matrix ``E E^H`` of a pure state (its trace is the irradiance)."""
    e = np.asarray(state, complex)
    return np.outer(e, e.conj())


def rotation(angle: float) -> NDArray[np.float64]:
    """Rotation of the field by ``angle`` from +x toward +y."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def polarizer(angle: float) -> NDArray[np.complex128]:
    """Ideal linear polariser passing the field along ``angle``."""
    u = linear_state(angle)
    return np.outer(u, u)


def retarder(retardance: float, fast_axis: float) -> NDArray[np.complex128]:
    """Linear retarder: the field along ``fast_axis + pi/2`` is delayed by ``retardance``."""
    r = rotation(fast_axis)
    return r @ np.diag([1.0, np.exp(1j * retardance)]) @ r.T


def quarter_wave(fast_axis: float) -> NDArray[np.complex128]:
    """Quarter-wave plate with its fast axis at ``fast_axis``."""
    return retarder(0.5 * np.pi, fast_axis)
