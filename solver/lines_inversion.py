"""The lsq inversion of measured polygons: their lines stacked as features, then the pose.

:func:`features_of` stacks measurements into :class:`~solver.invert.LineFeatures` (the optical
fit's unresolved lines left out, the poorly oriented lines' curvature term added);
:func:`invert_measurements` inverts them under a :class:`~solver.solve.SolveOptions`, with the
known dihedral errors' correction (:func:`_dihedral_corrected`) and the check of a cut
polygon's pose (:func:`_check_cut_rows`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from solver.cube_corner import CubeCorner
from solver.invert import InversionResult, LineFeatures, invert_lines
from solver.invert.features import curvature_inflated
from solver.measure import PolygonMeasurement

if TYPE_CHECKING:
    from solver.solve import SolveOptions


def invert_measurements(measurements: list[PolygonMeasurement],
                        options: SolveOptions) -> InversionResult:
    """The lsq inversion of measured polygons under ``options`` (one vectorised call)."""
    from solver.forward_dihedral_region import supported

    t = None if options.free_translation else (0.0, 0.0)
    partial = any(m.frame_edges for m in measurements)
    feats = features_of(measurements)
    known = supported(options.cube)  # known dihedral errors: corrected, then the check
    r = invert_lines(feats, options.cube, t, scale_mm=options.pixel_mm, partial=partial,
                     apex_max_mm=options.apex_max_mm, misfit_check=not known)
    if known:
        r, feats = _dihedral_corrected(r, feats, options, t, partial)
    if partial:
        _check_cut_rows(r, feats, measurements, options, t)
    return r


def _dihedral_corrected(r: InversionResult, feats: LineFeatures, options: SolveOptions, t,
                        partial: bool) -> tuple[InversionResult, LineFeatures]:
    """The inversion of the lines with the known dihedral errors' shift at the first solution
    removed (:func:`solver.dihedral_lines.corrected_lines`; docs/solver.md, "Dihedral-angle
    errors on rendered images"), and those lines. Rows the first inversion did not solve keep
    their lines."""
    from solver.dihedral_lines import corrected_lines

    ang, off = feats.angle.copy(), feats.offset.copy()
    for k in np.flatnonzero(r.ok):
        ang[k], off[k] = corrected_lines(ang[k], off[k], r.R[k], options.cube, r.t_xy[k])
    fixed = LineFeatures(ang, off, feats.cov, feats.valid)
    return invert_lines(fixed, options.cube, t, scale_mm=options.pixel_mm, partial=partial,
                        apex_max_mm=options.apex_max_mm), fixed


def _check_cut_rows(r: InversionResult, feats: LineFeatures,
                    measurements: list[PolygonMeasurement], options: SolveOptions, t) -> None:
    """Each cut polygon's pose must reproduce its edges in the frame
    (:func:`solver.cut_pose.reproduces`): otherwise it is solved again from a grid of starts
    (:func:`solver.cut_pose.cut_pose`), or fails as :data:`NO_APERTURE` (no pose returns
    light with these edges) where none does. In place."""
    from solver.cut_pose import cut_pose, reproduces
    from solver.invert.result import NO_APERTURE, RESULT_FIELDS

    for k, m in enumerate(measurements):
        if not (m.frame_edges and m.frame is not None and bool(r.ok[k])):
            continue
        if reproduces(r.R[k], r.t_xy[k], m.line_angles, m.line_offsets, options.cube,
                      m.frame):
            continue
        again = cut_pose(feats.rows([k]), options.cube, m.frame, (t,), options.apex_max_mm)
        if again is None:
            r.status[k] = NO_APERTURE
            continue
        for f in RESULT_FIELDS:
            getattr(r, f)[k] = getattr(again, f)[0]


def features_of(measurements: list[PolygonMeasurement]) -> LineFeatures:
    """Stack measured polygons into :class:`LineFeatures` (rows padded to 6 lines), their
    covariances with the second-order offset of a poorly oriented line
    (:func:`solver.invert.features.curvature_inflated`).

    The lines an optical fit marks unresolved (``resolved`` False: a short pair fitted as
    cuts of the corners, :mod:`solver.imagefit.cuts`) are left out: their linearised
    covariance does not describe their error, and they hold under 1 % of the pose's
    information (docs/imagefit.md).
    """
    N = len(measurements)
    ang = np.full((N, 6), np.nan)
    off = np.full((N, 6), np.nan)
    cov = np.tile(np.eye(2), (N, 6, 1, 1))
    valid = np.zeros((N, 6), bool)
    for i, m in enumerate(measurements):
        k = m.n_edges
        ang[i, :k], off[i, :k], cov[i, :k] = m.line_angles, m.line_offsets, m.line_covs
        resolved = getattr(m, "resolved", None)
        valid[i, :k] = True if resolved is None else resolved
    return LineFeatures.from_arrays(ang, off, curvature_inflated(off, cov), valid)


def solve_features(
    angle: ArrayLike,
    offset: ArrayLike,
    cov: ArrayLike | None = None,
    cube: CubeCorner | None = None,
    t_xy: ArrayLike | None = (0.0, 0.0),
    valid: ArrayLike | None = None,
    **kwargs,
) -> InversionResult:
    """Arrays of measured lines -> orientations (vectorised; see :func:`invert_lines`).

    Parameters
    ----------
    angle, offset : array_like, shape (N, m)
        Normal azimuths (radians) and offsets (mm) of the measured lines, m <= 6 (NaN pads).
    cov : array_like, shape (N, m, 2, 2), optional
        Their covariances (default independent, 1e-5 rad and 1e-4 mm).
    cube : CubeCorner, optional
    t_xy : array_like or None
        Apex position (mm) or None to fit it.
    """
    feats = LineFeatures.from_arrays(angle, offset, cov, valid)
    return invert_lines(feats, cube, t_xy, **kwargs)
