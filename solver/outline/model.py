"""The image model of a cut corner's returned light on a sparse set of pixels.

The unit image of a pose is the exact coverage (:mod:`solver.raster`'s closed form) of the
exact forward model's region (:func:`solver.forward_cut.returned_region`, a convex closed
polyline within ``tolerance_mm`` of the true boundary), less the dark bands of chamfered
dihedral edges as strips (:func:`solver.forward_lines.dark_lines`, by inclusion-exclusion as
:mod:`solver.edge_lines.band_image`). Only the pixels that matter are computed, each from
the few edges that cross its column (:func:`polygon_coverage_at`).

Lengths in mm (world xy); angles in radians.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import coverage_less_strips
from solver.forward_cut import returned_region
from solver.forward_lines import dark_lines
from solver.pixel_grid import PixelGrid
from solver.raster import edge_term

#: Directions round ``B`` of the model's boundary polyline: its chord error (the forward
#: model's ``tolerance_mm``) is ~5e-5 mm for a 5 mm circle, ~0.002 px at 0.03 mm pixels.
MODEL_DIRECTIONS = 512


@dataclass(frozen=True)
class SparsePixels:
    """Pixels ``(u, v)`` of a grid, indexed by column.

    Attributes
    ----------
    grid : PixelGrid
    u, v : ndarray (n,)
        Column and row of each pixel.
    by_column, column_start, column_count : ndarray
        The pixels sorted by column; where each column's run starts and its length.
    """

    grid: PixelGrid
    u: NDArray[np.int_]
    v: NDArray[np.int_]
    by_column: NDArray[np.int_]
    column_start: NDArray[np.int_]
    column_count: NDArray[np.int_]

    @classmethod
    def of_mask(cls, grid: PixelGrid, mask: NDArray[np.bool_]) -> SparsePixels:
        """The pixels where ``mask`` (H, W) is True."""
        v, u = np.nonzero(mask)
        order = np.argsort(u, kind="stable")
        count = np.bincount(u, minlength=grid.width)
        return cls(grid, u, v, order, np.cumsum(count) - count, count)

    @property
    def centers(self) -> NDArray[np.float64]:
        """World xy of the pixel centres, mm, shape (n, 2)."""
        return self.grid.pixel_to_world(np.stack([self.u + 0.5, self.v + 0.5], -1))


def polygon_coverage_at(vertices: ArrayLike, pix: SparsePixels) -> NDArray[np.float64]:
    """Exact fraction of each listed pixel covered by the convex ccw polygon ``vertices``.

    The closed form of :func:`solver.raster.coverage`: ``cell = F(x1, y1) - F(x0, y1) -
    F(x1, y0) + F(x0, y0)`` with ``F`` a sum of one term per edge. An edge wholly left of the
    pixel's column adds the same to ``F(x0, .)`` and ``F(x1, .)``, one wholly right adds
    nothing, so only the edges that overlap the column are summed (a few per pixel).
    """
    v = np.asarray(vertices, float)
    origin = v.mean(axis=0)  # small numbers, small rounding (as raster.coverage)
    va = v - origin
    vb = np.roll(va, -1, axis=0)
    keep = va[:, 0] != vb[:, 0]  # vertical edges add nothing
    va, vb = va[keep], vb[keep]
    g = pix.grid
    p = g.pixel_mm
    x_left = g.center_x - g.width / 2 * p - origin[0]  # x of column edge 0
    lo = np.minimum(va[:, 0], vb[:, 0])
    hi = np.maximum(va[:, 0], vb[:, 0])
    c_lo = np.floor((lo - x_left) / p).astype(int)
    c_hi = np.floor((hi - x_left) / p).astype(int)
    n_cols = np.maximum(c_hi - c_lo + 1, 0)
    e_of = np.repeat(np.arange(len(va)), n_cols)
    col = c_lo[e_of] + (np.arange(len(e_of)) - np.repeat(np.cumsum(n_cols) - n_cols, n_cols))
    # Pixels of each column (CSR over the columns of the listed pixels).
    ok = (col >= 0) & (col < g.width)
    e_of, col = e_of[ok], col[ok]
    start, count = pix.column_start[col], pix.column_count[col]
    e_rep = np.repeat(e_of, count)
    k = np.repeat(start - np.cumsum(count) + count, count) + np.arange(int(count.sum()))
    idx = pix.by_column[k]
    x0 = x_left + pix.u[idx] * p
    x1 = x0 + p
    y1 = g.center_y - (pix.v[idx] - g.height / 2) * p - origin[1]
    y0 = y1 - p
    xa, ya, xb, yb = va[e_rep, 0], va[e_rep, 1], vb[e_rep, 0], vb[e_rep, 1]
    cell = (edge_term(xa, ya, xb, yb, x1, y1) - edge_term(xa, ya, xb, yb, x0, y1)
            - edge_term(xa, ya, xb, yb, x1, y0) + edge_term(xa, ya, xb, yb, x0, y0))
    out = np.bincount(idx, weights=cell, minlength=len(pix.u))
    return np.clip(out / (p * p), 0.0, 1.0)


def strips_coverage_at(boundary: ArrayLike, strips: list[tuple[NDArray, float, float]],
                       pix: SparsePixels) -> NDArray[np.float64]:
    """Coverage of the listed pixels by the convex region less the union of strips
    ``|normal . w - offset| < half_width`` (inclusion-exclusion over their intersections)."""
    return coverage_less_strips(boundary, strips, lambda piece: polygon_coverage_at(piece, pix))


def pose_rotation(x: float, y: float, gamma: float) -> NDArray[np.float64]:
    """``R`` of the tilt vector ``(x, y) = theta (cos phi, sin phi)`` and roll ``gamma``."""
    return rotation_matrix(float(np.arctan2(y, x)), float(np.hypot(x, y)), gamma)


def arc_corrected(boundary: NDArray[np.float64], corners: NDArray[np.float64]
                  ) -> NDArray[np.float64]:
    """The polyline of a curved boundary with its vertices moved out so that the chords'
    area deficit vanishes to leading order.

    Each chord of length ``L`` on a curve of curvature ``k`` lies inside the arc by the
    sagitta ``k L^2 / 8`` and cuts off ``(2/3)`` of that times ``L`` of area; the vertex
    between two chords, where the polyline turns by ``da ~ k L``, moves out along the
    bisector by ``(2/3) k L^2 / 8 = da L / 12``. The signed distance to the true boundary
    then averages to zero along every chord (left: ~``sagitta / 3``, oscillating): the bias
    of the inscribed polyline (it shrinks the region) falls from ``O(N^-2)`` to ``O(N^-4)``.
    Corners (``corners``, where two pieces meet) stay where they are.
    """
    b = np.asarray(boundary, float)
    prev, nxt = np.roll(b, 1, axis=0), np.roll(b, -1, axis=0)
    d1, d2 = b - prev, nxt - b
    l1, l2 = np.linalg.norm(d1, axis=1), np.linalg.norm(d2, axis=1)
    t1 = d1 / np.maximum(l1, 1e-300)[:, None]
    t2 = d2 / np.maximum(l2, 1e-300)[:, None]
    turn = np.arctan2(t1[:, 0] * t2[:, 1] - t1[:, 1] * t2[:, 0], np.sum(t1 * t2, axis=1))
    bis = t1 + t2
    normal = np.stack([bis[:, 1], -bis[:, 0]], -1)  # outward for a ccw polyline
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
    shift = turn * 0.5 * (l1 + l2) / 12.0
    if len(corners):
        gap = np.min(np.linalg.norm(b[:, None, :] - corners[None, :, :], axis=2), axis=1)
        shift = np.where(gap < 1e-9 * (1.0 + np.max(np.abs(b))), 0.0, shift)
        # A vertex next to a corner turns partly by the corner's angle: only its own
        # chord's bend counts there (the one away from the corner).
        near = np.roll(shift == 0.0, 1) | np.roll(shift == 0.0, -1)
        shift = np.where(near & (shift != 0.0), 0.0, shift)
    return b + shift[:, None] * normal


def region_parts(R: ArrayLike, t_xy: ArrayLike, cube: CubeCorner, bands: bool | None = None,
                 n_directions: int = MODEL_DIRECTIONS
                 ) -> tuple[NDArray[np.float64], list[tuple[NDArray, float, float]]]:
    """The model's region of ``cube`` at ``R``, apex at world ``t_xy`` (mm): its (arc-corrected)
    boundary polyline and the dark bands' strips (``bands``, default: with a chamfer).

    Moving the apex by ``dt`` moves both by ``dt`` (the image map's constant term):
    :func:`parts_coverage` takes that shift without a new region.
    """
    region = returned_region(R, cube, t_xy, n_directions)
    boundary = region.boundary if region.straight else arc_corrected(region.boundary,
                                                                     region.corners)
    if bands is None:
        bands = cube.chamfer_mm > 0
    strips = [] if not bands else [(d.normal, d.offset, d.half_width)
                                   for d in dark_lines(R, cube, t_xy) if d.half_width > 0]
    return boundary, strips


def parts_coverage(boundary: NDArray, strips: list, pix: SparsePixels,
                   shift: ArrayLike = (0.0, 0.0)) -> NDArray[np.float64]:
    """Coverage of the listed pixels by :func:`region_parts`'s region moved by ``shift`` mm."""
    d = np.asarray(shift, float)
    if not strips:
        return polygon_coverage_at(boundary + d, pix)
    moved = [(n, off + float(np.asarray(n) @ d), h) for n, off, h in strips]
    return strips_coverage_at(boundary + d, moved, pix)


def unit_image(R: ArrayLike, t_xy: ArrayLike, cube: CubeCorner, pix: SparsePixels,
               bands: bool | None = None,
               n_directions: int = MODEL_DIRECTIONS) -> NDArray[np.float64]:
    """Coverage of the listed pixels by the returned light of ``cube`` at ``R``, apex at
    world ``t_xy`` (mm): the region less the dark bands when ``bands`` (default: when the
    corner is chamfered)."""
    return parts_coverage(*region_parts(R, t_xy, cube, bands, n_directions), pix)


def roll_observable(cube: CubeCorner) -> bool:
    """Whether the outline alone depends on the roll: False for a corner symmetric about its
    axis (a round cut round the apex, no wedge, no mount off the axis), whose outline is the
    same at every roll."""
    symmetric = (cube.cut == "round" and cube.apex_offset_mm == (0.0, 0.0)
                 and cube.wedge_arcsec == 0.0 and cube.mount_center_mm == (0.0, 0.0))
    return not symmetric
