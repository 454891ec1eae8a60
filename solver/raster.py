"""Exact-coverage rasterisation of convex polygons on the pixel grid.

The value of a pixel is the fraction of its area that the polygon covers, computed in closed
form (no sampling): with ``F(x, y)`` the area of the polygon inside the quadrant
``{X <= x, Y <= y}``, the area inside the pixel ``[x0, x1] x [y0, y1]`` is
``F(x1, y1) - F(x0, y1) - F(x1, y0) + F(x0, y0)``. By Green's theorem, for a counter-clockwise
convex polygon ``F(x, y) = -sum over edges of integral_{X <= x} min(Y(X), y) dX``, and each
edge's integral of a clipped linear function has a closed form.

This is the ideal image of the forward model (uniform irradiance inside the polygon, box
pixels, no blur); the renderer's geometry tests and the solver's pixel model use it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.errors import SolverError
from solver.pixel_grid import PixelGrid


def _positive_part_integral(
    f0: NDArray[np.float64], f1: NDArray[np.float64], length: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Integral of ``max(f, 0)`` over an interval of ``length`` where f is linear from f0 to f1."""
    both = (f0 >= 0) & (f1 >= 0)
    cross = (f0 >= 0) != (f1 >= 0)
    trapezoid = 0.5 * (f0 + f1) * length
    pos = np.maximum(f0, f1)
    denom = np.where(cross, np.abs(f0) + np.abs(f1), 1.0)
    triangle = 0.5 * pos * pos / denom * length
    return np.where(both, trapezoid, np.where(cross, triangle, 0.0))


def _quadrant_area(
    vertices: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Area of a ccw convex polygon inside ``{X <= x, Y <= y}`` for grids ``x`` (a,) ``y`` (b,).

    Returns an array of shape ``(b, a)``.
    """
    xs = x[None, :]
    ys = y[:, None]
    total = np.zeros((y.size, x.size))
    for (xa, ya), (xb, yb) in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
        if xa == xb:
            continue  # vertical edges add nothing to the integral over dX
        total += edge_term(xa, ya, xb, yb, xs, ys)
    return total


def edge_term(xa: ArrayLike, ya: ArrayLike, xb: ArrayLike, yb: ArrayLike, x: ArrayLike,
              y: ArrayLike) -> NDArray[np.float64]:
    """The term of the edge ``(xa, ya) -> (xb, yb)`` (``xa != xb``) in the quadrant area
    ``F(x, y) = -sum over edges of integral_{X <= x} min(Y(X), y) dX``; every argument
    broadcasts (one edge on a grid of corners, or one edge per listed pixel corner)."""
    direction = np.where(xb > xa, 1.0, -1.0)
    lo, hi = np.minimum(xa, xb), np.maximum(xa, xb)
    slope = (yb - ya) / (xb - xa)
    end = np.clip(x, lo, hi)  # integrate over [lo, min(hi, x)]
    length = end - lo
    y_lo = ya + slope * (lo - xa)
    y_end = ya + slope * (end - xa)
    integral_y = 0.5 * (y_lo + y_end) * length
    excess = _positive_part_integral(y_lo - y, y_end - y, length)
    return -direction * (integral_y - excess)


def coverage(
    vertices_mm: ArrayLike,
    width: int,
    height: int,
    pixel_mm: float,
    center_xy: ArrayLike = (0.0, 0.0),
) -> NDArray[np.float64]:
    """Fraction of each pixel covered by a convex polygon.

    Parameters
    ----------
    vertices_mm : array_like, shape (k, 2)
        Polygon vertices in world xy (mm), counter-clockwise, convex.
    width, height : int
        Image size in pixels.
    pixel_mm : float
        Pixel pitch, mm.
    center_xy : array_like, shape (2,)
        World point at the image centre, mm.

    Returns
    -------
    ndarray, shape (height, width)
        Values in [0, 1], row 0 at the top (largest y) as in docs/conventions.md.
    """
    v = np.asarray(vertices_mm, float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
        raise SolverError("polygon needs at least 3 finite (x, y) vertices")
    a = np.roll(v, -1, axis=0) - v
    b = np.roll(v, -2, axis=0) - np.roll(v, -1, axis=0)
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    if np.any(cross < -1e-12 * np.max(np.abs(v)) ** 2):
        raise SolverError("polygon must be convex and counter-clockwise")
    grid = PixelGrid(width, height, pixel_mm, float(center_xy[0]), float(center_xy[1]))
    x_edges, y_edges = grid.pixel_edges()
    # Work relative to the polygon's first vertex to keep the areas' rounding small.
    origin = v.mean(axis=0)
    F = _quadrant_area(v - origin, x_edges - origin[0], y_edges[::-1] - origin[1])
    # F rows follow increasing y; pixel rows follow decreasing y.
    cells = F[1:, 1:] - F[1:, :-1] - F[:-1, 1:] + F[:-1, :-1]
    return np.clip(cells[::-1] / (pixel_mm * pixel_mm), 0.0, 1.0)
