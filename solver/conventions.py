"""Orientation conventions of the project (see docs/conventions.md).

``world = R @ body + t`` with ``R(phi, theta, gamma) = Rz(phi) Ry(theta) Rz(-phi) Rz(gamma)``:
a roll by ``gamma`` about the body normal, then a tilt of the normal by ``theta`` towards the
azimuth ``phi`` (measured in the world xy plane from +x towards +y). The entrance normal is
``R @ z = (sin theta cos phi, sin theta sin phi, cos theta)``.

A roll by 120 degrees maps the cube corner onto itself, so ``R`` and ``R @ Rz(120 deg)`` are
the same physical orientation; canonical angles have ``gamma`` in [-60 deg, 60 deg).

All functions take and return radians and broadcast over leading batch dimensions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: The cube corner's rotational symmetry about its body normal (radians).
SYMMETRY_ANGLE = 2.0 * np.pi / 3.0

#: Below this tilt (radians) the azimuth phi is reported as 0: it is undefined at theta = 0.
#: 1e-12 rad is far below any measurable tilt and well above the rounding of R's entries.
THETA_ZERO = 1e-12

#: Radians in one arcsecond (multiply an angle in arcseconds by it to get radians).
RAD_PER_ARCSEC = np.pi / (180.0 * 3600.0)
#: Arcseconds in one radian (multiply an angle in radians by it to get arcseconds).
ARCSEC_PER_RAD = 180.0 * 3600.0 / np.pi


def rot_z(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices about +z by ``angle`` (radians), shape ``(..., 3, 3)``."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    zero, one = np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1), np.stack([zero, zero, one], -1)],
        -2,
    )


def rot_y(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices about +y by ``angle`` (radians), shape ``(..., 3, 3)``."""
    a = np.asarray(angle, dtype=float)
    c, s = np.cos(a), np.sin(a)
    zero, one = np.zeros_like(a), np.ones_like(a)
    return np.stack(
        [np.stack([c, zero, s], -1), np.stack([zero, one, zero], -1), np.stack([-s, zero, c], -1)],
        -2,
    )


def rotation_matrix(phi: ArrayLike, theta: ArrayLike, gamma: ArrayLike) -> NDArray[np.float64]:
    """Body-to-world rotation ``R(phi, theta, gamma) = Rz(phi) Ry(theta) Rz(-phi) Rz(gamma)``.

    Parameters
    ----------
    phi, theta, gamma : array_like
        Tilt azimuth, tilt and roll in radians; broadcast together.

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    phi, theta, gamma = np.broadcast_arrays(
        np.asarray(phi, float), np.asarray(theta, float), np.asarray(gamma, float)
    )
    return rot_z(phi) @ rot_y(theta) @ rot_z(gamma - phi)


def rotation_matrix_batch(
    phi: ArrayLike, theta: ArrayLike, gamma: ArrayLike
) -> NDArray[np.float64]:
    """:func:`rotation_matrix` of a batch of poses in closed form (faster; equal to rounding).

    Parameters
    ----------
    phi, theta, gamma : array_like, shape (N,)
        Tilt azimuth, tilt and roll in radians.

    Returns
    -------
    ndarray, shape (N, 3, 3)
        ``Rz(phi) Ry(theta) Rz(psi)`` with ``psi = gamma - phi``, entry by entry.
    """
    phi, theta, gamma = (np.asarray(a, float) for a in (phi, theta, gamma))
    cf, sf = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    psi = gamma - phi
    cps, sps = np.cos(psi), np.sin(psi)
    R = np.empty(phi.shape + (3, 3))
    R[..., 0, 0] = cf * cth * cps - sf * sps
    R[..., 0, 1] = -cf * cth * sps - sf * cps
    R[..., 0, 2] = cf * sth
    R[..., 1, 0] = sf * cth * cps + cf * sps
    R[..., 1, 1] = -sf * cth * sps + cf * cps
    R[..., 1, 2] = sf * sth
    R[..., 2, 0] = -sth * cps
    R[..., 2, 1] = sth * sps
    R[..., 2, 2] = cth
    return R


def entrance_normal(phi: ArrayLike, theta: ArrayLike) -> NDArray[np.float64]:
    """World direction of the entrance face's outward normal, shape ``(..., 3)``."""
    phi, theta = np.broadcast_arrays(np.asarray(phi, float), np.asarray(theta, float))
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], -1)


#: Roll angles this close (radians) below +60 deg are taken as -60 deg: the two are the same
#: orientation, and rounding in the modulo (about 1e-15 rad) must not decide which is reported.
GAMMA_CUT_SNAP = 1e-12


def canonical_gamma(gamma: ArrayLike) -> NDArray[np.float64]:
    """Reduce a roll angle (radians) modulo 120 degrees into [-60 deg, 60 deg).

    Values within :data:`GAMMA_CUT_SNAP` below +60 deg are returned as exactly -60 deg.
    """
    g = np.asarray(gamma, dtype=float)
    half = SYMMETRY_ANGLE / 2.0
    out = np.mod(g + half, SYMMETRY_ANGLE) - half
    return np.where(out >= half - GAMMA_CUT_SNAP, -half, np.maximum(out, -half))


def angles_from_rotation(
    R: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Canonical angles of a rotation: the inverse of :func:`rotation_matrix` modulo symmetry.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        Body-to-world rotation matrices.

    Returns
    -------
    phi, theta, gamma : ndarray
        ``phi`` in [0, 2 pi) (0 where ``theta`` < :data:`THETA_ZERO`), ``theta`` in [0, pi],
        ``gamma`` in [-pi/3, pi/3).
    """
    R = np.asarray(R, dtype=float)
    nx, ny, nz = R[..., 0, 2], R[..., 1, 2], R[..., 2, 2]
    theta = np.arctan2(np.hypot(nx, ny), nz)
    flat = theta < THETA_ZERO
    phi = np.where(flat, 0.0, np.mod(np.arctan2(ny, nx), 2.0 * np.pi))
    phi = np.where(phi >= 2.0 * np.pi, 0.0, phi)
    # Remove the tilt: Rz(gamma) = (Rz(phi) Ry(theta) Rz(-phi))^T R.
    tilt = rot_z(phi) @ rot_y(theta) @ rot_z(-phi)
    roll = np.swapaxes(tilt, -1, -2) @ R
    gamma = canonical_gamma(np.arctan2(roll[..., 1, 0], roll[..., 0, 0]))
    return phi, theta, gamma


def quaternion_from_rotation(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion ``(w, x, y, z)`` of rotation matrices, with ``w >= 0``, shape ``(..., 4)``.

    Shepperd's method: of the four ways to read the quaternion from ``R``, each pose uses the
    one whose pivot component is largest, so no pose loses precision to cancellation.
    """
    m = np.asarray(R, dtype=float)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    a = m[..., 2, 1] - m[..., 1, 2]
    b = m[..., 0, 2] - m[..., 2, 0]
    c = m[..., 1, 0] - m[..., 0, 1]
    xy = m[..., 0, 1] + m[..., 1, 0]
    xz = m[..., 0, 2] + m[..., 2, 0]
    yz = m[..., 1, 2] + m[..., 2, 1]
    # Each row: 4 * (pivot) * (w, x, y, z) for the pivots w, x, y, z.
    pivots = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                       1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    scaled = np.stack([
        np.stack([pivots[..., 0], a, b, c], -1),
        np.stack([a, pivots[..., 1], xy, xz], -1),
        np.stack([b, xy, pivots[..., 2], yz], -1),
        np.stack([c, xz, yz, pivots[..., 3]], -1),
    ], -2)
    k = np.argmax(pivots, axis=-1)
    q = np.take_along_axis(scaled, k[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where((q[..., :1] < 0), -q, q)


def rotation_from_quaternion(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices of quaternions ``(w, x, y, z)`` (normalised first), ``(..., 3, 3)``."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def symmetry_rotations() -> NDArray[np.float64]:
    """The three body rolls ``Rz(120 deg k)``, k = 0, 1, 2, that leave the cube corner unchanged."""
    return rot_z(SYMMETRY_ANGLE * np.arange(3))
