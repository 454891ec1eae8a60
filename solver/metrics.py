"""Error metrics of an orientation estimate against the truth (docs/conventions.md).

All results in radians; the symmetry of the cube corner (roll by 120 degrees) is factored out.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import SYMMETRY_ANGLE, symmetry_rotations

#: The azimuth error is only defined where the true tilt is at least this (1 degree).
PHI_MIN_THETA = np.deg2rad(1.0)


def _rotation_angle(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation angle of rotation matrices, accurate near 0 and near pi."""
    # angle = atan2(|axis * sin|, cos): from the skew part and the trace, no arccos cancellation.
    skew = np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]], -1
    )
    sin2 = np.linalg.norm(skew, axis=-1)  # 2 sin(angle)
    cos2 = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2] - 1.0  # 2 cos(angle)
    return np.arctan2(sin2, cos2)


def geodesic_error(R_true: ArrayLike, R_est: ArrayLike) -> NDArray[np.float64]:
    """Smallest rotation angle between the truth and the estimate, modulo the 120-degree roll.

    ``min over k of angle(R_true^T R_est Rz(120 deg k))``, in radians.
    """
    R_true = np.asarray(R_true, float)
    R_est = np.asarray(R_est, float)
    rel = np.swapaxes(R_true, -1, -2) @ R_est
    angles = _rotation_angle(rel[..., None, :, :] @ symmetry_rotations())
    return angles.min(axis=-1)


def normal_error(R_true: ArrayLike, R_est: ArrayLike) -> NDArray[np.float64]:
    """Angle between the true and the estimated entrance normals ``R @ z``, radians."""
    n_true = np.asarray(R_true, float)[..., :, 2]
    n_est = np.asarray(R_est, float)[..., :, 2]
    cross = np.linalg.norm(np.cross(n_true, n_est), axis=-1)
    dot = np.sum(n_true * n_est, axis=-1)
    return np.arctan2(cross, dot)


def wrap_angle(a: ArrayLike, period: float = 2.0 * np.pi) -> NDArray[np.float64]:
    """Wrap angle differences into [-period/2, period/2)."""
    a = np.asarray(a, float)
    return np.mod(a + period / 2.0, period) - period / 2.0


def angle_errors(
    true_angles: tuple[ArrayLike, ArrayLike, ArrayLike],
    est_angles: tuple[ArrayLike, ArrayLike, ArrayLike],
) -> dict[str, NDArray[np.float64]]:
    """Per-angle errors ``estimate - truth``, wrapped, in radians.

    Parameters
    ----------
    true_angles, est_angles : tuple of array_like
        ``(phi, theta, gamma)`` in radians.

    Returns
    -------
    dict
        ``"phi"`` (NaN where the true tilt is below 1 degree, where phi is ill-defined),
        ``"theta"`` and ``"gamma"`` (modulo 120 degrees).
    """
    phi_t, theta_t, gamma_t = (np.asarray(a, float) for a in true_angles)
    phi_e, theta_e, gamma_e = (np.asarray(a, float) for a in est_angles)
    dphi = wrap_angle(phi_e - phi_t)
    return {
        "phi": np.where(theta_t >= PHI_MIN_THETA, dphi, np.nan),
        "theta": theta_e - theta_t,
        "gamma": wrap_angle(gamma_e - gamma_t, SYMMETRY_ANGLE),
    }
