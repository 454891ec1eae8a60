"""Exact pixel coverage of a chamfered corner's image where its dark bands are strips.

The returned region of a corner with chamfered dihedral edges is the polygon less three dark
bands (:func:`solver.forward_lines.dark_lines`): strips ``|n_k . w - o_k| < h_k`` through the
centroid. The bands are strips except within ~``w`` of the points where they leave the
region (docs/cube_corners.md), so the polygon less the three strips is the image there; the
coverage is exact by inclusion-exclusion over the strips' convex intersections with the
polygon (:func:`solver.raster.coverage` of each). :func:`chamfered_coverage` is the image
model of the band tests, the benchmark and their Cramér-Rao bound until the renderer draws
chamfers.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import combinations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.forward_lines import dark_lines
from solver.pixel_grid import PixelGrid
from solver.raster import coverage


def clip_half_plane(poly: NDArray[np.float64], normal: NDArray[np.float64], c: float
                    ) -> NDArray[np.float64]:
    """The convex polygon ``poly`` (k, 2) cut to ``normal . w <= c`` (Sutherland-Hodgman)."""
    if len(poly) == 0:
        return poly
    d = poly @ normal - c
    out = []
    for i in range(len(poly)):
        j = (i + 1) % len(poly)
        if d[i] <= 0:
            out.append(poly[i])
        if (d[i] < 0 < d[j]) or (d[j] < 0 < d[i]):
            t = d[i] / (d[i] - d[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out).reshape(-1, 2)


def _area(poly: NDArray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def strips_coverage(vertices: ArrayLike, strips: list[tuple[NDArray, float, float]],
                    grid: PixelGrid) -> NDArray[np.float64]:
    """Coverage of the convex polygon ``vertices`` less the union of strips.

    Parameters
    ----------
    vertices : array_like, shape (k, 2)
        Convex polygon, counter-clockwise, mm.
    strips : list of (normal (2,), offset, half_width)
        Strips ``|normal . w - offset| < half_width``, mm.
    grid : PixelGrid

    Returns
    -------
    ndarray, shape (H, W)
        Fraction of each pixel inside the polygon and outside every strip.
    """
    args = (grid.width, grid.height, grid.pixel_mm, (grid.center_x, grid.center_y))
    return coverage_less_strips(vertices, strips, lambda piece: coverage(piece, *args))


def strip_pieces(vertices: ArrayLike, strips: list[tuple[NDArray, float, float]]):
    """The convex pieces of the inclusion-exclusion of the convex polygon ``vertices`` less
    the union of strips ``|normal . w - offset| < half_width``: ``(sign, piece)`` for every
    non-empty intersection of the polygon with ``r >= 1`` strips, ``sign = (-1)^r``, so that
    ``1_poly + sum sign 1_piece`` is the polygon less the strips."""
    poly = np.asarray(vertices, float)
    for r in range(1, len(strips) + 1):
        for combo in combinations(strips, r):
            piece = poly
            for nrm, off, h in combo:
                nrm = np.asarray(nrm, float)
                piece = clip_half_plane(piece, nrm, off + h)
                piece = clip_half_plane(piece, -nrm, -(off - h))
            if len(piece) < 3 or _area(piece) <= 1e-15:
                continue
            yield (-1.0) ** r, piece


def coverage_less_strips(vertices: ArrayLike, strips: list[tuple[NDArray, float, float]],
                         cover: Callable[[NDArray[np.float64]], NDArray[np.float64]]
                         ) -> NDArray[np.float64]:
    """``cover`` of the convex polygon ``vertices`` less the union of strips
    ``|normal . w - offset| < half_width``, by inclusion-exclusion over the strips'
    intersections (:func:`strip_pieces`); ``cover(polygon)`` is the pixels' coverage of a
    convex polygon (any pixel set: a grid or a sparse list)."""
    poly = np.asarray(vertices, float)
    total = cover(poly)
    for sign, piece in strip_pieces(poly, strips):
        total = total + sign * cover(piece)
    return np.clip(total, 0.0, 1.0)


def chamfered_coverage(R: ArrayLike, cube: CubeCorner, grid: PixelGrid,
                       t_xy: ArrayLike | None = None) -> NDArray[np.float64]:
    """Pixel coverage of the returned light of ``cube`` at ``R``: the polygon less its three
    dark bands as strips (exact but within ~``chamfer_mm`` of the bands' ends).

    Only the dihedral chamfers are modelled (``cube`` triangle cut, no entrance border).
    """
    poly = returned_polygon(R, cube, t_xy)
    strips = [(d.normal, d.offset, d.half_width) for d in dark_lines(R, cube, t_xy)
              if d.half_width > 0]
    return strips_coverage(poly.vertices, strips, grid)
