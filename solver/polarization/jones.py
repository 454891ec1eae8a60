"""Jones matrices of the six trips through a cube corner (polarisation ray tracing, numpy).

An independent reference: it needs only the pose, the face normals and the Fresnel coefficients
(:mod:`solver.polarization.fresnel`), not the renderer. Each interface is a 3 x 3 polarisation
ray-tracing matrix acting on the electric-field vector in world coordinates,

    P = a_s s s^T + a_p p_out p_in^T + d_out d_in^T,

with ``s`` normal to the plane of incidence, ``p = d x s`` for the incoming and outgoing
direction ``d``, and ``a`` the Fresnel amplitude coefficient (r for the back faces, t for the
entrance face, in and out). The trip's matrix is the product in the order the light meets the
interfaces. The beam arrives along -z and leaves along +z, so its field lies in the world xy
plane both ways, and the Jones matrix in the image axes (+x, +y of docs/conventions.md) is the
xy block of the product. A trip is named by the order ``(a, b, c)`` in which it meets the back
faces (face k has normal e_k, as in :mod:`solver.cube_corner`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import edge_directions
from solver.errors import SolverError
from solver.polarization.fresnel import Amplitudes, amplitudes
from solver.raytrace import _refract

#: The six face orders (trips) of a cube corner, in a fixed order.
TRIPS: tuple[tuple[int, int, int], ...] = tuple(itertools.permutations(range(3)))

#: Entrance-face models: Fresnel transmission, an ideal AR coating (power transmittance 1 for
#: s and p both ways, no phase), or no entrance face at all (a hollow cube corner in air).
ENTRANCES = ("fresnel", "ar", "none")


@dataclass(frozen=True)
class Interface:
    """One interface of a trip: its polarisation ray-tracing matrix and geometry.

    Attributes
    ----------
    P : ndarray, shape (3, 3), complex
    d_in, d_out : ndarray, shape (3,)
        Unit directions before and after, world frame.
    cos_i : float
        Cosine of the angle of incidence.
    amp : Amplitudes
        The Fresnel coefficients used.
    """

    P: NDArray[np.complex128]
    d_in: NDArray[np.float64]
    d_out: NDArray[np.float64]
    cos_i: float
    amp: Amplitudes


def _s_vector(d: NDArray[np.float64], normal: NDArray[np.float64]) -> NDArray[np.float64]:
    s = np.cross(d, normal)
    norm = np.linalg.norm(s)
    if norm < 1e-12:  # normal incidence: s = p there, any direction normal to d will do
        s = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
        norm = np.linalg.norm(s)
    return s / norm


def _matrix(d_in, d_out, s, a_s, a_p) -> NDArray[np.complex128]:
    p_in, p_out = np.cross(d_in, s), np.cross(d_out, s)
    return a_s * np.outer(s, s) + a_p * np.outer(p_out, p_in) + np.outer(d_out, d_in)


def reflect(d: NDArray[np.float64], normal: NDArray[np.float64], n1: complex,
            n2: complex) -> Interface:
    """Reflection of direction ``d`` at a plane of unit ``normal`` (either sign), ``n1 -> n2``."""
    cos_i = abs(float(d @ normal))
    d_out = d - 2.0 * (d @ normal) * normal
    amp = amplitudes(cos_i, n1, n2)
    P = _matrix(d, d_out, _s_vector(d, normal), amp.rs, amp.rp)
    return Interface(P, d, d_out, cos_i, amp)


def transmit(d: NDArray[np.float64], normal: NDArray[np.float64], n1: float, n2: float,
             ideal_ar: bool = False) -> Interface:
    """Refraction of ``d`` through a plane whose unit ``normal`` faces the ray, ``n1 -> n2``.

    With ``ideal_ar`` the amplitudes are ``sqrt(q1 / q2)`` for s and p: power transmittance 1
    and no phase (an ideal anti-reflection coating).
    """
    cos_i = float(-(d @ normal))
    d_out, tir = _refract(d[None, :], normal, n1 / n2)
    if tir[0]:
        raise SolverError("the ray is totally reflected at the entrance face")
    d_out = d_out[0]
    amp = amplitudes(cos_i, n1, n2)
    a_s, a_p = amp.ts, amp.tp
    if ideal_ar:
        a_s = a_p = np.sqrt(np.real(amp.q1) / np.real(amp.q2)) + 0.0j
    P = _matrix(d, d_out, _s_vector(d, normal), a_s, a_p)
    return Interface(P, d, d_out, cos_i, amp)


def trip_interfaces(R: ArrayLike, order: tuple[int, int, int], n: float,
                    back_index: complex | None = None,
                    entrance: str = "fresnel") -> list[Interface]:
    """The interfaces of one trip, in the order the light meets them.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    order : tuple of int
        The back faces in the order the light meets them (a permutation of 0, 1, 2).
    n : float
        Index of the glass (1 for a hollow cube corner).
    back_index : complex, optional
        Index of what lies behind the back faces: ``None`` or 1 for air (total internal
        reflection where the angle allows), ``n + i k`` for a metal coating.
    entrance : {"fresnel", "ar", "none"}
        The entrance face's model (:data:`ENTRANCES`); ``"none"`` needs ``n == 1``.

    Returns
    -------
    list of Interface
        Entrance (unless ``"none"``), the three back faces, exit.
    """
    if entrance not in ENTRANCES:
        raise SolverError(f"entrance must be one of {', '.join(ENTRANCES)}, got {entrance!r}")
    if sorted(order) != [0, 1, 2]:
        raise SolverError(f"a trip is a permutation of the faces 0, 1, 2, got {order}")
    if entrance == "none" and n != 1.0:
        raise SolverError("a cube corner with no entrance face (hollow) has n = 1")
    R = np.asarray(R, float)
    normal = R[:, 2]
    edges = edge_directions() @ R.T
    back = 1.0 + 0.0j if back_index is None else complex(back_index)
    d = np.array([0.0, 0.0, -1.0])
    out: list[Interface] = []
    if entrance != "none":
        out.append(transmit(d, normal, 1.0, n, entrance == "ar"))
        d = out[-1].d_out
    for k in order:
        if d @ edges[k] >= 0.0:
            raise SolverError(f"the trip {order} cannot reach face {k} at this pose")
        out.append(reflect(d, edges[k], n, back))
        d = out[-1].d_out
    if entrance != "none":
        out.append(transmit(d, -normal, n, 1.0, entrance == "ar"))
    return out


def trip_matrix(R: ArrayLike, order: tuple[int, int, int], n: float,
                back_index: complex | None = None, entrance: str = "fresnel"
                ) -> NDArray[np.complex128]:
    """Jones matrix (2 x 2, image axes x, y) of one trip; arguments as :func:`trip_interfaces`.

    ``E_out = J E_in`` for the field of the beam arriving along -z and returning along +z.
    """
    P = np.eye(3, dtype=complex)
    for face in trip_interfaces(R, order, n, back_index, entrance):
        P = face.P @ P
    leak = np.abs(P[2, :2]).max()
    if leak > 1e-9:  # the light does not return along +z: not a retro-reflecting trip
        raise SolverError(f"the trip {order} does not return the beam along +z ({leak:.1e})")
    return P[:2, :2]


def trip_matrices(R: ArrayLike, n: float, back_index: complex | None = None,
                  entrance: str = "fresnel") -> dict[tuple[int, int, int], NDArray]:
    """Jones matrices of all six trips, keyed by face order (:data:`TRIPS`)."""
    return {order: trip_matrix(R, order, n, back_index, entrance) for order in TRIPS}


def retarder_decomposition(J: ArrayLike) -> tuple[float, float, float]:
    """Write a unitary (up to a scalar) Jones matrix as a rotation times a linear retarder.

    Every lossless system is ``J = c Rot(alpha) L(delta, psi)`` (Player, "Polarization
    properties of a cube-corner reflector"), ``Rot`` a rotation of the field by ``alpha`` from
    +x toward +y, ``L = retarder(delta, psi)`` of :mod:`solver.polarization.elements` (the
    field along ``psi + pi/2`` delayed by ``delta`` against the field along ``psi``).
    With ``U = J / sqrt(det J)``, ``Re U = cos(delta / 2) Rot(alpha)`` and
    ``Im U = sin(delta / 2) Rot(alpha) S`` (S a reflection matrix), so
    ``cos^2(delta / 2) = det Re U``.

    Returns
    -------
    delta, alpha, psi : float
        Retardance in [0, pi], rotation and fast axis, radians (``alpha`` modulo pi:
        ``U`` and ``-U`` are the same system; ``psi`` in [0, pi)).
    """
    J = np.asarray(J, complex)
    U = J / np.sqrt(np.linalg.det(J))
    re, im = U.real, U.imag
    c = float(np.sqrt(max(np.linalg.det(re), 0.0)))
    delta = 2.0 * float(np.arccos(min(c, 1.0)))
    alpha = float(np.arctan2(re[1, 0], re[0, 0]))
    rot = np.array([[np.cos(alpha), -np.sin(alpha)], [np.sin(alpha), np.cos(alpha)]])
    S = rot.T @ im  # sin(delta/2) [[cos 2b, sin 2b], [sin 2b, -cos 2b]]: b is advanced
    psi = 0.5 * float(np.arctan2(S[0, 1], S[0, 0])) + 0.5 * np.pi
    return delta, alpha, float(np.remainder(psi, np.pi))
