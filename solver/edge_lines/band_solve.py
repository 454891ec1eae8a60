"""Orientation from the measured dark bands: their centre lines are the three edge lines.

The three bands (:mod:`solver.edge_lines.bands`) come unlabelled, by increasing normal angle.
The edges' lines taken in one rotational sense are ``(e_0, e_1, e_2)`` up to a cyclic shift
(the 120-degree symmetry), in the other sense a reflection of it; which sense depends on the
pose, so both orders go to the refraction-corrected solver
(:func:`solver.edge_lines.solve.roots_batch`) and, as :mod:`solver.edge_lines.polygon` does,
the root whose polygon centroid (apex on the optical axis) is nearest the measured centroid
(the bands' common point) is the estimate; the least-squares minima the bands' angle noise
allows stand beside the roots (:func:`solver.edge_lines.solve.noisy_roots`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.edge_lines.bands import BandMeasurement, measure_bands
from solver.edge_lines.polygon import nearest_centroid_root
from solver.edge_lines.solve import noisy_roots, roots_batch
from solver.errors import SolverError
from solver.forward_lines import dark_lines

if TYPE_CHECKING:
    from solver.solve import SolveOptions


def solve_band_lines(line_angles: ArrayLike, centroid: ArrayLike, cube: CubeCorner,
                     t_xy: ArrayLike = (0.0, 0.0), variances: ArrayLike | None = None
                     ) -> tuple[float, float, float, NDArray[np.float64]]:
    """The pose whose edge lines have these directions, picked by the centroid.

    Parameters
    ----------
    line_angles : array_like, shape (3,)
        Directions of the three lines (radians, modulo pi), any order.
    centroid : array_like, shape (2,)
        Measured centroid (the lines' common point), mm.
    cube : CubeCorner
    t_xy : array_like, shape (2,)
        Apex position, mm.
    variances : array_like, shape (3,), optional
        The angles' variances (radians^2, independent bands): with them the least-squares
        minima their noise allows stand beside the roots
        (:func:`solver.edge_lines.solve.noisy_roots`), for lines past a fold.

    Returns
    -------
    phi, theta, gamma : float
        Canonical angles, radians.
    R : ndarray, shape (3, 3)

    Raises
    ------
    SolverError
        No root in the domain.
    """
    a = np.asarray(line_angles, float).ravel()
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise SolverError(f"need three finite band angles, got {a.tolist()}")
    rows = np.stack([a, a[::-1]])
    if variances is None:
        roots = roots_batch(rows, cube.n)
    else:
        v = np.asarray(variances, float).ravel()
        roots = [noisy_roots(a, np.diag(v), cube.n), noisy_roots(a[::-1], np.diag(v[::-1]),
                                                                 cube.n)]
    Rs = [r.R for r in roots if len(r.R)]
    if not Rs:
        raise SolverError("no orientation in the domain has these dark bands")
    return nearest_centroid_root(np.concatenate(Rs), centroid, cube, t_xy)


def solve_bands(bm: BandMeasurement, cube: CubeCorner, t_xy: ArrayLike = (0.0, 0.0)
                ) -> tuple[float, float, float, NDArray[np.float64]]:
    """:func:`solve_band_lines` on measured bands (``solve --method edge-lines --lines
    bands``)."""
    return solve_band_lines(bm.line_angles, bm.centroid, cube, t_xy,
                            [b.cov[0, 0] for b in bm.bands])


def band_residual_mm(bm: BandMeasurement, R: ArrayLike, cube: CubeCorner,
                     t_xy: ArrayLike | None = None) -> float:
    """RMS offset difference between the measured centre lines and the model's dark lines
    at ``R`` (each matched to the nearest in normal angle), mm."""
    model = dark_lines(R, cube, t_xy)
    out = []
    for b in bm.bands:
        d = [abs(np.angle(np.exp(2j * (b.angle - m.normal_angle)))) for m in model]
        m = model[int(np.argmin(d))]
        s = 1.0 if np.cos(b.angle - m.normal_angle) > 0 else -1.0
        out.append(b.offset - s * m.offset)
    return float(np.sqrt(np.mean(np.square(out))))


def measure_bands_array(image: ArrayLike, options: SolveOptions,
                        quantization_step: float | None = None, dark: ArrayLike | None = None):
    """The dark bands of one image (:func:`solver.edge_lines.bands.measure_bands`)."""
    from solver.solve import image_grid

    img, grid, quantization_step = image_grid(image, options, quantization_step)
    pixels = img.astype(np.float64)
    if dark is not None:
        pixels = pixels - np.asarray(dark, dtype=np.float64)
    if options.optics is not None:  # with the polygon's light in their model (its bias off)
        from solver.edge_lines.band_light import chamfered_optics

        return chamfered_optics(pixels, grid, options.optics, quantization_step,
                                options.cube, None if options.free_translation else (0.0, 0.0),
                                options.apex_max_mm)[0]
    return measure_bands(pixels, grid, blur_sigma_px=options.blur_sigma_px,
                         quantization_step=quantization_step)


def solve_bands_record(image: ArrayLike, options: SolveOptions, name: str,
                       quantization_step: float | None = None,
                       dark: ArrayLike | None = None) -> dict:
    """``edge-lines`` from the dark bands: the ``"ok"`` record (raises SolverError)."""
    from solver.records import ok_record

    bm = measure_bands_array(image, options, quantization_step, dark)
    phi, theta, gamma, R = solve_bands(bm, options.cube)
    res = band_residual_mm(bm, R, options.cube) / options.pixel_mm
    return ok_record(name, "edge-lines", phi, theta, gamma, R, None, res, 3)
