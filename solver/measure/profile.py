"""Pixel-integrated straight-edge profile: the fraction of a box pixel inside a line.

``F(s)`` is the distribution function of ``U(|cos|) + U(|sin|) + N(sigma)``: the box pixel's
projections on the edge normal (two uniform widths), optionally blurred by a Gaussian.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf


def _ramp2(x: NDArray, sigma: float) -> NDArray:
    """E[max(x + sigma Z, 0)^2] / 2 (second antiderivative of the Gaussian)."""
    if sigma <= 0:
        p = np.maximum(x, 0.0)
        return 0.5 * p * p
    z = x / sigma
    Phi = 0.5 * (1.0 + erf(z / np.sqrt(2.0)))
    phi = np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)
    return 0.5 * ((x * x + sigma * sigma) * Phi + x * sigma * phi)


def _ramp1(x: NDArray, sigma: float) -> NDArray:
    """E[max(x + sigma Z, 0)] (first antiderivative of the Gaussian)."""
    if sigma <= 0:
        return np.maximum(x, 0.0)
    z = x / sigma
    Phi = 0.5 * (1.0 + erf(z / np.sqrt(2.0)))
    phi = np.exp(-0.5 * z * z) / np.sqrt(2.0 * np.pi)
    return x * Phi + sigma * phi


def edge_profile(
    s: NDArray[np.float64], wx: NDArray[np.float64], wy: NDArray[np.float64], sigma: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fraction of a unit box pixel inside a straight edge, and its derivative.

    Parameters
    ----------
    s : ndarray
        Signed distance from the pixel centre to the edge line, pixels, positive when the
        centre is inside.
    wx, wy : ndarray
        ``|cos|`` and ``|sin|`` of the edge normal's azimuth (the pixel's projected widths).
    sigma : float
        Gaussian blur (pixels) convolved with the box pixel.

    Returns
    -------
    F, dF/ds : ndarray
    """
    a = np.maximum(np.maximum(wx, wy), 1e-12)
    b = np.maximum(np.minimum(wx, wy), 1e-6)
    c1, c2 = 0.5 * (a + b), 0.5 * (a - b)
    inv = 1.0 / (a * b)
    F = (_ramp2(s + c1, sigma) - _ramp2(s + c2, sigma) - _ramp2(s - c2, sigma)
         + _ramp2(s - c1, sigma)) * inv
    f = (_ramp1(s + c1, sigma) - _ramp1(s + c2, sigma) - _ramp1(s - c2, sigma)
         + _ramp1(s - c1, sigma)) * inv
    return F, f
