"""The pixels the whole-polygon fit uses: the band around the polygon's boundary, outliers.

:func:`edge_band` keeps the region's pixels near the initial polygon's boundary (the
fit's ``band_px`` plus five PSF sigmas); :func:`outlier_pixels` marks, after convergence, the
pixels whose residual the model does not hold, and their neighbourhood.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from solver.pixel_grid import PixelGrid

#: A pixel is an outlier when its residual exceeds this many sigmas and OUTLIER_LEVEL of the
#: level: light the model does not hold (e.g. a bright spot of a higher-order path at an
#: acute corner of the polygon, ~1.8 times the level over a few pixels at (100, 35, -20) deg).
OUTLIER_SIGMA = 8.0
OUTLIER_LEVEL = 0.02
#: Pixels within this distance of an outlier are left out with it (its blur).
OUTLIER_RADIUS_PX = 4


def outlier_pixels(r, w, a, keep, band_uv, shape):
    """Band pixels to leave out: the outliers and their neighbourhood (bool, band size)."""
    from scipy import ndimage

    big = (r * r * w > OUTLIER_SIGMA**2) & (np.abs(r) > OUTLIER_LEVEL * abs(a)) & (keep > 0)
    if not big.any():
        return big
    mask = np.zeros(shape, bool)
    mask[band_uv[big, 0], band_uv[big, 1]] = True
    rr = OUTLIER_RADIUS_PX
    yy, xx = np.mgrid[-rr:rr + 1, -rr:rr + 1]
    mask = ndimage.binary_dilation(mask, structure=xx * xx + yy * yy <= rr * rr)
    return mask[band_uv[:, 0], band_uv[:, 1]]


def edge_band(grid: PixelGrid, region: tuple[int, int, int, int], ang: NDArray,
               off: NDArray, band_px: float | None, cutoff_inc: float) -> NDArray[np.float64]:
    """1 for the region's pixels within the band around the convex polygon of the lines, else 0.

    The signed distance of a point from a convex polygon ``max_j (u_j . x - o_j)`` is exact
    inside (minus the distance to the nearest edge) and a lower bound outside; the band is
    ``|d| <= (band_px + 5 sigma) p`` with ``sigma`` the PSF's Gaussian equivalent
    (``0.235 lambda / NA = 0.47 / cutoff``).
    """
    u0, v0, w, h = region
    if band_px is None:
        return np.ones(w * h)
    half = band_half(grid, band_px, cutoff_inc)
    xs, ys = grid.pixel_centers()
    x, y = xs[u0:u0 + w][None, :], ys[v0:v0 + h][:, None]
    d = np.full((h, w), -np.inf)
    for a, o in zip(ang, off, strict=True):
        d = np.maximum(d, np.cos(a) * x + np.sin(a) * y - o)
    return (np.abs(d) <= half).astype(np.float64).ravel()


def band_half(grid: PixelGrid, band_px: float, cutoff_inc: float) -> float:
    """The edge band's half-width (mm): ``band_px`` pixels plus five PSF sigmas."""
    return band_px * grid.pixel_mm + 5.0 * 0.47 / cutoff_inc
