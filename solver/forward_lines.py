"""The dark lines of a chamfered cube corner, and the exact membership test of the image.

Dark lines (docs/cube_corners.md, "The dark lines")
---------------------------------------------------
Unfold the path: the ray from ``P`` is the straight line ``a(P) + s g`` in cube coordinates,
and the bevel on edge ``e_k`` (between faces ``i`` and ``j``; the glass keeps
``c_i + c_j >= delta``, ``delta = w / sqrt 2`` for a strip of width ``w``) unfolds to the
square prism ``|c_i| + |c_j| < delta`` round the whole line ``R e_k``. The convex, piecewise
linear ``|c_i(s)| + |c_j(s)|`` is smallest at a kink, where it is
``|a_j g_i - a_i g_j| / max(|g_i|, |g_j|)``, so the ray is darkened when

    |F_k(P)| < delta max(|g_i|, |g_j|),      F_k(P) = g_i a_j(P) - g_j a_i(P),

a band about the line ``F_k = 0``: the projection of the edge along ``d`` onto the entrance
surface. It passes through ``B`` (``a(B) = lam g``) and is mapped onto itself by the point
reflection through ``B``, so each edge gives ONE band through the image of ``B`` (the
centroid), crossing the whole region. The band is exact except where the kink falls outside
the path (the ray's ends), within ``~w`` of the points where the edge line leaves the region;
:func:`returned_mask` keeps even that exact.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.forward_cut import face_constraints
from solver.forward_geometry import (
    EntranceGeometry,
    entrance_geometry,
    path_points,
    unfolded_exit_time,
)


@dataclass(frozen=True)
class DarkLine:
    """The image of one chamfered edge: the band ``|normal . w - offset| < half_width``.

    Attributes
    ----------
    edge : int
        ``k`` of the edge ``e_k``.
    normal : ndarray (2,)
        Unit normal in the image, azimuth in [0, 180) deg.
    offset : float
        Signed distance of the band's centre line from the world origin, mm.
    half_width : float
        Half the band's width in the image, mm (0 without a chamfer).
    """

    edge: int
    normal: NDArray[np.float64]
    offset: float
    half_width: float

    @property
    def normal_angle(self) -> float:
        """Azimuth of the normal, radians in [0, pi)."""
        return float(np.mod(np.arctan2(self.normal[1], self.normal[0]), np.pi))


def dark_line_body(geo: EntranceGeometry, k: int) -> tuple[NDArray, float, float]:
    """``(nu, kappa, scale)``: ``F_k(P) = nu . P + kappa``; the band is ``|F_k| < delta scale``."""
    i, j = (k + 1) % 3, (k + 2) % 3
    g = geo.g
    nu = g[i] * geo.alpha[j] - g[j] * geo.alpha[i]
    kappa = g[i] * geo.beta[j] - g[j] * geo.beta[i]
    return nu, float(kappa), float(max(abs(g[i]), abs(g[j])))


def dark_lines(R: ArrayLike, cube: CubeCorner, t_xy: ArrayLike | None = None) -> list[DarkLine]:
    """The three dark lines of ``cube`` at rotation ``R`` in the image (ideal faces)."""
    return geometry_dark_lines(entrance_geometry(R, cube, t_xy), cube)


def geometry_dark_lines(geo: EntranceGeometry, cube: CubeCorner) -> list[DarkLine]:
    """The three dark lines of a trip through ``cube`` whose entry is mapped to the image by
    ``geo`` (``geo.M``, ``geo.c``) and whose direction inside is ``geo.g = E d``: the
    :func:`dark_lines` of the beam's own trip; with another ``g`` (a ``dataclasses.replace``)
    those of another trip that starts on the entrance face (a ghost's face-mirrored one)."""
    delta = cube.chamfer_mm / math.sqrt(2.0)
    Minv = np.linalg.inv(geo.M)
    out = []
    for k in range(3):
        nu, kappa, scale = dark_line_body(geo, k)
        n_img = Minv.T @ nu  # F = n_img . w - n_img . c + kappa
        size = float(np.linalg.norm(n_img))
        normal = n_img / size
        offset = (float(n_img @ geo.c) - kappa) / size
        if np.mod(np.arctan2(normal[1], normal[0]), 2 * np.pi) >= np.pi:
            normal, offset = -normal, -offset
        out.append(DarkLine(k, normal, offset, delta * scale / size))
    return out


def returned_mask(R: ArrayLike, cube: CubeCorner, w: ArrayLike,
                  t_xy: ArrayLike | None = None) -> NDArray[np.bool_]:
    """Whether the beam's ray at image point ``w`` (N, 2) returns, by the forward model.

    Exact for every feature but the dihedral errors (ideal faces): ``P`` and ``Q = 2 B - P``
    in the clear face, the reflection points inside the cut's prism, no chamfer met.
    """
    geo = entrance_geometry(R, cube, t_xy)
    P = geo.to_body(np.atleast_2d(np.asarray(w, float)))
    con = face_constraints(geo, cube)
    ok = np.ones(len(P), bool)
    for X in (P, 2.0 * geo.B - P):
        ok &= np.all(X @ con.m.T <= con.o, axis=1)
        for A, b, rho in zip(con.A, con.b, con.rho, strict=True):
            ok &= np.linalg.norm(X @ A.T + b, axis=1) <= rho
    if cube.cut != "triangle":
        pts = path_points(geo, cube, P)[:, :, :2]
        ok &= np.all(cube.cut_contains(pts), axis=1)
    if cube.chamfer_mm > 0:
        delta = cube.chamfer_mm / math.sqrt(2.0)
        a = P @ geo.alpha.T + geo.beta
        S = unfolded_exit_time(geo, cube, P)
        cand = [np.zeros(len(P)), S] + [np.clip(-a[:, m] / geo.g[m], 0.0, S) for m in range(3)]
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            low = np.min([np.abs(a[:, i] + s * geo.g[i]) + np.abs(a[:, j] + s * geo.g[j])
                          for s in cand], axis=0)
            ok &= low >= delta
    return ok
