"""Orientation from the three edge lines: the closed form of system (1), and Newton.

Closed form (no refraction; docs/edge_lines.md). The world edges ``E_k = R e_k`` are the
columns of an orthogonal matrix, so its first two rows are orthonormal. With the image of edge
``k`` written ``r_k (cos alpha_k, sin alpha_k)`` that reads, in ``rho_k = r_k^2``,

    sum rho_k cos^2 alpha_k = 1,
    sum rho_k sin^2 alpha_k = 1,
    sum rho_k cos alpha_k sin alpha_k = 0,

a *linear* system: ``rho`` is unique, and ``E_k = (+-sqrt(rho_k) cos alpha_k,
+-sqrt(rho_k) sin alpha_k, +-sqrt(1 - rho_k))``. Of the sign choices, those with orthogonal
columns and determinant ``det [e]`` give the rotations ``R = [E] [e]^T``: eight of them,
``{I, Rz(180 deg)} R {I, Rot(e_k, 180 deg)}``. ``Rz(180 deg) R`` (the half-turn about the
optical axis) always has the same slopes and stays in the domain: slopes alone never tell the
two apart. The turns about an edge tilt the normal far and stay outside a hollow corner's
domain.

Gauss-Newton on ``R exp([omega]x)`` polishes every candidate (:func:`gauss_newton`); the
refraction-corrected system is solved in :mod:`solver.edge_lines.search`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from solver.cube_corner import edge_directions
from solver.edge_lines.model import model_line_angles, wrap_line_angle
from solver.forward import returned_polygon_batch
from solver.metrics import _rotation_angle

_E = edge_directions().T  # columns e_0, e_1, e_2 (body)
_SIGNS = np.array([[(i >> b) & 1 for b in range(6)] for i in range(64)]) * -2.0 + 1.0

#: A candidate is a root when its RMS line-angle residual is below this (radians). Polished
#: roots reach ~1e-16 (rounding of the angles); near a fold, where two roots merge, Gauss-Newton
#: converges only linearly and stalls at ~1e-9 short of a root, which must not count as one.
ROOT_TOL = 1e-12
#: Two roots closer than this (radians, geodesic) are one.
DUPLICATE_TOL = 1e-6
#: Gauss-Newton iterations of the final polish.
POLISH_ITERATIONS = 12
#: Central-difference step (radians) of the Jacobian.
JACOBIAN_STEP = 1e-6
#: Largest tilt of the domain (radians). A solid corner (n >= 1.23) returns light up to 90 deg
#: in the azimuths of its vertices, through a sliver whose image shrinks as cos(theta); beyond
#: 80 deg the edges' images are too foreshortened for the search grid. A hollow corner stops
#: at 54.7 deg anyway.
DOMAIN_MAX_TILT = np.deg2rad(80.0)
#: Largest Gauss-Newton step (radians): keeps a step off a fold from jumping far.
MAX_STEP = 0.3


def orthographic_roots(alpha: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The eight closed-form candidates of the refraction-free system.

    Parameters
    ----------
    alpha : array_like, shape (N, 3)
        Measured line angles of edges 0, 1, 2 (radians; modulo 180 degrees).

    Returns
    -------
    R : ndarray, shape (N, 8, 3, 3)
        Candidate rotations (the nearest rotation to each sign choice's ``[E] [e]^T``).
    residual : ndarray, shape (N, 8)
        Their RMS line-angle residuals against ``alpha`` (radians), refraction-free model.
    """
    alpha = np.atleast_2d(np.asarray(alpha, float))
    c, s = np.cos(alpha), np.sin(alpha)
    A = np.stack([c * c, s * s, c * s], -2)  # (N, 3, 3): rows of the linear system
    rhs = np.array([1.0, 1.0, 0.0])
    rho = np.einsum("nij,j->ni", np.linalg.pinv(A, rcond=1e-13), rhs)
    rho = np.clip(rho, 0.0, 1.0)  # noisy slopes: the nearest physical lengths
    r, z = np.sqrt(rho), np.sqrt(1.0 - rho)
    E = np.stack([r * c, r * s, z], -2)  # (N, 3, 3), column k = E_k up to signs
    sx = _SIGNS[:, :3]  # sign of r_k
    sz = _SIGNS[:, 3:]  # sign of z_k
    flips = np.stack([sx, sx, sz], -2)  # (64, 3, 3) per entry
    Ecand = E[:, None] * flips[None]
    U, _, Vt = np.linalg.svd(Ecand @ _E.T)
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    Rc = U @ Vt
    res = rms_residual(Rc, alpha[:, None], None)
    keep = np.argsort(res, axis=1)[:, :8]
    Rk = np.take_along_axis(Rc, keep[..., None, None], axis=1)
    return Rk, np.take_along_axis(res, keep, axis=1)


def rms_residual(R: NDArray, alpha: NDArray, n: float | None) -> NDArray[np.float64]:
    """RMS of the wrapped line-angle differences model - measured (radians), shape (...)."""
    r = wrap_line_angle(model_line_angles(R, n) - alpha)
    return np.sqrt(np.mean(r * r, axis=-1))


def perturb(R: NDArray, omega: NDArray) -> NDArray:
    """``R exp([omega]x)`` (body-frame perturbation)."""
    omega = np.broadcast_to(omega, R.shape[:-2] + (3,))
    flat = np.array(omega, dtype=float).reshape(-1, 3)
    step = Rotation.from_rotvec(flat).as_matrix().reshape(omega.shape[:-1] + (3, 3))
    return R @ step


def jacobian(R: NDArray, n: float | None) -> NDArray[np.float64]:
    """d(line angles) / d(omega) at ``R exp([omega]x)``, central differences, (..., 3, 3)."""
    h = JACOBIAN_STEP
    eye = np.eye(3)
    cols = []
    for i in range(3):
        dp = model_line_angles(perturb(R, h * eye[i]), n)
        dm = model_line_angles(perturb(R, -h * eye[i]), n)
        cols.append(wrap_line_angle(dp - dm) / (2.0 * h))
    return np.stack(cols, -1)


def gauss_newton(R: NDArray, alpha: NDArray, n: float | None, iterations: int) -> NDArray:
    """Gauss-Newton on ``R exp(omega)`` for the line angles (central-difference Jacobian).

    Parameters
    ----------
    R : ndarray, shape (..., 3, 3)
        Starting rotations.
    alpha : ndarray, shape (..., 3)
        Measured line angles, radians.
    n : float or None
        Refractive index of the model, None for the refraction-free model.
    iterations : int
    """
    for _ in range(iterations):
        r0 = wrap_line_angle(model_line_angles(R, n) - alpha)
        J = jacobian(R, n)
        delta = -np.einsum("...ij,...j->...i", np.linalg.pinv(J, rcond=1e-12), r0)
        norm = np.linalg.norm(delta, axis=-1, keepdims=True)
        delta = delta * np.minimum(1.0, MAX_STEP / np.maximum(norm, 1e-300))
        delta = np.where(np.isfinite(delta), delta, 0.0)
        R = perturb(R, delta)
    return R


def in_domain(R: ArrayLike, n: float) -> NDArray[np.bool_]:
    """The domain: tilt below :data:`DOMAIN_MAX_TILT` and the corner of index ``n`` returns
    light at ``R`` (``n = 1``: hollow), shape (...,)."""
    R = np.asarray(R, float)
    flat = R.reshape(-1, 3, 3)
    light = returned_polygon_batch(flat, 1.0, n).valid.reshape(R.shape[:-2])
    return light & (R[..., 2, 2] > np.cos(DOMAIN_MAX_TILT))


def geodesic(R1: NDArray, R2: NDArray) -> NDArray[np.float64]:
    """Rotation angle of ``R1^T R2`` (radians), broadcast."""
    return _rotation_angle(np.swapaxes(R1, -1, -2) @ R2)


@dataclass(frozen=True)
class Roots:
    """The distinct roots in the domain of one set of lines, best first.

    Attributes
    ----------
    R : ndarray, shape (k, 3, 3)
        Project body-to-world rotations.
    residual : ndarray, shape (k,)
        RMS line-angle residual of each, radians.
    exact : bool
        True when these are roots (residual < :data:`ROOT_TOL`); False when no root exists in
        the domain and these are the least-squares minima that were found.
    """

    R: NDArray[np.float64]
    residual: NDArray[np.float64]
    exact: bool


def select_roots(R: NDArray, residual: NDArray, domain_n: float) -> Roots:
    """Distinct candidates of one row in the domain, sorted by residual.

    Parameters
    ----------
    R : ndarray, shape (K, 3, 3)
    residual : ndarray, shape (K,)
    domain_n : float
        Index whose returned aperture defines the domain.
    """
    ok = in_domain(R, domain_n) & np.isfinite(residual)
    R, residual = R[ok], residual[ok]
    order = np.argsort(residual, kind="stable")
    keep: list[int] = []
    for i in order:
        if all(geodesic(R[i], R[j]) > DUPLICATE_TOL for j in keep):
            keep.append(int(i))
    R, residual = R[keep], residual[keep]
    roots = residual < ROOT_TOL
    if np.any(roots):
        return Roots(R[roots], residual[roots], True)
    return Roots(R, residual, False)
