"""Cramér–Rao bound of the observable angles of a cut corner (round, hex; docs/cube_corners.md).

The image model is :mod:`solver.crb`'s, ``mu_i = A c_i + B`` electrons with Gaussian noise of
variance ``mu_i + sigma_read^2 + (prnu A c_i)^2 + q^2 / 12`` (PRNU 0 unless given), where
``c_i`` is now the exact coverage of the exact forward model's region less its dark bands
(:func:`solver.outline.model.unit_image`, the model the solver fits). The parameters are the
angles themselves, ``(phi, theta)`` and, where the image depends on it, ``gamma``
(:func:`solver.crb.crb_image` works on the rotation vector, whose Fisher matrix is singular
for a round cut without dark lines: its outline is the same at every roll), the levels ``A``,
``B`` and optionally the apex position ``t``.

Through diffraction-limited incoherent optics (``system``) the unit image is instead the
frame's image of :class:`solver.outline.optics.OpticsFrame` (the coverage on the renderer's
finer grid through the OTF with the tilted face's defocus, pixel-integrated, with the first
ghost return): the model the solver fits then. Every pixel of the frame has derivatives
(the light's tails); the apex derivatives are the spectrum's (exact, no differences).

Geometric image: only pixels the pose can move have derivatives: those the region's or a
band's boundary crosses (and their neighbours); every other pixel is fully lit or dark and
informs the levels alone, in closed form. Derivatives are central differences (steps as
:mod:`solver.crb`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import angles_from_rotation, rotation_matrix
from solver.crb import CRB_STEP, MIN_VARIANCE
from solver.cube_corner import CubeCorner
from solver.forward_lines import dark_lines
from solver.metrics import PHI_MIN_THETA
from solver.outline.model import SparsePixels, roll_observable, unit_image
from solver.pixel_grid import PixelGrid


@dataclass(frozen=True)
class CutCRB:
    """The bound for one pose of a cut corner.

    Attributes
    ----------
    sigma : ndarray (3,)
        Bounds of the standard deviations of ``(phi, theta, gamma)``, radians; ``gamma`` NaN
        where the image does not depend on the roll, ``phi`` NaN below 1 degree of tilt.
    cov : ndarray (k, k)
        Bound of the covariance of the observable angles, in the order of ``observable``.
    observable : tuple of str
        The angles the bound covers.
    sigma_t : ndarray (2,) or None
        Bounds of the apex position's standard deviations, mm (with ``free_translation``).
    fisher : ndarray
        Fisher matrix over ``(angles, A, B[, t_x, t_y])``.
    """

    sigma: NDArray[np.float64]
    cov: NDArray[np.float64]
    observable: tuple[str, ...]
    sigma_t: NDArray[np.float64] | None
    fisher: NDArray[np.float64]


def image_depends_on_roll(cube: CubeCorner) -> bool:
    """Whether the image changes with the roll: a round cut round the apex has a symmetric
    outline, so only its dark bands (a chamfer) depend on it."""
    return roll_observable(cube) or cube.chamfer_mm > 0


def moving_pixels(R: ArrayLike, cube: CubeCorner, grid: PixelGrid,
                  t_xy: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
    """``(moving (H, W) bool, coverage (H, W))``: the pixels a boundary crosses, with a pixel
    round them, and the coverage of the whole grid."""
    full = SparsePixels.of_mask(grid, np.ones((grid.height, grid.width), bool))
    t = np.zeros(2) if t_xy is None else np.asarray(t_xy, float)
    cov = np.zeros((grid.height, grid.width))
    cov[full.v, full.u] = unit_image(R, t, cube, full)
    partial = (cov > 1e-12) & (cov < 1.0 - 1e-12)
    if cube.chamfer_mm > 0:  # a band's edge through a pixel wholly inside the region
        c = full.centers
        reach = grid.pixel_mm / np.sqrt(2.0)
        for d in dark_lines(R, cube, t):
            dist = np.abs(c @ d.normal - d.offset)
            near = (np.abs(dist - d.half_width) <= reach).reshape(grid.height, grid.width)
            partial |= near
    moving = cv2.dilate(partial.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return moving, cov


def crb_cut(R: ArrayLike, grid: PixelGrid, bright_e: float, cube: CubeCorner,
            dark_e: float = 0.0, read_noise_e: float = 0.0, quant_step_e: float = 0.0,
            t_xy: ArrayLike | None = None, free_translation: bool = False,
            step: float = CRB_STEP, system=None, prnu: float = 0.0) -> CutCRB:
    """Cramér–Rao bound of the observable angles of ``cube`` at ``R`` imaged on ``grid``.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        True pose.
    grid : PixelGrid
    bright_e : float
        Electrons of a fully lit pixel (> 0).
    cube : CubeCorner
    dark_e, read_noise_e, quant_step_e : float
        Background electrons per pixel, read noise (electrons RMS), quantisation step
        (electrons per DN).
    t_xy : array_like, shape (2,), optional
        Apex position, mm (default 0).
    free_translation : bool
        Treat ``t`` as unknown, as the solver does by default.
    step : float
        Central-difference step, radians (and ``step * l`` mm for ``t``).
    system : solver.optics.OpticalSystem, optional
        Incoherent diffraction-limited optics (None: the geometric image).
    prnu : float
        Photo-response non-uniformity, a fraction of the signal (variance ``(prnu mu)^2``, as
        :func:`solver.crb.fisher_bound`'s; default 0).

    Returns
    -------
    CutCRB
    """
    R = np.asarray(R, float)
    t0 = np.zeros(2) if t_xy is None else np.asarray(t_xy, float)
    angles = np.array(angles_from_rotation(R))
    names = ("phi", "theta", "gamma") if image_depends_on_roll(cube) else ("phi", "theta")
    if system is not None:
        return _crb_optics(R, grid, bright_e, cube, dark_e, read_noise_e, quant_step_e, t0,
                           free_translation, step, system, angles, names, prnu)
    moving, cov = moving_pixels(R, cube, grid, t0)
    pix = SparsePixels.of_mask(grid, moving)

    def unit(a: NDArray, t: NDArray) -> NDArray:
        return unit_image(rotation_matrix(*a), t, cube, pix)

    c = cov[pix.v, pix.u]
    cols = []
    for k in range(len(names)):
        e = np.zeros(3)
        e[k] = step
        cols.append(bright_e * (unit(angles + e, t0) - unit(angles - e, t0)) / (2 * step))
    cols += [c, np.ones_like(c)]
    if free_translation:
        dt = step * cube.l
        for k in range(2):
            e = np.zeros(2)
            e[k] = dt
            cols.append(bright_e * (unit(angles, t0 + e) - unit(angles, t0 - e)) / (2 * dt))
    D = np.stack(cols)
    noise = dark_e + read_noise_e ** 2 + quant_step_e ** 2 / 12.0
    w = 1.0 / np.maximum(bright_e * c + noise + (prnu * bright_e * c) ** 2, MIN_VARIANCE)
    F = (D * w[None, :]) @ D.T
    # The pixels that do not move: fully lit (c = 1) or dark (c = 0), levels only.
    rest = ~moving
    n_lit = float(np.sum(rest & (cov > 0.5)))
    n_dark = float(np.sum(rest & (cov <= 0.5)))
    ia, ib = len(names), len(names) + 1
    w_lit = 1.0 / max(bright_e + noise + (prnu * bright_e) ** 2, MIN_VARIANCE)
    w_dark = 1.0 / max(noise, MIN_VARIANCE)
    F[ia, ia] += n_lit * w_lit
    F[ia, ib] += n_lit * w_lit
    F[ib, ia] += n_lit * w_lit
    F[ib, ib] += n_lit * w_lit + n_dark * w_dark
    return _bound(F, names, angles, free_translation)


def _bound(F: NDArray, names: tuple[str, ...], angles: NDArray,
           free_translation: bool) -> CutCRB:
    """The :class:`CutCRB` of the Fisher matrix ``F`` over ``(angles, A, B[, t])``."""
    inv = np.linalg.inv(F)
    k = len(names)
    cov_a = inv[:k, :k]
    sigma = np.full(3, np.nan)
    sigma[:k] = np.sqrt(np.maximum(np.diag(cov_a), 0.0))
    if angles[1] < PHI_MIN_THETA:
        sigma[0] = np.nan
    sig_t = np.sqrt(np.maximum(np.diag(inv[k + 2:, k + 2:]), 0.0)) if free_translation else None
    return CutCRB(sigma, cov_a, names, sig_t, F)


def _crb_optics(R, grid, bright_e, cube, dark_e, read_noise_e, quant_step_e, t0,
                free_translation, step, system, angles, names, prnu=0.0) -> CutCRB:
    """:func:`crb_cut` through ``system``: every pixel of the frame, the optics' unit image."""
    from solver.outline.optics import OpticsFrame

    frame = OpticsFrame(grid, cube, system, R, t0)

    def unit(a: NDArray) -> NDArray:
        return frame.unit_image(rotation_matrix(*a), t0).ravel()

    spec = frame.spectrum(R, t0)
    c = frame.image(spec).ravel()
    cols = []
    for k in range(len(names)):
        e = np.zeros(3)
        e[k] = step
        cols.append(bright_e * (unit(angles + e) - unit(angles - e)) / (2 * step))
    cols += [c, np.ones_like(c)]
    if free_translation:
        cols += [bright_e * frame.image(spec, derivative=k).ravel() for k in range(2)]
    D = np.stack(cols)
    noise = dark_e + read_noise_e ** 2 + quant_step_e ** 2 / 12.0
    signal = bright_e * np.maximum(c, 0.0)
    w = 1.0 / np.maximum(signal + noise + (prnu * signal) ** 2, MIN_VARIANCE)
    return _bound((D * w[None, :]) @ D.T, names, angles, free_translation)
