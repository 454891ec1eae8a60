"""The seed's pitch, yaw and roll (Bridges et al., system (1)) and the project's angles.

The seed's frame (CONVENTIONS, "The seed's pitch, yaw and roll"): ``x`` along the entrance
face's outer normal, the ``xy`` plane through ``x`` and one edge (``y`` on that edge's side),
``z`` completing a right-handed frame. In the project's body frame (docs/conventions.md) that
edge is ``e_0`` (the top vertex, azimuth 90 deg), so the seed's body axes are

    x_s = z_b,   y_s = y_b,   z_s = -x_b,

and the edges are ``(1/sqrt 2, cos beta, sin beta) / sqrt(3/2)`` in seed coordinates with
``beta = 0, 120, 240 deg`` for ``e_0, e_1, e_2``.

Before any rotation the seed's frame sits in the world so that its image (the projection along
``x``, towards the instrument) has ``y`` to the right and ``z`` up, as a picture of its
Figure 2 does: ``x_s = +z_w``, ``y_s = +x_w``, ``z_s = +y_w``. Then a line's slope
``dz/dy`` in the seed's image is its slope ``dy/dx`` in the project's image axes, and the
zero pose is the project's ``(phi, theta, gamma) = (0, 0, -90 deg)`` (``gamma = 30 deg``
after the 120-degree reduction).

The rotation: pitch ``P`` about ``y``, then yaw ``Y`` about the new ``z``, then roll ``R``
about the new ``x`` (intrinsic), in seed coordinates

    Q(P, Y, R) = Ry(-P) Rz(Y) Rx(R),

where ``Ry, Rz, Rx`` turn by the right-hand rule. The seed names the axes but not the sense
of the turns; system (1) as printed is the exact orthographic projection of the edges only
if the pitch turns ``x`` towards ``+z`` (against the right-hand rule about ``y``), while yaw
and roll follow the right-hand rule (derived in docs/edge_lines.md, tested against
:mod:`solver.forward`). This module takes that as the seed's definition.

The project's rotation is ``R_proj = A^T Q S`` with ``A`` (world to seed-world coordinates)
and ``S`` (project body to seed body coordinates) below. A roll of 120 degrees about the
body normal is ``R -> R + 120 deg``: the project's symmetry.

All functions take and return radians and broadcast over leading batch dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import angles_from_rotation, rotation_matrix_batch

#: World coordinates to the seed's world coordinates: (x_s, y_s, z_s) = (z_w, x_w, y_w).
WORLD_TO_SEED = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: Project body coordinates to the seed's body coordinates: (x_s, y_s, z_s) = (z_b, y_b, -x_b).
BODY_TO_SEED = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
#: The seed's roll offsets of the three edges m1, m2, m3 (radians): edges e_0, e_1, e_2.
EDGE_ROLL_OFFSETS = np.deg2rad([0.0, 120.0, 240.0])


def _rot(axis: int, angle: ArrayLike) -> NDArray[np.float64]:
    """Right-handed rotation matrices about coordinate ``axis`` (0, 1, 2), shape (..., 3, 3)."""
    a = np.asarray(angle, float)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def seed_rotation(P: ArrayLike, Y: ArrayLike, R: ArrayLike) -> NDArray[np.float64]:
    """The seed's rotation ``Q = Ry(-P) Rz(Y) Rx(R)`` in seed coordinates, shape (..., 3, 3).

    Parameters
    ----------
    P, Y, R : array_like
        Pitch, yaw and roll, radians; broadcast together.
    """
    P, Y, R = np.broadcast_arrays(np.asarray(P, float), np.asarray(Y, float),
                                  np.asarray(R, float))
    return _rot(1, -P) @ _rot(2, Y) @ _rot(0, R)


def rotation_from_pyr(P: ArrayLike, Y: ArrayLike, R: ArrayLike) -> NDArray[np.float64]:
    """The project's body-to-world rotation ``A^T Q(P, Y, R) S`` of the seed's angles.

    Parameters
    ----------
    P, Y, R : array_like
        Pitch, yaw and roll, radians.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    return WORLD_TO_SEED.T @ seed_rotation(P, Y, R) @ BODY_TO_SEED


def pyr_from_rotation(
    R_proj: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The seed's angles of a project rotation: the inverse of :func:`rotation_from_pyr`.

    ``Q = A R_proj S^T``; its first column is ``(cos Y cos P, sin Y, cos Y sin P)`` and its
    second row ``(sin Y, cos Y cos R, -cos Y sin R)``.

    Parameters
    ----------
    R_proj : array_like, shape (..., 3, 3)

    Returns
    -------
    P, Y, R : ndarray
        ``P`` and ``R`` in (-pi, pi], ``Y`` in [-pi/2, pi/2]. The roll is not reduced modulo
        120 degrees: it says which edge is ``m1``. At ``|Y| = 90 deg`` (the normal across
        the optical axis, outside every domain with light) ``R`` is set to 0.
    """
    Q = WORLD_TO_SEED @ np.asarray(R_proj, float) @ BODY_TO_SEED.T
    cy = np.hypot(Q[..., 0, 0], Q[..., 2, 0])
    Y = np.arctan2(Q[..., 1, 0], cy)
    P = np.arctan2(Q[..., 2, 0], Q[..., 0, 0])
    R = np.arctan2(-Q[..., 1, 2], Q[..., 1, 1])
    lock = cy < 1e-12
    # Gimbal lock (cos Y = 0): Q[0, 2] = -sin(P - R sin Y), Q[2, 2] = cos(P - R sin Y); only
    # that combination is defined, and with R = 0 it is P.
    P = np.where(lock, np.arctan2(-Q[..., 0, 2], Q[..., 2, 2]), P)
    R = np.where(lock, 0.0, R)
    return _half_open(P), Y, _half_open(R)


def _half_open(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles wrapped into (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def angles_from_pyr(
    P: ArrayLike, Y: ArrayLike, R: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The project's canonical ``(phi, theta, gamma)`` of the seed's ``(P, Y, R)`` (radians)."""
    return angles_from_rotation(rotation_from_pyr(P, Y, R))


def pyr_from_angles(
    phi: ArrayLike, theta: ArrayLike, gamma: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The seed's ``(P, Y, R)`` of the project's ``(phi, theta, gamma)`` (radians).

    ``gamma`` is taken as given (not reduced): ``gamma + 120 deg`` gives ``R + 120 deg``.
    """
    phi, theta, gamma = np.broadcast_arrays(np.asarray(phi, float), np.asarray(theta, float),
                                            np.asarray(gamma, float))
    shape = phi.shape
    Rm = rotation_matrix_batch(phi.ravel(), theta.ravel(), gamma.ravel()).reshape(shape + (3, 3))
    return pyr_from_rotation(Rm)
