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
image as in the fit: ``H  (H + s)`` at the relative level ``g``, with ``s`` and ``g`` of each
differenced pose. Coherent light: the ghost's field ``sqrt(g) exp(i phi) E_G`` interferes
with the primary's, ``phi`` the render's ghost phase (the label's ``ghost_phase_rad``), held
fixed across the differenced poses as the fit holds its free amplitude; without it
``phi = pi / 2``, which in focus (real fields) is the ghost's intensity added, the mean over
the phase. The defocused fields (:mod:`solver.imagefit.defocus_coherent`) are complex, so
the phase then matters. One :class:`~solver.imagefit.model.OpticalModel` on the whole grid
serves all seven images.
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
    ghost_phase: float | None = None,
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
        The optics. With ``defocus`` the image has the tilted face's depth as the solver
        models it (:mod:`solver.imagefit.defocus`, :mod:`solver.imagefit.defocus_coherent`).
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
        Include the first ghost return (the renderer's images have it); never for a hollow
        corner, which has no entrance face (its Fresnel level at n = 1 is 0 / 0).
    ghost_phase : float, optional
        Coherent light: the ghost field's phase relative to the primary's, rad (module
        docstring; default ``pi / 2``).

    Returns
    -------
    ImageJacobian
        ``coverage`` holds the unit image (the mean of a pixel at unit light, 0..~1).
    """
    cube = cube or CubeCorner()
    ghost = ghost and not cube.hollow
    phase = 0.5 * np.pi if ghost_phase is None else float(ghost_phase)
    depth = None
    if system.defocus:
        angle0, offset0 = lines_of_polygon(returned_polygon(R, cube, t_xy).vertices)
        depth = face_defocus(angle0, offset0, R, cube, system, t_xy)
    # Clipped to its window (a no-op for a polygon inside it): a polygon cut by the frame
    # reaches past it, and its periodic copies would overlap the frame.
    model = OpticalModel(grid, (0, 0, grid.width, grid.height), optics_transfer(system),
                         system.cutoff, system.coherent, system.fill_factor, pad_px,
                         defocus=depth, clip=True)

    def unit(Rk: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
        angle, offset = lines_of_polygon(returned_polygon(Rk, cube, t).vertices)
        weight = 0.0
        model.ghost_shift = None
        if ghost:
            gh = first_ghost(Rk, cube)
            model.ghost_shift = gh.shift
            weight = gh.level
            if system.coherent:
                c = np.sqrt(gh.level) * np.exp(1j * phase)
                # In focus (u, v) = (Re c, (Im c)^2); defocused (u, w) = (Re c, Im c).
                weight = (c.real, c.imag if depth is not None else c.imag ** 2)
        return model.unit_image(angle, offset, ghost=weight)

    return jacobian_of(unit, R, cube.l, t_xy, translation, step)
