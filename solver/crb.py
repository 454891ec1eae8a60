"""Cramér–Rao bound of the orientation angles for an image model.

Image model: pixel means ``mu_i = A c_i(R, t) + B`` in electrons, with ``c_i`` the exact
coverage of pixel ``i`` by the forward model's polygon (:func:`solver.raster.coverage`),
``A`` the electrons of a fully lit pixel and ``B`` the background; noise Poisson plus
Gaussian read noise plus quantisation, approximated (as usual for shot + read noise) by
independent Gaussians of variance ``mu_i + sigma_read^2 + q^2 / 12``. The Fisher information
``F = sum_i (d mu_i / d p)(d mu_i / d p)^T / var_i`` is taken over the rotation vector
``omega`` (``R = exp([omega]_x) R_0``, smooth at every pose), the nuisance levels ``A`` and
``B`` and optionally the apex position ``t``; derivatives by central differences. The bound
on the angles is ``K F^-1 K^T`` restricted to the angles, ``K = d(phi, theta, gamma)/d omega``;
the bound on the RMS geodesic error is ``sqrt(trace cov(omega))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import angles_from_rotation
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.metrics import wrap_angle
from solver.pixel_grid import PixelGrid
from solver.raster import coverage


@dataclass(frozen=True)
class CRBResult:
    """The bound for one pose.

    Attributes
    ----------
    cov_angles : ndarray, shape (3, 3)
        Lower bound of the covariance of ``(phi, theta, gamma)``, rad^2.
    cov_rotvec : ndarray, shape (3, 3)
        Lower bound of the covariance of the rotation-vector error, rad^2.
    fisher : ndarray
        Fisher matrix over ``(omega, A, B[, t_x, t_y])``.
    """

    cov_angles: NDArray[np.float64]
    cov_rotvec: NDArray[np.float64]
    fisher: NDArray[np.float64]

    @property
    def sigma_angles(self) -> NDArray[np.float64]:
        """Bounds of the standard deviations of ``(phi, theta, gamma)``, radians."""
        return np.sqrt(np.diag(self.cov_angles))

    @property
    def geodesic_rms(self) -> float:
        """Bound of the RMS geodesic error of an unbiased estimator, radians."""
        return float(np.sqrt(np.trace(self.cov_rotvec)))


def rotvec_matrix(omega: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix ``exp([omega]_x)`` (Rodrigues), shape (3, 3)."""
    w = np.asarray(omega, float)
    a = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(a) / a * K + (1.0 - np.cos(a)) / (a * a) * (K @ K)


def image_mean(
    R: ArrayLike,
    cube: CubeCorner,
    grid: PixelGrid,
    bright: float,
    background: float = 0.0,
    t_xy: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Noise-free image ``bright * coverage + background`` of a pose, shape (H, W)."""
    poly = returned_polygon(R, cube, t_xy)
    cov = coverage(poly.vertices, grid.width, grid.height, grid.pixel_mm,
                   (grid.center_x, grid.center_y))
    return bright * cov + background


def crb_image(
    R: ArrayLike,
    grid: PixelGrid,
    bright_e: float,
    cube: CubeCorner | None = None,
    dark_e: float = 0.0,
    read_noise_e: float = 0.0,
    quant_step_e: float = 0.0,
    t_xy: ArrayLike | None = None,
    free_translation: bool = False,
    step: float = 1e-5,
) -> CRBResult:
    """Cramér–Rao bound of the angles of one pose imaged on ``grid``.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        True pose.
    grid : PixelGrid
    bright_e : float
        Electrons of a fully lit pixel (> 0).
    cube : CubeCorner, optional
    dark_e : float
        Background electrons per pixel.
    read_noise_e : float
        Read noise, electrons RMS.
    quant_step_e : float
        Quantisation step (the gain, electrons per DN).
    t_xy : array_like, shape (2,), optional
        Apex position, mm (default 0).
    free_translation : bool
        Treat ``t`` as unknown (nuisance); the default treats it as known, as the solver does.
    step : float
        Central-difference step, radians (and ``step * l`` mm for ``t``).

    Returns
    -------
    CRBResult
    """
    cube = cube or CubeCorner()
    R = np.asarray(R, float)
    t0 = np.zeros(2) if t_xy is None else np.asarray(t_xy, float)
    cov0 = image_mean(R, cube, grid, 1.0, 0.0, t0)
    derivs = []
    for k in range(3):
        w = np.zeros(3)
        w[k] = step
        cp = image_mean(rotvec_matrix(w) @ R, cube, grid, 1.0, 0.0, t0)
        cm = image_mean(rotvec_matrix(-w) @ R, cube, grid, 1.0, 0.0, t0)
        derivs.append(bright_e * (cp - cm) / (2.0 * step))
    derivs.append(cov0)  # d mu / d A
    derivs.append(np.ones_like(cov0))  # d mu / d B
    if free_translation:
        dt = step * cube.l
        for k in range(2):
            e = np.zeros(2)
            e[k] = dt
            cp = image_mean(R, cube, grid, 1.0, 0.0, t0 + e)
            cm = image_mean(R, cube, grid, 1.0, 0.0, t0 - e)
            derivs.append(bright_e * (cp - cm) / (2.0 * dt))
    mu = bright_e * cov0 + dark_e
    var = np.maximum(mu + read_noise_e**2 + quant_step_e**2 / 12.0, 1e-9)
    D = np.stack([d.ravel() for d in derivs], 0)
    Fm = (D / var.ravel()[None, :]) @ D.T
    inv = np.linalg.inv(Fm)
    cov_w = inv[:3, :3]
    # Jacobian of the canonical angles w.r.t. omega.
    K = np.zeros((3, 3))
    h = 1e-7
    for k in range(3):
        w = np.zeros(3)
        w[k] = h
        ap = np.array(angles_from_rotation(rotvec_matrix(w) @ R))
        am = np.array(angles_from_rotation(rotvec_matrix(-w) @ R))
        d = ap - am
        d[0] = wrap_angle(d[0])
        d[2] = wrap_angle(d[2], 2.0 * np.pi / 3.0)
        K[:, k] = d / (2.0 * h)
    return CRBResult(K @ cov_w @ K.T, cov_w, Fm)
