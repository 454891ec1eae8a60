"""The seed's methods' answers checked against the measured lines (``paper``, ``edge-lines``).

:func:`_paper` solves a measured hexagon by the seed's double bisection
(:mod:`solver.seed_method`); :func:`check_line_fit` refuses a pose of ``paper`` or of the edge
lines whose model polygon is not the measured one (they are not least-squares fits of the
lines, so the lsq inversion's misfit test is applied to them here).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.forward import returned_polygon_batch
from solver.invert import MISFIT, STATUS_TEXT
from solver.lines_inversion import features_of
from solver.measure import PolygonMeasurement


def _paper(m: PolygonMeasurement, cube: CubeCorner):
    from solver.seed_method import solve_paper

    if m.frame_edges:
        raise SolverError("the seed's method needs the whole hexagon; this polygon is cut by "
                          "the image border (use --method lsq)")
    if m.n_edges != 6:
        raise SolverError("the seed's method needs a hexagon; this polygon is a parallelogram "
                          "(use --method lsq)")
    sol = solve_paper(m.line_angles[None], m.line_distances[None], cube, m.centroid[None])
    if not bool(sol.ok[0]):
        raise SolverError("the seed's double bisection found no solution in its bracket")
    phi, theta, gamma = float(sol.phi[0]), float(sol.theta[0]), float(sol.gamma[0])
    R = rotation_matrix(phi, theta, gamma)
    return phi, theta, gamma, R


def _line_residuals(m: PolygonMeasurement, R: NDArray, cube: CubeCorner
                    ) -> NDArray[np.float64] | None:
    """``(k, 2)``: angle (rad) and offset (mm) of each measured line less the nearest model
    line's at ``R`` (None where the pose has no polygon)."""
    border = cube if cube.entrance_chamfer_mm > 0 else None  # the slabs narrowed by it
    b = returned_polygon_batch(R, cube.l, cube.n, cube=border)
    if not b.valid[0]:
        return None
    d = np.angle(np.exp(1j * (m.line_angles[:, None] - b.line_angle[0][None])))
    j = np.argmin(np.abs(d), axis=1)
    return np.stack([d[np.arange(len(j)), j], m.line_offsets - b.line_offset[0][j]], -1)


def check_line_fit(m: PolygonMeasurement, R: NDArray, cube: CubeCorner, pixel_mm: float,
                   pose_cov: NDArray | None = None) -> float:
    """The RMS line residual (px) of a pose from ``paper`` or the polygon's edge lines, which
    are not least-squares fits of the lines; raises the misfit of the lsq inversion's test
    (:data:`solver.invert.result.MISFIT_CHI2` per degree of freedom of the lines'
    ``(angle, offset)`` residuals against their covariances, ``2 k - 3`` of them, and an RMS
    offset residual above :data:`solver.invert.result.MISFIT_MIN_MM_FRACTION` of a pixel):
    a pose whose model polygon is not the measured one is not an answer.

    ``pose_cov`` (radians^2, 3 x 3, the world rotation vector of ``exp([w]x) R``) is the
    method's own error covariance, when it is far above the lines' (the edge lines' near a
    fold of the lines-to-pose map: 2171 arcsec RMS at bench_edge_lines_rendered's pose 19,
    against 0.19 for all the pixels): the residuals' covariance is then the lines' plus
    ``F pose_cov F^T`` (``F`` the model lines' derivative along the rotation vector), so the
    method's own noise is not read as a misfit, while a wrong root (tens of degrees off) still
    is. Without it the residuals' covariance is the lines' alone.
    """
    from solver.invert.result import MISFIT_CHI2, MISFIT_MIN_MM_FRACTION

    r = _line_residuals(m, R, cube)
    if r is None:
        raise SolverError(STATUS_TEXT[MISFIT])
    # The lines and covariances the lsq inversion takes (features_of): unresolved short
    # pairs left out, poorly oriented lines' covariances with their curvature term.
    feats = features_of([m])
    keep = feats.valid[0, :len(r)]
    covs = feats.cov[0, :len(r)][keep]
    if not np.any(keep):
        raise SolverError(STATUS_TEXT[MISFIT])
    C = np.zeros((2 * len(covs), 2 * len(covs)))
    for i, cov in enumerate(covs):
        C[2 * i:2 * i + 2, 2 * i:2 * i + 2] = cov
    if pose_cov is not None:
        from scipy.spatial.transform import Rotation

        h = 1e-6  # radians: central differences of the residuals along the rotation vector
        side = [[_line_residuals(m, Rotation.from_rotvec(sg * h * e).as_matrix() @ R, cube)
                 for sg in (1.0, -1.0)] for e in np.eye(3)]
        if all(r_ is not None for pair in side for r_ in pair):
            F = np.stack([(p[0] - p[1])[keep].ravel() / (2 * h) for p in side], -1)
            # Symmetric, its rounding's negative eigenvalues clipped.
            e, V = np.linalg.eigh(0.5 * (pose_cov + np.transpose(pose_cov)))
            C = C + F @ (V * np.maximum(e, 0.0)) @ V.T @ F.T
    r = r[keep]
    rms_px = float(np.sqrt(np.mean(r[:, 1] ** 2))) / pixel_mm
    try:
        chi2 = float(r.ravel() @ np.linalg.solve(C, r.ravel()))
    except np.linalg.LinAlgError:
        chi2 = np.inf
    dof = max(2 * len(r) - 3, 1)
    if chi2 / dof > MISFIT_CHI2 and rms_px > MISFIT_MIN_MM_FRACTION:
        raise SolverError(STATUS_TEXT[MISFIT])
    return rms_px
