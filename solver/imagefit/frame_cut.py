"""A polygon cut by the image border in the whole-polygon fit: which lines the frame shows.

The optical fit models the whole polygon (:mod:`solver.imagefit.fit`): where the image border
cuts it, the start holds every line of the whole polygon (from a pose,
:func:`solver.solve.measure_with_optics`), and the model polygon is clipped to the periodic
window (:class:`solver.imagefit.model.OpticalModel`, ``clip``). A line whose edge shows in
the frame over at least ``min_length_mm`` is fitted; the others are held where the start put
them (the frame holds too little of them to measure), the pixels near their edges are left
out of the fit (their blur would carry the start's error into the fitted lines), and they
are left out of the result, as the geometric measurement drops a cut polygon's border edges
(:attr:`solver.measure.PolygonMeasurement.frame_edges`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.imagefit.lines import clip, intersect, lines_of_polygon, polygon_tags
from solver.pixel_grid import PixelGrid


@dataclass(frozen=True)
class FrameCut:
    """How the image border cuts a polygon of ``k`` lines.

    Attributes
    ----------
    visible : ndarray of bool, shape (k,)
        Lines whose edge shows in the frame over at least the minimum length (fitted).
    lengths_mm : ndarray, shape (k,)
        Length of each line's edge inside the frame (mm).
    midpoints_mm : ndarray, shape (k, 2)
        Midpoint of each line's edge inside the frame (world mm; NaN where none is).
    frame_sides : int
        Sides of the image border that cut the polygon (1 to 4).
    """

    visible: NDArray[np.bool_]
    lengths_mm: NDArray[np.float64]
    midpoints_mm: NDArray[np.float64]
    frame_sides: int

    @property
    def n_visible(self) -> int:
        """Number of fitted lines."""
        return int(self.visible.sum())


def pixel_rectangle(grid: PixelGrid, u0: float, v0: float, u1: float, v1: float
                    ) -> NDArray[np.float64]:
    """The rectangle ``[u0, u1] x [v0, v1]`` of pixel coordinates (pixel edges),
    counter-clockwise in the world (mm; ``v`` points down), shape (4, 2)."""
    return grid.pixel_to_world(np.array([[u0, v1], [u1, v1], [u1, v0], [u0, v0]], float))


def frame_polygon(grid: PixelGrid) -> NDArray[np.float64]:
    """The image's outline (pixel edges), counter-clockwise in the world (mm), shape (4, 2)."""
    return pixel_rectangle(grid, 0.0, 0.0, grid.width, grid.height)


def frame_cut(angle: NDArray[np.float64], offset: NDArray[np.float64], grid: PixelGrid,
              min_length_mm: float) -> FrameCut | None:
    """The frame's cut of the convex polygon of the lines (ccw), or None when it is whole.

    A polygon is whole when every vertex lies inside the frame (its blur's tails past the
    border are the whole-frame fit's business, not a cut).
    """
    k = len(angle)
    tags = polygon_tags(k)
    verts, _ = intersect(angle, offset, tags, k)
    uv = grid.world_to_pixel(verts)
    inside = ((uv[:, 0] >= 0) & (uv[:, 0] <= grid.width) & (uv[:, 1] >= 0)
              & (uv[:, 1] <= grid.height))
    if inside.all():
        return None
    f_ang, f_off = lines_of_polygon(frame_polygon(grid))
    for i in range(4):
        verts, tags = clip(verts, tags, f_ang[i], f_off[i], k + i)
        if len(verts) < 3:
            return FrameCut(np.zeros(k, bool), np.zeros(k), np.full((k, 2), np.nan), 0)
    # Edge j -> j + 1 of the clipped polygon lies on vertex j's "after" line.
    # A convex polygon meets each line in one edge at most.
    nxt = np.roll(verts, -1, axis=0)
    lengths = np.zeros(k + 4)
    mids = np.full((k + 4, 2), np.nan)
    lengths[tags[:, 1]] = np.linalg.norm(nxt - verts, axis=1)
    mids[tags[:, 1]] = 0.5 * (verts + nxt)
    sides = int(np.sum(lengths[k:] > 0))
    return FrameCut(lengths[:k] >= min_length_mm, lengths[:k], mids[:k], sides)


def near_edges(grid: PixelGrid, region: tuple[int, int, int, int],
               vertices: NDArray[np.float64], edges: NDArray[np.bool_],
               distance_mm: float) -> NDArray[np.bool_]:
    """Region pixels (flat, row-major) within ``distance_mm`` of the marked edges' segments.

    Edge ``i`` runs from ``vertices[i - 1]`` to ``vertices[i]``.
    """
    u0, v0, w, h = region
    xs, ys = grid.pixel_centers()
    x, y = np.meshgrid(xs[u0:u0 + w], ys[v0:v0 + h])
    pts = np.stack([x.ravel(), y.ravel()], -1)
    out = np.zeros(pts.shape[0], bool)
    for i in np.flatnonzero(edges):
        a, b = vertices[i - 1], vertices[i]
        d = b - a
        t = np.clip((pts - a) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
        out |= np.linalg.norm(pts - a - t[:, None] * d, axis=1) <= distance_mm
    return out
