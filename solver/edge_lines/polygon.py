"""The seed's construction of the edge lines from the returned-light polygon, and its solve.

The hexagon's six edges, in counter-clockwise order, fall into two groups of alternate edges
(0, 2, 4) and (1, 3, 5), no two edges of a group touching. Extending each group's edges gives
a triangle: vertices ``C = X(0, 2)``, ``D = X(2, 4)``, ``E = X(4, 0)`` and ``C' = X(3, 5)``,
``D' = X(5, 1)``, ``E' = X(1, 3)`` (``X(i, j)`` the intersection of lines ``i`` and ``j``).
The two triangles are the images of the entrance triangle and of its point reflection
through ``B`` (docs/model.md), so ``C'`` is the reflection of ``C`` through the centroid and
the line CC' is the image of the entrance-plane line from ``B`` to a vertex of the entrance
face: the edge projected along the refracted beam (:mod:`solver.edge_lines.model`).

Labels: if the measured edge 0 is an image of a side of the entrance face, (CC', DD', EE')
are the lines of (e_0, e_1, e_2) up to a cyclic shift; if it is a side of the reflected
triangle, of (e_2, e_0, e_1). Either is a cyclic shift, i.e. the 120-degree symmetry, so the
lines go to :func:`solver.edge_lines.solve.roots_batch` in this order. Of the roots, the one
whose polygon centroid (apex on the optical axis, ``t = 0``) is nearest the measured centroid
is the estimate: slopes alone leave the half-turn about the axis open. With the edges'
covariances (a measured hexagon) the least-squares minima that the lines' noise allows stand
beside the roots (:func:`solver.edge_lines.solve.noisy_roots`): near a fold of the
lines-to-pose map noise can take the two roots by the truth off the reals.

A non-transmitting border of the entrance face (its chamfer, ``CubeCorner.entrance_chamfer_mm``)
shrinks the entrance triangle about its centre, not about ``B``, so CC' of the bordered
hexagon is not the edge's line. :func:`solve_polygon_lines` first moves each measured edge
back out by the border's image, ``u c / sqrt(cos^2 a + c^2 sin^2 a)`` (``c = cos theta``,
``a`` the edge's body azimuth, :mod:`solver.invert.line_model`), with ``theta`` and ``phi``
from the centroid (apex on the axis, as this method assumes) and ``a`` from the edge's own
direction: no root and no roll needed, so no wrong root can steer the correction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import angles_from_rotation
from solver.cube_corner import CubeCorner
from solver.edge_lines.model import line_angle_pose_covariance, wrap_line_angle
from solver.edge_lines.solve import noisy_roots, roots_batch
from solver.errors import SolverError
from solver.forward import returned_polygon_batch
from solver.invert.line_model import theta_from_centroid_radius
from solver.invert.matching import body_azimuth

if TYPE_CHECKING:
    from solver.measure import PolygonMeasurement

#: Pairs of edges whose intersections give C, D, E and C', D', E'.
FIRST_GROUP = ((0, 2), (2, 4), (4, 0))
SECOND_GROUP = ((3, 5), (5, 1), (1, 3))



def _intersect(angle: NDArray, offset: NDArray, i: int, j: int) -> NDArray[np.float64]:
    """Intersection of lines ``i`` and ``j`` (``u(angle) . w = offset``), shape (..., 2)."""
    ci, si, cj, sj = np.cos(angle[..., i]), np.sin(angle[..., i]), np.cos(angle[..., j]), \
        np.sin(angle[..., j])
    det = ci * sj - si * cj
    x = (offset[..., i] * sj - offset[..., j] * si) / det
    y = (ci * offset[..., j] - cj * offset[..., i]) / det
    return np.stack([x, y], -1)


def construction_points(line_angles: ArrayLike, line_offsets: ArrayLike
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The points C, D, E and C', D', E' of a hexagon's six lines.

    Parameters
    ----------
    line_angles : array_like, shape (..., 6)
        Outward normal azimuths of the edges, counter-clockwise, radians.
    line_offsets : array_like, shape (..., 6)
        Offsets ``normal . w`` of the edge lines, mm.

    Returns
    -------
    first, second : ndarray, shape (..., 3, 2)
        C, D, E and C', D', E' in image coordinates, mm.
    """
    a = np.asarray(line_angles, float)
    o = np.asarray(line_offsets, float)
    if a.shape[-1] != 6 or o.shape != a.shape:
        raise SolverError("the seed's construction needs the six lines of a hexagon, got "
                          f"{a.shape[-1]} (a parallelogram has four)")
    first = np.stack([_intersect(a, o, i, j) for i, j in FIRST_GROUP], -2)
    second = np.stack([_intersect(a, o, i, j) for i, j in SECOND_GROUP], -2)
    return first, second


def edge_line_angles(line_angles: ArrayLike, line_offsets: ArrayLike) -> NDArray[np.float64]:
    """Angles (radians, [-pi/2, pi/2)) of the lines CC', DD', EE', shape (..., 3)."""
    first, second = construction_points(line_angles, line_offsets)
    d = second - first
    return wrap_line_angle(np.arctan2(d[..., 1], d[..., 0]))


def construction_covariance(line_angles: ArrayLike, line_offsets: ArrayLike,
                            line_covs: ArrayLike, step: float = 1e-7, ordered: bool = True
                            ) -> NDArray[np.float64]:
    """Covariance (radians^2) of the lines CC', DD', EE' of a hexagon whose six edges have the
    (angle, offset) covariances ``line_covs`` (6, 2, 2), independent edges, to first order
    (central differences, ``step`` radians or mm); ordered as
    :func:`solver.edge_lines.model.line_angle_bound` takes them, by increasing
    ``(alpha + pi/2) mod pi`` (``ordered``), else as :func:`edge_line_angles` returns them."""
    a0 = np.asarray(line_angles, float)
    o0 = np.asarray(line_offsets, float)
    alpha = edge_line_angles(a0, o0)
    order = np.argsort(np.mod(alpha + 0.5 * np.pi, np.pi)) if ordered else np.arange(3)
    J = np.zeros((3, 12))
    for i in range(6):
        for k in range(2):
            d = np.zeros((2, 6))
            d[k, i] = step
            plus = edge_line_angles(a0 + d[0], o0 + d[1])
            minus = edge_line_angles(a0 - d[0], o0 - d[1])
            J[:, 2 * i + k] = wrap_line_angle(plus - minus)[order] / (2 * step)
    C = np.zeros((12, 12))
    for i, c in enumerate(np.asarray(line_covs, float)):
        C[2 * i:2 * i + 2, 2 * i:2 * i + 2] = c
    return J @ C @ J.T


def solve_polygon_lines(line_angles: ArrayLike, line_offsets: ArrayLike, centroid: ArrayLike,
                        cube: CubeCorner, t_xy: ArrayLike = (0.0, 0.0),
                        line_covs: ArrayLike | None = None
                        ) -> tuple[float, float, float, NDArray[np.float64]]:
    """The seed's first approach on a measured hexagon: lines CC', DD', EE', then the roots.

    Parameters
    ----------
    line_angles, line_offsets : array_like, shape (6,)
        The hexagon's edges, counter-clockwise (normal azimuths in radians, offsets in mm).
    centroid : array_like, shape (2,)
        The measured centroid, mm (picks among the roots).
    cube : CubeCorner
    t_xy : array_like, shape (2,)
        World position of the apex, mm.
    line_covs : array_like, shape (6, 2, 2), optional
        The edges' (angle, offset) covariances: with them the least-squares minima that the
        lines' noise allows stand beside the roots (:func:`solver.edge_lines.solve.noisy_roots`,
        the covariance of CC', DD', EE' from :func:`construction_covariance`), for lines
        that noise took past a fold of the lines-to-pose map.

    Returns
    -------
    phi, theta, gamma : float
        Canonical angles, radians.
    R : ndarray, shape (3, 3)

    Raises
    ------
    SolverError
        No hexagon, or no root in the domain.
    """
    angles = np.asarray(line_angles, float)
    offsets = np.asarray(line_offsets, float)
    if cube.entrance_chamfer_mm > 0:
        offsets = offsets + border_shift(angles, centroid, cube, t_xy)
    alpha = edge_line_angles(angles, offsets)
    if not np.all(np.isfinite(alpha)):
        raise SolverError("the seed's construction failed: parallel edges in a group")
    if line_covs is None:
        roots = roots_batch(alpha[None], cube.n)[0]
    else:
        roots = noisy_roots(alpha, construction_covariance(angles, offsets, line_covs,
                                                           ordered=False), cube.n)
    if len(roots.R) == 0:
        raise SolverError("no orientation in the domain has these edge lines")
    return nearest_centroid_root(roots.R, centroid, cube, t_xy)


#: Cap (radians) of the first-order error of the construction's pose along any direction
#: (:func:`polygon_pose_covariance`): at a fold of the lines-to-pose map the first order
#: diverges; a degree keeps the misfit test blind to the pose along the fold only as far as
#: the method's noise goes (0.6 deg RMS at bench_edge_lines_rendered's pose 19), while the
#: wrong roots it must refuse lie tens of degrees away (22.6 deg there).
POSE_SIGMA_CAP = np.deg2rad(1.0)


def polygon_pose_covariance(m: PolygonMeasurement, R: NDArray, cube: CubeCorner,
                            t_xy: ArrayLike = (0.0, 0.0)) -> NDArray[np.float64]:
    """Covariance (radians^2, world rotation vector, as
    :func:`solver.edge_lines.model.line_angle_pose_covariance`) of the pose ``R`` that
    :func:`solve_polygon_lines` finds from the hexagon ``m``: the construction's first-order
    error from the six edges' covariances (the edges moved out by the entrance border first,
    as the solve moves them), each direction's standard deviation capped at
    :data:`POSE_SIGMA_CAP`."""
    angles = np.asarray(m.line_angles, float)
    offsets = np.asarray(m.line_offsets, float)
    if cube.entrance_chamfer_mm > 0:
        offsets = offsets + border_shift(angles, m.centroid, cube, t_xy)
    return line_angle_pose_covariance(R, cube.n, construction_covariance(angles, offsets,
                                                                         m.line_covs),
                                      max_sigma=POSE_SIGMA_CAP)


def border_shift(line_angles: NDArray, centroid: ArrayLike, cube: CubeCorner,
                 t_xy: ArrayLike = (0.0, 0.0)) -> NDArray[np.float64]:
    """How far (mm, along each line's outward normal) the entrance face's border moved the
    edges ``line_angles`` (radians) inward: ``u`` times each edge's projection factor, with
    the tilt from the ``centroid`` (mm) and the apex at ``t_xy``.
    """
    rel = np.asarray(centroid, float) - np.asarray(t_xy, float)
    theta = float(theta_from_centroid_radius(np.hypot(rel[0], rel[1]), cube.l, cube.n))
    phi = float(np.arctan2(rel[1], rel[0]))
    c = np.cos(theta)
    a = body_azimuth(np.asarray(line_angles, float), phi, c)
    return cube.entrance_chamfer_mm * c / np.sqrt(np.cos(a) ** 2 + (c * np.sin(a)) ** 2)


def nearest_centroid_root(R_all: NDArray, centroid: ArrayLike, cube: CubeCorner,
                          t_xy: ArrayLike) -> tuple[float, float, float, NDArray[np.float64]]:
    """Of candidate rotations ``R_all`` (K, 3, 3), the one whose returned polygon's centroid
    lies nearest the measured ``centroid`` (mm), as ``(phi, theta, gamma, R)`` (radians)."""
    poly = returned_polygon_batch(R_all, cube.l, cube.n, np.asarray(t_xy, float))
    miss = np.linalg.norm(poly.centroid - np.asarray(centroid, float), axis=-1)
    miss = np.where(np.isfinite(miss), miss, np.inf)
    R = R_all[int(np.argmin(miss))]
    phi, theta, gamma = angles_from_rotation(R)
    return float(phi), float(theta), float(gamma), R


def solve_measurement_edge_lines(m: PolygonMeasurement, cube: CubeCorner
                                 ) -> tuple[float, float, float, NDArray[np.float64]]:
    """:func:`solve_polygon_lines` on a measured polygon (``python -m solver solve --method
    edge-lines``), the apex on the optical axis.

    Raises
    ------
    SolverError
        For a parallelogram (the construction needs six edges) or no root in the domain.
    """
    if m.n_edges != 6:
        raise SolverError("the edge-line method needs a hexagon; this polygon is a "
                          "parallelogram (use --method lsq)")
    return solve_polygon_lines(m.line_angles, m.line_offsets, m.centroid, cube,
                               line_covs=m.line_covs)
