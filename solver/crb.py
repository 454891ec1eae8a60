"""Cramér–Rao bound of the orientation angles for an image model.

Image model: pixel means ``mu_i = A (O c)_i(R, t) + B`` in electrons, with ``c_i`` the exact
coverage of pixel ``i`` by the forward model's polygon (:func:`solver.raster.coverage`), ``O``
the optics (a linear blur, or none), ``A`` the electrons of a fully lit pixel and ``B`` the
background; noise Poisson plus Gaussian read noise plus PRNU plus quantisation, approximated (as
usual for shot + read noise) by independent Gaussians of variance
``mu_i + sigma_read^2 + (prnu A (O c)_i)^2 + q^2 / 12``. The Fisher information
``F = sum_i (d mu_i / d p)(d mu_i / d p)^T / var_i`` is taken over the rotation vector
``omega`` (``R = exp([omega]_x) R_0``, smooth at every pose), the nuisance levels ``A`` and
``B`` and optionally the apex position ``t``. The bound on the angles is ``K F^-1 K^T``
restricted to the angles, ``K = d(phi, theta, gamma)/d omega``; the bound on the RMS geodesic
error is ``sqrt(trace cov(omega))``, on the normal's ``sqrt(trace cov(omega) - n^T cov n)``.

Two steps, so that one pose's derivatives serve many exposures: :func:`image_jacobian` (the
coverage and its central-difference derivatives, independent of light and noise) and
:func:`fisher_bound` (light, noise, optics). :func:`crb_image` chains them. Through
diffraction-limited optics (``image_jacobian(..., optics=system)``,
:mod:`solver.crb_optics`) the unit image is the solver's optical model instead of ``O c``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

from solver.conventions import angles_from_rotation
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.metrics import PHI_MIN_THETA, wrap_angle
from solver.pixel_grid import PixelGrid
from solver.raster import coverage

if TYPE_CHECKING:  # a type only: solver.optics loads scipy's interpolation
    from solver.optics import OpticalSystem

#: Central-difference step of the image derivatives, radians (``step * l`` mm for ``t``).
CRB_STEP = 1e-5
#: Central-difference step of the angles' Jacobian ``d(phi, theta, gamma) / d omega``, radians.
ANGLE_STEP = 1e-7
#: Smallest pixel variance (electrons^2): keeps dark, noise-free pixels finite.
MIN_VARIANCE = 1e-9

#: The optics of :func:`fisher_bound`: None (none), a Gaussian sigma in pixels, an odd square
#: kernel (sum 1) or a linear operator on an image.
Optics = float | NDArray[np.float64] | Callable[[NDArray[np.float64]], NDArray[np.float64]] | None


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
    rotation : ndarray, shape (3, 3), optional
        The pose (for :attr:`normal_rms` and :meth:`sigmas`).
    """

    cov_angles: NDArray[np.float64]
    cov_rotvec: NDArray[np.float64]
    fisher: NDArray[np.float64]
    rotation: NDArray[np.float64] | None = None

    @property
    def sigma_angles(self) -> NDArray[np.float64]:
        """Bounds of the standard deviations of ``(phi, theta, gamma)``, radians."""
        return np.sqrt(np.diag(self.cov_angles))

    @property
    def geodesic_rms(self) -> float:
        """Bound of the RMS geodesic error of an unbiased estimator, radians."""
        return float(np.sqrt(np.trace(self.cov_rotvec)))

    @property
    def normal_rms(self) -> float:
        """Bound of the RMS error of the entrance normal ``R z``, radians.

        Only rotations about axes normal to ``n`` move it: ``trace(C) - n^T C n``.
        """
        if self.rotation is None:
            raise ValueError("the normal's bound needs the pose (CRBResult.rotation)")
        n = np.asarray(self.rotation, float)[:, 2]
        c = self.cov_rotvec
        return float(np.sqrt(max(np.trace(c) - n @ c @ n, 0.0)))

    def sigmas(self) -> dict[str, float]:
        """The bounds scored like errors (radians): per angle, geodesic and normal.

        Returns
        -------
        dict
            ``phi`` (NaN where the true tilt is below 1 degree, where its error is not scored),
            ``theta``, ``gamma``, ``geodesic``, ``normal``.
        """
        if self.rotation is None:
            raise ValueError("the scored bounds need the pose (CRBResult.rotation)")
        theta = float(angles_from_rotation(self.rotation)[1])
        sig = np.sqrt(np.maximum(np.diag(self.cov_angles), 0.0))
        return {
            "phi": float(sig[0]) if theta >= PHI_MIN_THETA else float("nan"),
            "theta": float(sig[1]),
            "gamma": float(sig[2]),
            "geodesic": self.geodesic_rms,
            "normal": self.normal_rms,
        }


@dataclass(frozen=True)
class ImageJacobian:
    """Coverage of one pose and its derivatives, for unit light (no optics, no background).

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        The pose.
    coverage : ndarray, shape (H, W)
        Pixel coverage (0..1), which is ``d mu / d A``.
    d_rotvec : ndarray, shape (3, H, W)
        ``d coverage / d omega_k``, per radian.
    d_translation : ndarray, shape (2, H, W), or None
        ``d coverage / d t_k``, per mm (None where not computed).
    """

    rotation: NDArray[np.float64]
    coverage: NDArray[np.float64]
    d_rotvec: NDArray[np.float64]
    d_translation: NDArray[np.float64] | None = None

    def images(self, translation: bool = False) -> list[NDArray[np.float64]]:
        """``[coverage, d/d omega_0..2 (, d/d t_x, d/d t_y)]``, the images the optics act on."""
        out = [self.coverage, *self.d_rotvec]
        if translation:
            if self.d_translation is None:
                raise ValueError("the Jacobian has no translation derivatives "
                                 "(image_jacobian(..., translation=True))")
            out += list(self.d_translation)
        return out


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


def _small_rotations(step: float) -> NDArray[np.float64]:
    """``exp([+-step e_k]_x)`` for k = 0, 1, 2: shape (2, 3, 3, 3), [sign, k]."""
    w = step * np.eye(3)
    return np.stack([Rotation.from_rotvec(w).as_matrix(), Rotation.from_rotvec(-w).as_matrix()])


def image_jacobian(
    R: ArrayLike,
    grid: PixelGrid,
    cube: CubeCorner | None = None,
    t_xy: ArrayLike | None = None,
    translation: bool = False,
    step: float = CRB_STEP,
    optics: OpticalSystem | None = None,
    ghost_phase: float | None = None,
) -> ImageJacobian:
    """Coverage of a pose and its central-difference derivatives.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        The pose.
    grid : PixelGrid
    cube : CubeCorner, optional
    t_xy : array_like, shape (2,), optional
        Apex position, mm (default 0).
    translation : bool
        Also differentiate along the apex position ``t``.
    step : float
        Step, radians (and ``step * l`` mm for ``t``).
    optics : OpticalSystem, optional
        Image through these optics instead of box pixels:
        :func:`solver.crb_optics.optics_image_jacobian` (then ``fisher_bound(blur=None)``).
    ghost_phase : float, optional
        With coherent ``optics``: the ghost field's phase (rad) relative to the primary's
        (:func:`solver.crb_optics.optics_image_jacobian`).

    Returns
    -------
    ImageJacobian
        Independent of light and noise: reusable across exposures.
    """
    if optics is not None:
        from solver.crb_optics import optics_image_jacobian

        return optics_image_jacobian(R, grid, cube, optics, t_xy, translation, step,
                                     ghost_phase=ghost_phase)
    cube = cube or CubeCorner()
    return jacobian_of(lambda Rk, t: image_mean(Rk, cube, grid, 1.0, 0.0, t), R, cube.l, t_xy,
                       translation, step)


def jacobian_of(unit: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]],
                R: ArrayLike, l_mm: float, t_xy: ArrayLike | None = None,  # noqa: E741
                translation: bool = False, step: float = CRB_STEP) -> ImageJacobian:
    """The :class:`ImageJacobian` of any unit-image model ``unit(R, t_xy)``: the image at the
    pose and its central differences along the rotation vector (step ``step`` rad) and, with
    ``translation``, along the apex position (step ``step * l_mm`` mm)."""
    R = np.asarray(R, float)
    t0 = np.zeros(2) if t_xy is None else np.asarray(t_xy, float)
    plus, minus = _small_rotations(step)
    d_w = np.stack([(unit(plus[k] @ R, t0) - unit(minus[k] @ R, t0)) / (2.0 * step)
                    for k in range(3)])
    d_t = None
    if translation:
        dt = step * l_mm
        e = dt * np.eye(2)
        d_t = np.stack([(unit(R, t0 + e[k]) - unit(R, t0 - e[k])) / (2.0 * dt)
                        for k in range(2)])
    return ImageJacobian(R, unit(R, t0), d_w, d_t)


def angle_jacobian(R: ArrayLike, h: float = ANGLE_STEP) -> NDArray[np.float64]:
    """``d(phi, theta, gamma) / d omega`` at ``R`` by central differences, shape (3, 3).

    ``phi`` is wrapped modulo 360 degrees and ``gamma`` modulo 120 degrees.
    """
    R = np.asarray(R, float)
    plus, minus = _small_rotations(h)
    K = np.zeros((3, 3))
    for k in range(3):
        d = (np.array(angles_from_rotation(plus[k] @ R))
             - np.array(angles_from_rotation(minus[k] @ R)))
        d[0] = wrap_angle(d[0])
        d[2] = wrap_angle(d[2], 2.0 * np.pi / 3.0)
        K[:, k] = d / (2.0 * h)
    return K


def optics_operator(optics: Optics) -> Callable[[NDArray[np.float64]], NDArray[np.float64]] | None:
    """The linear image operator of an optics description, or None for no optics.

    Parameters
    ----------
    optics : None, float, ndarray or callable
        None or 0: no blur. A float: a Gaussian PSF of that standard deviation in pixels,
        sampled at integer offsets, truncated at ``max(1, ceil(4 sigma))`` pixels and normalised
        (the sensor's Gaussian PSF). An odd square 2-D kernel (sum 1): convolved by FFT. A
        callable: applied as it is; it must be linear (it acts on the derivative images).
        Edges are extended by half-sample mirror reflection, as in the sensor.

    Returns
    -------
    callable or None
    """
    if optics is None:
        return None
    if callable(optics):
        return optics
    kernel = np.asarray(optics, float)
    if kernel.ndim == 0:
        sigma = float(kernel)
        if sigma == 0.0:
            return None
        if not (np.isfinite(sigma) and sigma > 0):
            raise ValueError(f"the blur sigma must be >= 0 pixels, got {sigma!r}")
        from scipy.ndimage import gaussian_filter

        radius = max(1, int(np.ceil(4.0 * sigma)))
        return lambda im: gaussian_filter(np.asarray(im, float), sigma, mode="reflect",
                                          radius=radius)
    if kernel.ndim != 2 or kernel.shape[0] != kernel.shape[1] or kernel.shape[0] % 2 != 1:
        raise ValueError(f"a PSF kernel must be an odd square 2-D array, got {kernel.shape}")
    from scipy.signal import fftconvolve

    r = kernel.shape[0] // 2
    return lambda im: fftconvolve(np.pad(np.asarray(im, float), r, mode="symmetric"), kernel,
                                  mode="valid")


def fisher_bound(
    jacobian: ImageJacobian,
    bright_e: float,
    read_e: float = 0.0,
    dark_e: float = 0.0,
    prnu: float = 0.0,
    quant_e: float = 0.0,
    blur: Optics = None,
    free_translation: bool = False,
) -> CRBResult:
    """Cramér–Rao bound of one pose from its image Jacobian, light, noise and optics.

    Parameters
    ----------
    jacobian : ImageJacobian
        From :func:`image_jacobian`.
    bright_e : float
        Electrons of a fully lit pixel (> 0).
    read_e : float
        Signal-independent noise (read noise, DSNU), electrons RMS.
    dark_e : float
        Background electrons per pixel (its shot noise counts).
    prnu : float
        Photo-response non-uniformity, a fraction of the signal (0.01 = 1 %).
    quant_e : float
        Quantisation step (electrons per DN); variance ``quant_e^2 / 12``.
    blur : None, float, ndarray or callable
        The optics, see :func:`optics_operator` (a Gaussian sigma in pixels, a kernel, a
        linear operator); applied to the coverage and its derivatives.
    free_translation : bool
        Treat the apex position ``t`` as an unknown nuisance (needs the Jacobian's translation
        derivatives), as the solver does by default; False treats it as known, as the solver
        does with ``--apex-on-axis``.

    Returns
    -------
    CRBResult
        Over ``(omega, A, B[, t])``, levels ``A`` and ``B`` as nuisance parameters.
    """
    images = jacobian.images(free_translation)
    op = optics_operator(blur)
    if op is not None:
        images = [op(im) for im in images]
    c = images[0]
    signal = bright_e * c
    var = signal + dark_e + read_e**2 + (prnu * signal) ** 2 + quant_e**2 / 12.0
    w = 1.0 / np.maximum(var, MIN_VARIANCE).ravel()
    D = np.stack([bright_e * d.ravel() for d in images[1:4]] + [c.ravel(), np.ones(c.size)]
                 + [bright_e * d.ravel() for d in images[4:]])
    F = (D * w[None, :]) @ D.T
    cov_w = np.linalg.inv(F)[:3, :3]
    K = angle_jacobian(jacobian.rotation)
    return CRBResult(K @ cov_w @ K.T, cov_w, F, jacobian.rotation)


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
    step: float = CRB_STEP,
) -> CRBResult:
    """Cramér–Rao bound of the angles of one pose imaged on ``grid`` (no PRNU, no blur).

    :func:`image_jacobian` then :func:`fisher_bound`.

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
        Treat ``t`` as unknown (nuisance), as the solver does by default; False treats it as
        known, as the solver does with ``--apex-on-axis``.
    step : float
        Central-difference step, radians (and ``step * l`` mm for ``t``).

    Returns
    -------
    CRBResult
    """
    jac = image_jacobian(R, grid, cube, t_xy, translation=free_translation, step=step)
    return fisher_bound(jac, bright_e, read_e=read_noise_e, dark_e=dark_e, quant_e=quant_step_e,
                        free_translation=free_translation)
