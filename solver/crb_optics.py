"""The image Jacobian of :mod:`solver.crb` through diffraction-limited optics.

The unit image is :func:`solver.imagefit.model.model_image` of the forward model's polygon
through an :class:`solver.optics.OpticalSystem` (in focus; pixel fill factor included): the
noise-free mean the solver's whole-polygon fit assumes. Its derivatives along the rotation
vector (and optionally the apex position) are central differences of that mean, as in
:func:`solver.crb.image_jacobian`. For coherent light the image is not linear in the coverage,
but the Fisher information needs only the mean and its derivatives, so the same
:func:`solver.crb.fisher_bound` (with ``blur=None``: the optics are already in the image)
gives the bound.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.crb import CRB_STEP, ImageJacobian, jacobian_of
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.model import model_image
from solver.optics import OpticalSystem, optics_transfer
from solver.pixel_grid import PixelGrid


def optics_image_jacobian(
    R: ArrayLike,
    grid: PixelGrid,
    cube: CubeCorner | None,
    system: OpticalSystem,
    t_xy: ArrayLike | None = None,
    translation: bool = False,
    step: float = CRB_STEP,
    pad_px: int | None = None,
) -> ImageJacobian:
    """Unit image of a pose through ``system`` and its central-difference derivatives.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        The pose.
    grid : PixelGrid
    cube : CubeCorner or None
        None: the default cube.
    system : OpticalSystem
        The optics, taken in focus (its ``defocus`` is not modelled, as in the solver).
    t_xy : array_like, shape (2,), optional
        Apex position, mm (default 0).
    translation : bool
        Also differentiate along the apex position ``t``.
    step : float
        Step, radians (and ``step * l`` mm for ``t``).
    pad_px : int, optional
        Padding of the model's periodic window, pixels (default
        :data:`solver.imagefit.model.PAD_PX`).

    Returns
    -------
    ImageJacobian
        ``coverage`` holds the unit image (the mean of a pixel at unit light, 0..~1).
    """
    cube = cube or CubeCorner()
    transfer = optics_transfer(system)

    def unit(Rk: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
        vertices = returned_polygon(Rk, cube, t).vertices
        return model_image(vertices, grid, transfer, system.cutoff, coherent=system.coherent,
                           fill=system.fill_factor, pad_px=pad_px)

    return jacobian_of(unit, R, cube.l, t_xy, translation, step)
