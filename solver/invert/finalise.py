"""The one finalisation of both paths: status, aperture, misfit, covariance, result assembly."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import chdtrc  # chi-square survival function (scipy.stats.chi2.sf)

from solver.conventions import THETA_ZERO as CONVENTIONS_THETA_ZERO
from solver.conventions import (
    angles_from_rotation,
    canonical_gamma,
    rotation_matrix,
    rotation_matrix_batch,
)
from solver.invert.line_model import aperture_open, centroid_radius
from solver.invert.result import (
    AMBIGUOUS_TILT,
    EXCESS_RESIDUAL,
    GOOD_STATUSES,
    MISFIT,
    MISFIT_CHI2,
    MISFIT_MIN_MM_FRACTION,
    NO_APERTURE,
    OK,
    RESIDUAL_ALPHA,
    RESIDUAL_FLOOR_FRACTION,
    THETA_ZERO,
    InversionResult,
)

#: The mirror pose of a free apex: ``D R Rz(60 deg) D`` with ``D = diag(1, 1, -1)``.
_D = np.diag([1.0, 1.0, -1.0])
_RZ60 = rotation_matrix(0.0, 0.0, np.pi / 3)


def finalise(
    P: NDArray[np.float64],
    t: NDArray[np.float64],
    cov_p: NDArray[np.float64],
    cost: NDArray[np.float64],
    ssq_offset: NDArray[np.float64],
    used: NDArray[np.int_],
    status: NDArray[np.int_],
    l: float,  # noqa: E741
    n: float,
    misfit_check: bool,
    scale_mm: float,
    line_index: NDArray[np.int_],
    iterations: NDArray[np.int_],
    free_t: bool = False,
    apex_max_mm: float | None = None,
    border: float = 0.0,
) -> InversionResult:
    """Assemble the result of fitted parameters.

    Parameters
    ----------
    P : ndarray, shape (N, >= 3)
        Fitted ``(x, y, gamma)`` (tilt vector and roll, radians).
    t : ndarray, shape (N, 2)
        Apex position (given or fitted), mm.
    cov_p : ndarray, shape (N, p, p)
        Covariance of the fitted parameters (the first three ``(x, y, gamma)``).
    cost : ndarray, shape (N,)
        Weighted sum of squared residuals (chi^2).
    ssq_offset : ndarray, shape (N,)
        Sum of the squared offset residuals over the used lines, mm^2.
    used : ndarray of int, shape (N,)
        Lines used per row.
    status : ndarray of int, shape (N,)
        Status so far: :data:`OK` where the fit converged, else the failure.
    l, n : float
        Cube corner (mm, refractive index).
    misfit_check, scale_mm
        As :func:`solver.invert.invert_lines`.
    line_index, iterations
        Passed to the result.
    free_t : bool
        The apex was fitted (``cov_p`` is then 5x5, its last two the apex): report the mirror
        pose where it needs a smaller apex offset.
    apex_max_mm : float or None
        With a free apex, the largest apex offset expected, mm: the tilt sign is *resolved*
        (status OK) where the reported pose's apex offset is within it and the mirror pose's
        is beyond it, both by three standard deviations of the fitted apex; otherwise
        :data:`AMBIGUOUS_TILT`. None: always :data:`AMBIGUOUS_TILT`.
    border : float
        Width of the entrance face's non-transmitting border, mm (the aperture test).

    Returns
    -------
    InversionResult
    """
    p = cov_p.shape[-1]
    x, y, g = P[:, 0], P[:, 1], P[:, 2]
    theta = np.hypot(x, y)
    phi = np.arctan2(y, x)
    R = rotation_matrix_batch(phi, theta, g)
    status = np.where((status == OK) & ~aperture_open(theta, g - phi, l, n, border), NO_APERTURE,
                      status)
    dof = np.maximum(2 * used - p, 1)
    cov = _angle_covariance(x, y, theta, cov_p)
    t_cov = np.array(cov_p[:, 3:5, 3:5]) if free_t else np.zeros((len(x), 2, 2))
    residual = np.sqrt(ssq_offset / np.maximum(used, 1))
    with np.errstate(invalid="ignore"):
        p_value = chdtrc(dof, cost)
    if misfit_check:
        bad = (cost / dof > MISFIT_CHI2) & (residual > MISFIT_MIN_MM_FRACTION * scale_mm)
        status = np.where((status == OK) & bad, MISFIT, status)
    sig_theta = np.sqrt(np.maximum(cov[:, 1, 1], 0.0))
    status = np.where((status == OK) & (theta < 3.0 * sig_theta), THETA_ZERO, status)
    # Canonical angles (as angles_from_rotation(R), which the flat rows and mirrored rows use).
    pc = np.mod(phi, 2.0 * np.pi)
    pc[pc >= 2.0 * np.pi] = 0.0
    gc = canonical_gamma(g)
    redo = theta < CONVENTIONS_THETA_ZERO
    if free_t:
        # The mirror pose's centroid lies on the opposite side: its apex at t + 2 C u(phi).
        u = np.stack([np.cos(phi), np.sin(phi)], -1)
        t_mirror = t + 2.0 * centroid_radius(theta, l, n)[:, None] * u
        flip = np.linalg.norm(t_mirror, axis=1) < np.linalg.norm(t, axis=1)
        R = np.where(flip[:, None, None], _D @ R @ _RZ60 @ _D, R)
        t, t_mirror = (np.where(flip[:, None], t_mirror, t),
                       np.where(flip[:, None], t, t_mirror))
        ambiguous = np.ones(len(x), dtype=bool)
        if apex_max_mm is not None:
            margin = 3.0 * np.sqrt(np.maximum(np.trace(t_cov, axis1=1, axis2=2), 0.0))
            ambiguous = ~((np.linalg.norm(t, axis=1) <= apex_max_mm + margin)
                          & (np.linalg.norm(t_mirror, axis=1) > apex_max_mm + margin))
        status = np.where(((status == OK) | (status == THETA_ZERO)) & ambiguous,
                          AMBIGUOUS_TILT, status)
        redo |= flip
    if misfit_check:
        # Residuals beyond the lines' noise (chi-square test): valid but flagged, sigma scaled.
        excess = (np.isin(status, GOOD_STATUSES) & (p_value < RESIDUAL_ALPHA)
                  & (residual > RESIDUAL_FLOOR_FRACTION * scale_mm))
        status = np.where(excess, EXCESS_RESIDUAL, status)
        scale = np.where(excess, cost / dof, 1.0)
        cov = cov * scale[:, None, None]
        t_cov = t_cov * scale[:, None, None]
    if np.any(redo):
        pc[redo], theta[redo], gc[redo] = angles_from_rotation(R[redo])
    good = np.isin(status, GOOD_STATUSES)
    nan = np.where(good, 0.0, np.nan)
    return InversionResult(
        phi=pc + nan, theta=theta + nan, gamma=gc + nan, R=R + nan[:, None, None],
        normal=R[:, :, 2] + nan[:, None], cov=cov, t_xy=np.array(t), t_cov=t_cov,
        residual_mm=residual, chi2=cost, dof=dof, p_value=p_value, edges_used=used,
        line_index=line_index, iterations=iterations, status=status.astype(int),
    )


def _angle_covariance(x, y, theta, cov_p):
    """Covariance of ``(phi, theta, gamma)`` from that of ``(x, y, gamma, ...)``: ``K C K^T``
    with ``K`` the Jacobian of ``(phi, theta) = (atan2(y, x), hypot(x, y))``, entry by entry."""
    r2 = np.maximum(theta, 1e-150)  # r2**2 stays a normal float (no 0 / 0 at theta = 0)
    kx0, ky0 = -y / r2**2, x / r2**2  # d phi / d(x, y)
    kx1, ky1 = x / r2, y / r2  # d theta / d(x, y)
    i00, i01, i02 = cov_p[:, 0, 0], cov_p[:, 0, 1], cov_p[:, 0, 2]
    i11, i12, i22 = cov_p[:, 1, 1], cov_p[:, 1, 2], cov_p[:, 2, 2]
    cov = np.empty((len(x), 3, 3))
    cov[:, 0, 0] = kx0 * (i00 * kx0 + i01 * ky0) + ky0 * (i01 * kx0 + i11 * ky0)
    cov[:, 0, 1] = cov[:, 1, 0] = kx0 * (i00 * kx1 + i01 * ky1) + ky0 * (i01 * kx1 + i11 * ky1)
    cov[:, 1, 1] = kx1 * (i00 * kx1 + i01 * ky1) + ky1 * (i01 * kx1 + i11 * ky1)
    cov[:, 0, 2] = cov[:, 2, 0] = kx0 * i02 + ky0 * i12
    cov[:, 1, 2] = cov[:, 2, 1] = kx1 * i02 + ky1 * i12
    cov[:, 2, 2] = i22
    return cov
