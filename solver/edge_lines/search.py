"""Roots of the refraction-corrected system: the roll in closed form, the normal by search.

With refraction the image of edge ``k`` is, in the project's angles (docs/edge_lines.md),

    w_k ∝ Rz(phi) (cos(theta) (cos(beta_k) + tau), sin(beta_k)),
    beta_k = gamma - phi + a_k,   tau = tan(theta_n) / sqrt 2,

(``a_k`` = 90, 210, 330 deg the edges' body azimuths, ``theta_n = arcsin(sin(theta) / n)``;
``n = 1`` gives the refraction-free lines). Once the normal ``(phi, theta)`` is fixed, each
line's condition ``w_k x u(alpha_k) = 0`` is *linear* in ``(cos psi, sin psi)``,
``psi = gamma - phi``. A root is a normal where these three equations are consistent (the
determinant of their augmented 3 x 3 matrix vanishes) *and* their least-squares
``(cos psi, sin psi)`` is a unit vector: two conditions in two bounded parameters. They are
evaluated on a grid of the normal (tilts up to :data:`THETA_SEARCH_MAX`, azimuths [0, 180 deg]:
the half-turn about the optical axis gives the rest); each cell where both change sign starts
Gauss-Newton on the rotation from its centre and the closed-form roll there, together with the
eight closed-form roots of the refraction-free system and a ring of near-normal starts; roots
near a fold restart across it (:func:`_fold_restarts`). The distinct roots in the domain are
kept (:func:`solver.edge_lines.closed_form.select_roots`). A search, measured complete on
random poses (docs/edge_lines.md), not proven.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import rotation_matrix_batch
from solver.cube_corner import EDGE_AZIMUTHS
from solver.edge_lines.closed_form import (
    POLISH_ITERATIONS,
    gauss_newton,
    jacobian,
    orthographic_roots,
    perturb,
    rms_residual,
)

#: Largest tilt searched (radians). Light returns while B (docs/model.md) lies inside the
#: entrance triangle, i.e. up to tan(theta_n) = sqrt 2 towards a vertex: 54.7 deg for a hollow
#: corner, but every tilt below 90 deg for n >= 1.23 (60.7 deg is the worst azimuth's limit).
THETA_SEARCH_MAX = np.deg2rad(85.0)
#: Grid of the normal's search: tilt and azimuth steps (radians).
THETA_STEP = np.deg2rad(1.5)
PHI_STEP = np.deg2rad(5.0)


#: A determinant sign change in a cell starts a search there if the unit condition changes
#: sign in the cell or comes within this of zero at a corner (n = 1.8, tilts 70-80 deg: a root
#: whose unit condition is negative at all four corners, -0.03 at the nearest).
UNIT_NEAR = 0.25
#: Gauss-Newton iterations from every start before the far ones are dropped, and the RMS
#: line-angle residual (radians) above which a start is dropped then. Gauss-Newton from a
#: start in a root's basin has converged to ~1e-6 rad by then (quadratically).
COARSE_ITERATIONS = 4
COARSE_KEEP = 1e-2


def normal_conditions(alpha: NDArray, phi: NDArray, theta: NDArray, n: float
                ) -> tuple[NDArray, NDArray, NDArray]:
    """The two conditions of a root at normal ``(phi, theta)``, and the roll found there.

    Parameters
    ----------
    alpha : ndarray, shape (..., 3)
        Line angles of edges 0, 1, 2, radians.
    phi, theta : ndarray, shape (...)
        The normal's azimuth and tilt, radians.
    n : float
        Refractive index (1: refraction-free).

    Returns
    -------
    det : ndarray
        Determinant of the three linear conditions' augmented 3 x 3 matrix (zero where a
        ``(cos psi, sin psi)`` fits all three lines).
    unit : ndarray
        ``x^2 + y^2 - 1`` of the least-squares ``(x, y) = (cos psi, sin psi)``.
    gamma : ndarray
        The roll ``psi + phi`` there, radians.
    """
    phi = phi[..., None]
    theta = theta[..., None]
    C = np.cos(theta)
    tau = np.tan(np.arcsin(np.sin(theta) / n)) / np.sqrt(2.0)
    s, c = np.sin(alpha - phi), np.cos(alpha - phi)
    ca, sa = np.cos(EDGE_AZIMUTHS), np.sin(EDGE_AZIMUTHS)
    col_c = C * s * ca - c * sa
    col_s = -C * s * sa - c * ca
    rhs = -C * tau * s
    M = np.stack([col_c, col_s, rhs], -1)
    det = np.linalg.det(M)
    a11 = np.sum(col_c * col_c, -1)
    a12 = np.sum(col_c * col_s, -1)
    a22 = np.sum(col_s * col_s, -1)
    b1 = np.sum(col_c * rhs, -1)
    b2 = np.sum(col_s * rhs, -1)
    dn = a11 * a22 - a12 * a12
    x = (a22 * b1 - a12 * b2) / dn
    y = (a11 * b2 - a12 * b1) / dn
    return det, x * x + y * y - 1.0, np.arctan2(y, x) + phi[..., 0]


def _sign_change(f: NDArray) -> NDArray[np.bool_]:
    """Cells of a (..., T, F) grid on whose four corners ``f`` takes both signs."""
    corners = np.stack([f[..., :-1, :-1], f[..., 1:, :-1], f[..., :-1, 1:], f[..., 1:, 1:]], -1)
    return (np.min(corners, -1) <= 0) & (np.max(corners, -1) >= 0)


def search_starts(alpha: NDArray[np.float64], n: float) -> list[NDArray[np.float64]]:
    """Start rotations per row: cells of the normal's grid where both conditions change sign.

    The grid covers tilts up to :data:`THETA_SEARCH_MAX` and azimuths [0, 180 deg] (a root
    at ``phi + 180 deg`` is the half-turn of one at ``phi``, added by the caller). Each
    flagged cell gives its centre and the closed-form roll there; the eight closed-form roots
    of the refraction-free system and a ring of near-normal starts are added.

    Parameters
    ----------
    alpha : ndarray, shape (N, 3)
    n : float

    Returns
    -------
    list of ndarray, each (k, 3, 3)
    """
    thetas = np.arange(0.0, THETA_SEARCH_MAX + THETA_STEP, THETA_STEP)
    phis = np.arange(0.0, np.pi + PHI_STEP, PHI_STEP)
    th, ph = np.meshgrid(thetas, phis, indexing="ij")
    a = alpha[:, None, None, :]
    det, unit, _ = normal_conditions(a, ph[None], th[None], n)
    # A cell is flagged where the determinant changes sign and the unit condition does too,
    # or comes near zero: at large tilts its zero set can be a loop smaller than a cell.
    near = np.min(np.abs(np.stack([unit[..., :-1, :-1], unit[..., 1:, :-1], unit[..., :-1, 1:],
                                   unit[..., 1:, 1:]], -1)), -1) < UNIT_NEAR
    flagged = _sign_change(det) & (_sign_change(unit) | near)
    # Each flagged cell starts from its centre. Two roots near a fold can share a cell; the
    # fold restarts (:func:`_fold_restarts`) find the second.
    closed, _ = orthographic_roots(alpha)
    ring_phi = np.arange(0.0, 2.0 * np.pi, np.deg2rad(30.0))
    out = []
    for i in range(alpha.shape[0]):
        ti, pi = np.nonzero(flagged[i])
        p = np.concatenate([phis[pi] + 0.5 * PHI_STEP, ring_phi])
        t = np.concatenate([thetas[ti] + 0.5 * THETA_STEP,
                            np.full(ring_phi.size, 0.5 * THETA_STEP)])
        _, _, g = normal_conditions(alpha[i][None], p, t, n)
        starts = rotation_matrix_batch(p, t, np.nan_to_num(g))
        out.append(np.concatenate([starts, closed[i]], axis=0))
    return out


def refracted_candidates(
    alpha: ArrayLike, n: float
) -> tuple[list[NDArray[np.float64]], list[NDArray[np.float64]]]:
    """Polished candidates of the refraction-corrected system of index ``n``, per row.

    Parameters
    ----------
    alpha : array_like, shape (N, 3)
        Line angles of edges 0, 1, 2 (radians).
    n : float
        Refractive index.

    Returns
    -------
    R : list of ndarray, each (k, 3, 3)
        Every start of the row polished, with its half-turn about the optical axis.
    residual : list of ndarray, each (k,)
        Their RMS line-angle residuals (radians).
    """
    alpha = np.atleast_2d(np.asarray(alpha, float))
    starts = search_starts(alpha, n)
    counts = [len(s) for s in starts]
    rows = np.repeat(np.arange(alpha.shape[0]), counts)
    R = gauss_newton(np.concatenate(starts), alpha[rows], n, COARSE_ITERATIONS)
    keep = rms_residual(R, alpha[rows], n) < COARSE_KEEP
    R, rows = R[keep], rows[keep]
    R = gauss_newton(R, alpha[rows], n, POLISH_ITERATIONS)
    R, rows = _fold_restarts(R, rows, alpha, n)
    R = np.concatenate([R, HALF_TURN @ R])
    rows = np.concatenate([rows, rows])
    res = rms_residual(R, alpha[rows], n)
    return ([R[rows == i] for i in range(alpha.shape[0])],
            [res[rows == i] for i in range(alpha.shape[0])])


def _fold_restarts(R: NDArray, rows: NDArray, alpha: NDArray, n: float
                   ) -> tuple[NDArray, NDArray]:
    """Add, for each candidate near a fold, the partner root across it.

    Near a fold two roots lie close together along the Jacobian's weakest direction ``v``
    and a grid cell may lead to only one of them. Candidates whose smallest singular value is
    below :data:`FOLD_SINGULAR` start Gauss-Newton again at ``R exp(+-delta v)`` for each
    ``delta`` of :data:`FOLD_STEPS`.
    """
    res = rms_residual(R, alpha[rows], n)
    near = res < 1e-6
    if not np.any(near):
        return R, rows
    _, sv, Vt = np.linalg.svd(jacobian(R[near], n))
    weak = sv[:, -1] < FOLD_SINGULAR
    if not np.any(weak):
        return R, rows
    base = R[near][weak]
    v = Vt[weak, -1, :]
    r_base = rows[near][weak]
    new_R, new_rows = [], []
    for delta in FOLD_STEPS:
        for sign in (1.0, -1.0):
            new_R.append(perturb(base, sign * delta * v))
            new_rows.append(r_base)
    extra = gauss_newton(np.concatenate(new_R), alpha[np.concatenate(new_rows)], n,
                         POLISH_ITERATIONS)
    return np.concatenate([R, extra]), np.concatenate([rows] + new_rows)


#: Candidates whose Jacobian's smallest singular value is below this are near a fold.
FOLD_SINGULAR = 0.2
#: Steps (radians) along the weakest direction to the partner root across a fold.
FOLD_STEPS = (0.02, 0.06)

#: The half-turn about the optical axis: ``Rz(180 deg) R`` has the same line slopes as ``R``.
HALF_TURN = np.diag([-1.0, -1.0, 1.0])
