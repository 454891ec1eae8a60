"""The image Jacobian of :mod:`solver.crb` through diffraction-limited optics.

The unit image is the :class:`solver.imagefit.model.OpticalModel` image of the forward model's
polygon through an :class:`solver.optics.OpticalSystem` (pixel fill factor included; the
tilted face's defocus with ``system.defocus`` for incoherent light): the
noise-free mean the solver's whole-polygon fit assumes. Its derivatives along the rotation
vector (and optionally the apex position) are central differences of that mean, as in
:func:`solver.crb.image_jacobian`. For coherent light the image is not linear in the coverage,
but the Fisher information needs only the mean and its derivatives, so the same
:func:`solver.crb.fisher_bound` (with ``blur=None``: the optics are already in the image)
gives the bound.

The first ghost return of the uncoated entrance face (:mod:`solver.imagefit.ghost`) is in the
image as in the fit: ``H  (H + s)`` at the relative level ``g`` (coherent: the field
intensity added, as the renders do), with ``s`` and ``g`` of each differenced pose. One
:class:`~solver.imagefit.model.OpticalModel` on the whole grid serves all seven images.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.crb import CRB_STEP, ImageJacobian, jacobian_of
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.defocus import face_defocus
from solver.imagefit.ghost import first_ghost
from solver.imagefit.lines import lines_of_polygon
from solver.imagefit.model import OpticalModel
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
    ghost: bool = True,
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
        The optics. With ``defocus`` (incoherent light) the image has the tilted face's depth
        as the solver models it (:mod:`solver.imagefit.defocus`); coherent light in focus.
    t_xy : array_like, shape (2,), optional
        Apex position, mm (default 0).
    translation : bool
        Also differentiate along the apex position ``t``.
    step : float
        Step, radians (and ``step * l`` mm for ``t``).
    pad_px : int, optional
        Padding of the model's periodic window, pixels (default
        :data:`solver.imagefit.model.PAD_PX`).
    ghost : bool
        Include the first ghost return (the renderer's images have it).

    Returns
    -------
    ImageJacobian
        ``coverage`` holds the unit image (the mean of a pixel at unit light, 0..~1).
    """
    cube = cube or CubeCorner()
    depth = None
    if system.defocus and not system.coherent:
        angle0, offset0 = lines_of_polygon(returned_polygon(R, cube, t_xy).vertices)
        depth = face_defocus(angle0, offset0, R, cube, system, t_xy)
    model = OpticalModel(grid, (0, 0, grid.width, grid.height), optics_transfer(system),
                         system.cutoff, system.coherent, system.fill_factor, pad_px,
                         defocus=depth)

    def unit(Rk: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
        angle, offset = lines_of_polygon(returned_polygon(Rk, cube, t).vertices)
        weight = 0.0
        model.ghost_shift = None
        if ghost:
            gh = first_ghost(Rk, cube)
            model.ghost_shift = gh.shift
            weight = (0.0, gh.level) if system.coherent else gh.level
        return model.unit_image(angle, offset, ghost=weight)

    return jacobian_of(unit, R, cube.l, t_xy, translation, step)
