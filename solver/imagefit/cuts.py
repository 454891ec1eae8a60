"""Unresolved short edges of a hexagon as cuts of a corner: the fit's parameters for their lines.

A hexagon near the parallelogram transition has two opposite edges shorter than the optics
resolve (a few ``lambda / NA``). Through the PSF such an edge is a small triangle cut from the
corner ``X`` where its two neighbouring lines meet; the image measures the triangle's area
(and, weakly, its centroid), not the short line's direction. In the line's own
``(angle, offset)`` the likelihood is then a curved valley (constant area), the linearised
covariance does not describe it, and a Gauss-Newton step can push the line past the corner
(a self-intersecting polygon). The cut's parameters here are the logarithms of its two
vertices' distances from ``X`` along the neighbouring lines, ``sigma_a = log(s_a / p)`` and
``sigma_b = log(s_b / p)`` (``p`` a length scale): the area ``s_a s_b sin(beta) / 2`` is
linear in them in its logarithm, and every value is a valid convex hexagon.

Edge ``i`` runs from vertex ``i - 1`` (lines ``i - 1`` and ``i``) to vertex ``i`` (lines ``i``
and ``i + 1``), as in :mod:`solver.imagefit.lines`; ``t = (-sin angle, cos angle)`` is a line's
counter-clockwise direction. Vertex ``i - 1`` lies at ``A = X - s_a t_(i-1)`` on line ``i - 1``,
vertex ``i`` at ``B = X + s_b t_(i+1)`` on line ``i + 1``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from solver.imagefit.lines import intersect


def _corner(ang: NDArray, off: NDArray, i: int):
    """The corner ``X`` of lines ``i - 1`` and ``i + 1`` and its derivatives (2, 4) w.r.t.
    ``(angle_(i-1), offset_(i-1), angle_(i+1), offset_(i+1))``."""
    k = len(ang)
    p, q = (i - 1) % k, (i + 1) % k
    x, dx = intersect(np.array([ang[p], ang[q]]), np.array([off[p], off[q]]),
                      np.array([[0, 1]]), 2)
    return x[0], dx[0], p, q


def cut_coordinates(ang: NDArray, off: NDArray, i: int, scale: float) -> NDArray[np.float64]:
    """``(sigma_a, sigma_b)`` of edge ``i``'s line from the lines (rad, mm); ``scale`` in mm.

    Returns NaN where a distance is not positive (the lines are not a cut of that corner).
    """
    k = len(ang)
    x, _, p, q = _corner(ang, off, i)
    ends = intersect(ang, off, np.array([[(i - 1) % k, i], [i, (i + 1) % k]]), k)[0]
    tp = np.array([-np.sin(ang[p]), np.cos(ang[p])])
    tq = np.array([-np.sin(ang[q]), np.cos(ang[q])])
    s = np.array([(x - ends[0]) @ tp, (ends[1] - x) @ tq])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(s > 0, np.log(np.maximum(s, 1e-300) / scale), np.nan)


def cut_line(ang: NDArray, off: NDArray, i: int, sig: NDArray, scale: float
             ) -> tuple[float, float, NDArray[np.float64]]:
    """Edge ``i``'s line from its cut coordinates and its neighbours' lines.

    Returns
    -------
    angle, offset : float
        The line (rad, mm).
    d : ndarray, shape (2, 6)
        Derivatives of ``(angle, offset)`` w.r.t. ``(sigma_a, sigma_b, angle_(i-1),
        offset_(i-1), angle_(i+1), offset_(i+1))``.
    """
    x, dx, p, q = _corner(ang, off, i)
    sa, sb = scale * np.exp(sig[0]), scale * np.exp(sig[1])
    np_, nq = np.array([np.cos(ang[p]), np.sin(ang[p])]), np.array([np.cos(ang[q]), np.sin(ang[q])])
    tp, tq = np.array([-np_[1], np_[0]]), np.array([-nq[1], nq[0]])
    a = x - sa * tp
    b = x + sb * tq
    # d/d(sigma_a, sigma_b, angle_p, offset_p, angle_q, offset_q); dt/dangle = -n.
    da = np.zeros((2, 6))
    db = np.zeros((2, 6))
    da[:, 2:] = dx
    db[:, 2:] = dx
    da[:, 0] = -sa * tp
    da[:, 2] += sa * np_
    db[:, 1] = sb * tq
    db[:, 4] -= sb * nq
    d = b - a
    dd = db - da
    L2 = float(d @ d)
    n = np.array([d[1], -d[0]]) / np.sqrt(L2)
    t = np.array([-n[1], n[0]])
    angle = float(np.arctan2(n[1], n[0]))
    dang = (d[0] * dd[1] - d[1] * dd[0]) / L2
    doff = (t @ a) * dang + n @ da
    return angle, float(n @ a), np.stack([dang, doff])


#: An edge is unresolved when it is shorter than this many times the blur's length scale,
#: ``max(lambda / NA, p)`` (``lambda / NA = 2 / cutoff_incoherent``; the pixel where it is the
#: larger). Measured (docs/imagefit.md, "Unresolved short edges"): the linearised covariance of
#: a free line misdescribes the likelihood at 2.3 to 3.8 px (0.6 to 1.05 lambda / NA at NA
#: 0.0087, 0.02 mm pixels), not at 7.8 px, and the short lines add under 1 % to the pose
#: information below 2.2 lambda / NA.
UNRESOLVED_FACTOR = 2.0


def unresolved_pair(verts: NDArray[np.float64], length_mm: float) -> int | None:
    """The opposite pair ``(i, i + 3)`` of a hexagon whose mean edge length is below
    ``length_mm`` (the shorter pair if several), or None (also for other than six edges)."""
    k = len(verts)
    if k != 6:
        return None
    lengths = np.linalg.norm(verts - np.roll(verts, 1, axis=0), axis=1)
    pair = 0.5 * (lengths[:3] + lengths[3:])
    i = int(np.argmin(pair))
    return i if pair[i] < length_mm else None


class LineParameters:
    """The fit's parameters ``q`` and the model's ``th`` (lines, then levels and the rest).

    ``q`` equals ``th`` except for the ``cuts`` edges, whose two slots hold their cut
    coordinates ``(sigma_a, sigma_b)`` (module docstring) instead of ``(angle, offset)``.
    """

    def __init__(self, k: int, cuts: list[int], scale: float) -> None:
        self.k, self.cuts, self.scale = k, list(cuts), float(scale)

    def from_model(self, th: NDArray[np.float64]) -> NDArray[np.float64]:
        """``q`` of the model parameters ``th`` (NaN cut coordinates: not a cut)."""
        q = np.array(th, float)
        ang, off = th[0:2 * self.k:2], th[1:2 * self.k:2]
        for i in self.cuts:
            q[2 * i:2 * i + 2] = cut_coordinates(ang, off, i, self.scale)
        return q

    def to_model(self, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``th`` of ``q`` and the Jacobian ``d th / d q`` (P, P)."""
        th = np.array(q, float)
        M = np.eye(q.size)
        k = self.k
        for i in self.cuts:
            a_i, o_i, d = cut_line(q[0:2 * k:2], q[1:2 * k:2], i, q[2 * i:2 * i + 2], self.scale)
            th[2 * i], th[2 * i + 1] = a_i, o_i
            p, r = (i - 1) % k, (i + 1) % k
            rows = [2 * i, 2 * i + 1]
            M[rows, :] = 0.0
            M[np.ix_(rows, [2 * i, 2 * i + 1, 2 * p, 2 * p + 1, 2 * r, 2 * r + 1])] = d
        return th, M

    def damping_frame(self, th: NDArray[np.float64], verts: NDArray[np.float64]
                      ) -> NDArray[np.float64]:
        """``T`` with ``dq = T dq'``: each free line's offset measured at its edge's midpoint.

        A line's ``(angle, offset)`` about the world origin are nearly collinear (the offset
        moves by the lever ``t . m`` per radian; correlation -0.99998 for a 2.7 px edge 80 px
        from the origin), so Levenberg-Marquardt's diagonal damping acts on the wrong
        directions; at the midpoint ``m`` they are the line's direction and position.
        """
        k = self.k
        T = np.eye(th.size)
        mid = 0.5 * (verts + np.roll(verts, 1, axis=0))
        a = th[0:2 * k:2]
        lever = -np.sin(a) * mid[:, 0] + np.cos(a) * mid[:, 1]
        free = np.array([i for i in range(k) if i not in self.cuts], int)
        T[2 * free + 1, 2 * free] = lever[free]
        return T
