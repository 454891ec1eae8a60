"""Measured edge lines of a batch of images, the input of the inversion."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.errors import SolverError


@dataclass(frozen=True)
class LineFeatures:
    """Measured edge lines of a batch of images (world frame, radians and mm).

    Attributes
    ----------
    angle : ndarray, shape (N, m)
        Outward normal azimuth of each measured line.
    offset : ndarray, shape (N, m)
        The line is ``(cos angle, sin angle) . w = offset`` (w world xy, mm).
    cov : ndarray, shape (N, m, 2, 2)
        Covariance of ``(angle, offset)``.
    valid : ndarray of bool, shape (N, m)
        Which entries hold a measured line (4 or 6 per row, in opposite pairs).
    """

    angle: NDArray[np.float64]
    offset: NDArray[np.float64]
    cov: NDArray[np.float64]
    valid: NDArray[np.bool_]

    @classmethod
    def from_arrays(
        cls,
        angle: ArrayLike,
        offset: ArrayLike,
        cov: ArrayLike | None = None,
        valid: ArrayLike | None = None,
        sigma_angle: float = 1e-5,
        sigma_offset: float = 1e-4,
    ) -> LineFeatures:
        """Build features from arrays; without ``cov`` the lines are independent with the given
        standard deviations (rad, mm)."""
        ang = np.atleast_2d(np.asarray(angle, float))
        off = np.atleast_2d(np.asarray(offset, float))
        if ang.shape != off.shape:
            raise SolverError(f"angle {ang.shape} and offset {off.shape} shapes differ")
        if cov is None:
            cv = np.zeros(ang.shape + (2, 2))
            cv[..., 0, 0] = sigma_angle**2
            cv[..., 1, 1] = sigma_offset**2
        else:
            cv = np.asarray(cov, float).reshape(ang.shape + (2, 2))
        ok = np.isfinite(ang) & np.isfinite(off) & np.all(np.isfinite(cv), axis=(-1, -2))
        if valid is not None:
            ok &= np.atleast_2d(np.asarray(valid, bool))
        return cls(ang, off, cv, ok)

    def rows(self, r: slice | NDArray) -> LineFeatures:
        """The features of rows ``r`` (a slice or an index array)."""
        return LineFeatures(self.angle[r], self.offset[r], self.cov[r], self.valid[r])


def line_weights(
    cov: NDArray[np.float64], valid: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Inverse 2x2 covariances as ``(w_aa, w_ao, w_oo)`` stacked, (3, N, m), zero where invalid
    or not positive definite; and the mask of usable lines (N, m)."""
    a, b, d = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    det = a * d - b * b
    good = valid & (det > 0) & (a > 0) & (d > 0)
    det = np.where(good, det, 1.0)
    W = np.stack([d / det, -b / det, a / det], 0)
    return np.where(good[None], W, 0.0), good


def curvature_inflated(offset: ArrayLike, cov: ArrayLike) -> NDArray[np.float64]:
    """Line covariances with the second-order offset of a line's rotation added.

    A line ``(angle, offset)`` that is well placed at one point ``P`` of it but poorly
    oriented (a short edge: an edge shorter than the point spread leaves its angle to
    thousands of arcseconds, with ``corr(angle, offset)`` near -1) errs by rotations about
    ``P``. Its covariance holds that as the straight direction ``d offset = s0 d angle``
    (``s0 = C_ao / C_aa``), but a rotation by ``delta`` about ``P`` moves the offset by
    ``s0 sin(delta) - o_P (1 - cos(delta))``, ``o_P`` the distance of ``P`` from the world
    origin along the normal: the second-order part ``o_P delta^2 / 2`` leaves the straight
    direction, where the covariance allows only the well-placed point's own error, and a
    2-sigma rotation (sample 7 of optics_check_coherent: two 3-px edges, 2 to 4 degrees) reads
    as hundreds of sigma. Here its size at one sigma, ``|o| C_aa / 2``, is added in quadrature
    to the offset's variance across the pivot (``C_oo``); a line known to 10 arcsec at 5 mm from
    the origin gains 6e-9 mm: nothing.

    Parameters
    ----------
    offset : array_like, shape (...)
        Line offsets, mm.
    cov : array_like, shape (..., 2, 2)
        Covariances of ``(angle, offset)``.

    Returns
    -------
    ndarray, shape (..., 2, 2)
    """
    cv = np.array(cov, dtype=float)
    nl = 0.5 * np.abs(np.asarray(offset, float)) * cv[..., 0, 0]
    cv[..., 1, 1] += np.where(np.isfinite(nl), nl * nl, 0.0)
    return cv
