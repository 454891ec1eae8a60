"""The images of the three edges: the seed's system (1), its refraction-corrected form, geometry.

Slope convention: a line's slope is ``m = dy/dx`` in the project's image axes (``x`` right,
``y`` up; docs/conventions.md), the tangent of the line's angle ``alpha`` from ``+x`` towards
``+y``. A line is undirected, so ``alpha`` is defined modulo 180 degrees; here it is taken in
[-90 deg, 90 deg). The line of edge ``k`` has the direction of the edge's projection into the
image: ``m_k = w_y / w_x`` for the projected edge vector ``w``.

Projection (derived in docs/edge_lines.md). Without refraction the line of edge ``k`` is the
orthographic projection of ``E_k = R e_k`` along the optical axis: ``w = (E_k,x, E_k,y)``. In a
solid corner the lines are the edges seen through the entrance face, or, in the returned-light
polygon, the lines CC', DD', EE' of the seed's construction: either way the edge projected
along the refracted beam ``d`` onto the entrance plane, then along the axis. That equals the
orthographic image of the edge with its component along the normal ``N`` scaled by

    q(theta) = cos(theta) / sqrt(n^2 - sin^2 theta) = cos(theta) / (n cos(theta_n)),

so in the seed's angles system (1) holds with ``1/sqrt 2`` replaced by ``q / sqrt 2`` (with
``cos theta = cos P cos Y``); ``q = 1`` for ``n = 1``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import edge_directions
from solver.edge_lines.angles import EDGE_ROLL_OFFSETS
from solver.forward import refracted_direction_body

_EDGES = edge_directions()  # (3, 3): rows e_0, e_1, e_2 (body)


def line_angle_from_slope(m: ArrayLike) -> NDArray[np.float64]:
    """Line angle ``alpha = arctan(m)`` in (-pi/2, pi/2) of slopes ``m = dy/dx``."""
    return np.arctan(np.asarray(m, float))


def wrap_line_angle(a: ArrayLike) -> NDArray[np.float64]:
    """Undirected line angles (radians) reduced into [-pi/2, pi/2)."""
    return np.mod(np.asarray(a, float) + 0.5 * np.pi, np.pi) - 0.5 * np.pi


def apparent_depth_factor(cos_theta: ArrayLike, n: float | ArrayLike) -> NDArray[np.float64]:
    """``q = cos(theta) / sqrt(n^2 - sin^2 theta)``: the scale of the edges' normal component.

    Parameters
    ----------
    cos_theta : array_like
        Cosine of the tilt of the entrance normal against the optical axis.
    n : float or array_like
        Refractive index (1 for a hollow corner, or to ignore refraction).
    """
    c = np.asarray(cos_theta, float)
    return c / np.sqrt(np.asarray(n, float) ** 2 - (1.0 - c * c))


def printed_slopes(P: ArrayLike, Y: ArrayLike, R: ArrayLike) -> NDArray[np.float64]:
    """The seed's system (1) exactly as printed: ``(m1, m2, m3)``, shape (..., 3).

    ``m_k = (sin P cos Y / sqrt 2 - sin P sin Y cos(R + b_k) + cos P sin(R + b_k))
    / (sin Y / sqrt 2 + cos Y cos(R + b_k))``, ``b_k = 0, 120, 240 deg``.

    Parameters
    ----------
    P, Y, R : array_like
        The seed's pitch, yaw and roll, radians (:mod:`solver.edge_lines.angles`).
    """
    return corrected_slopes(P, Y, R, 1.0)


def corrected_slopes(P: ArrayLike, Y: ArrayLike, R: ArrayLike,
                     n: float | ArrayLike) -> NDArray[np.float64]:
    """System (1) corrected for refraction at the entrance face of index ``n``, shape (..., 3).

    ``1/sqrt 2`` of the printed system becomes ``q / sqrt 2`` with ``q`` of
    :func:`apparent_depth_factor` at ``cos theta = cos P cos Y``; ``n = 1`` is the printed
    system.
    """
    P, Y, R = np.broadcast_arrays(np.asarray(P, float), np.asarray(Y, float),
                                  np.asarray(R, float))
    P, Y, R = P[..., None], Y[..., None], R[..., None]
    q = apparent_depth_factor(np.cos(P) * np.cos(Y), np.asarray(n, float)[..., None])
    a = q / np.sqrt(2.0)
    roll = R + EDGE_ROLL_OFFSETS
    num = np.sin(P) * np.cos(Y) * a - np.sin(P) * np.sin(Y) * np.cos(roll) \
        + np.cos(P) * np.sin(roll)
    den = np.sin(Y) * a + np.cos(Y) * np.cos(roll)
    return num / den


def edge_image_vectors(R: ArrayLike, n: float | ArrayLike | None) -> NDArray[np.float64]:
    """Image-plane vectors of the three edges' lines, from the geometry, shape (..., 3, 2).

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
        The project's body-to-world rotations.
    n : float, array_like or None
        ``None``: the orthographic projection of ``R e_k`` along the axis. A number: the edge
        projected along the refracted beam (:func:`solver.forward.refracted_direction_body`)
        onto the entrance plane, then along the axis: ``R (e_k - (e_k,z / d_z) d)``.

    Returns
    -------
    ndarray
        Row ``k`` is the image of edge ``k`` (pointing from the apex's image into the
        polygon's side of edge ``k``): its direction gives the line, its sign the edge's.
    """
    R = np.asarray(R, float)
    if n is None:
        body = np.broadcast_to(_EDGES, R.shape[:-2] + (3, 3))
    else:
        d = refracted_direction_body(R, n)  # (..., 3)
        body = _EDGES - (_EDGES[:, 2] / d[..., None, 2])[..., None] * d[..., None, :]
    world = np.einsum("...ij,...kj->...ki", R, body)
    return world[..., :2]


def model_line_angles(R: ArrayLike, n: float | ArrayLike | None) -> NDArray[np.float64]:
    """Line angles (radians, [-pi/2, pi/2)) of :func:`edge_image_vectors`, shape (..., 3)."""
    w = edge_image_vectors(R, n)
    return wrap_line_angle(np.arctan2(w[..., 1], w[..., 0]))


def line_angle_pose_covariance(R: ArrayLike, n: float, cov_alpha: ArrayLike,
                               step: float = 1e-6, max_sigma: float = np.inf
                               ) -> NDArray[np.float64]:
    """Covariance (radians^2, 3 x 3) of the pose's world rotation vector (``R`` perturbed as
    ``exp([w]x) R``) from three line angles of covariance ``cov_alpha`` (radians^2), to first
    order: ``J^-1 C J^-T = (J^T C^-1 J)^-1``, ``J`` the derivative of the lines' angles along
    the rotation vector (central differences, ``step`` radians).

    Computed as ``V diag(1 / s^2) V^T`` from the singular values ``s`` and right vectors
    ``V`` of the whitened ``C^-1/2 J``, each ``1 / s`` capped at ``max_sigma`` (radians): at
    a fold of the lines-to-pose map ``J`` is singular, and the inverse's one huge direction
    would otherwise swamp the others' rounding (a condition number past 1e16).

    The angles are ordered by increasing ``(alpha + pi/2) mod pi`` (the normal azimuths
    modulo 180 degrees: how :mod:`solver.edge_lines.bands` sorts its bands).
    """
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, float)
    a0 = model_line_angles(R, n)
    order = np.argsort(np.mod(a0 + 0.5 * np.pi, np.pi))
    J = np.empty((3, 3))
    for k in range(3):
        dw = step * np.eye(3)[k]
        ap = model_line_angles(Rotation.from_rotvec(dw).as_matrix() @ R, n)
        am = model_line_angles(Rotation.from_rotvec(-dw).as_matrix() @ R, n)
        J[:, k] = wrap_line_angle(ap - am)[order] / (2 * step)
    C = np.asarray(cov_alpha, float)
    e, U = np.linalg.eigh(0.5 * (C + C.T))
    _, s, Vt = np.linalg.svd((U / np.sqrt(e)).T @ J)
    inv_s = np.minimum(1.0 / np.maximum(s, 1e-300), max_sigma)
    return (Vt.T * inv_s ** 2) @ Vt


def line_angle_bound(R: ArrayLike, n: float, cov_alpha: ArrayLike, step: float = 1e-6) -> float:
    """RMS geodesic error (radians) of the pose from three line angles of covariance
    ``cov_alpha`` (radians^2), to first order: ``sqrt(tr(J^-1 C J^-T))``
    (:func:`line_angle_pose_covariance`, the same ordering). With the bands' fitted
    covariance it is the bound of the pose from the band angles alone; with
    :func:`solver.edge_lines.polygon.construction_covariance`, the seed construction's error.
    """
    return float(np.sqrt(np.trace(line_angle_pose_covariance(R, n, cov_alpha, step))))
