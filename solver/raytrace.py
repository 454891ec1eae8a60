"""An independent ray trace of the solid cube corner, in numpy (the judge of the forward model).

This traces the actual light path with no appeal to the point-inversion argument of
:mod:`solver.forward`: each ray of the collimated beam (travelling along -z) is intersected with
the entrance face, refracted by Snell's law, then repeatedly carried to the nearest face of the
glass tetrahedron it moves towards (a convex body, so that face is where the ray leaves the
current segment), mirror-reflected there if it is a back face, and refracted out when it reaches
the entrance face again. All in world coordinates and float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner, edge_directions

#: Reflections followed before a ray is given up on (a ray meets each back face at most once).
MAX_BOUNCES = 8


@dataclass(frozen=True)
class TraceResult:
    """Where each traced ray went.

    Attributes
    ----------
    entered : ndarray of bool, shape (N,)
        The ray met the entrance face inside its triangle.
    exit_point : ndarray, shape (N, 3)
        World point where the ray left through the entrance face (NaN if it never did).
    exit_direction : ndarray, shape (N, 3)
        Unit world direction after leaving (NaN if it never left, or was totally reflected).
    faces : ndarray of int, shape (N, MAX_BOUNCES)
        Back faces hit in order (k = index of the edge e_k normal to the face), -1 padding.
    n_reflections : ndarray of int, shape (N,)
        Number of back-face reflections before the ray reached the entrance face.
    """

    entered: NDArray[np.bool_]
    exit_point: NDArray[np.float64]
    exit_direction: NDArray[np.float64]
    faces: NDArray[np.int_]
    n_reflections: NDArray[np.int_]

    def returned(self, tolerance: float = 1e-9) -> NDArray[np.bool_]:
        """Rays that came back along +z (retro-reflected), within ``tolerance`` in direction."""
        d = self.exit_direction
        ok = np.all(np.isfinite(d), axis=-1)
        dz = np.where(ok, d[..., 2], -1.0)
        return self.entered & ok & (dz >= 1.0 - tolerance)


def _refract(
    d: NDArray[np.float64], normal: NDArray[np.float64], eta: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Snell refraction of unit directions ``d`` at a surface with unit ``normal`` facing them.

    ``eta`` is n_incident / n_transmitted. Returns the refracted directions and a mask of rays
    that were totally internally reflected (whose direction is then NaN).
    """
    cos_i = -np.sum(d * normal, axis=-1)
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    tir = sin2_t > 1.0
    cos_t = np.sqrt(np.where(tir, 0.0, 1.0 - sin2_t))
    out = eta * d + (eta * cos_i - cos_t)[..., None] * normal
    return np.where(tir[..., None], np.nan, out), tir


def _inside_triangle(p: NDArray[np.float64], tri: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether points ``p`` (N, 3) on the triangle's plane lie inside triangle ``tri`` (3, 3)."""
    a, b, c = tri
    normal = np.cross(b - a, c - a)
    signs = [
        np.sum(np.cross(q1 - q0, p - q0) * normal, axis=-1) >= 0
        for q0, q1 in ((a, b), (b, c), (c, a))
    ]
    return signs[0] & signs[1] & signs[2]


def trace(
    R: ArrayLike,
    cube: CubeCorner,
    xy: ArrayLike,
    t: ArrayLike = (0.0, 0.0, 0.0),
    start_z: float | None = None,
) -> TraceResult:
    """Trace rays of the collimated beam through the cube corner.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    cube : CubeCorner
    xy : array_like, shape (N, 2)
        World xy where each ray of the beam (travelling along -z) starts, mm.
    t : array_like, shape (3,)
        World position of the apex, mm.
    start_z : float, optional
        World z of the rays' start plane; default well above the cube corner.

    Returns
    -------
    TraceResult
    """
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    xy = np.atleast_2d(np.asarray(xy, float))
    N = xy.shape[0]
    e = edge_directions() @ R.T  # world edge directions (rows)
    tri = cube.l * np.sqrt(3.0) * e + t  # world entrance-face vertices
    n_entrance = R[:, 2]  # outward normal of the entrance face
    z0 = t[2] + 4.0 * cube.l if start_z is None else start_z
    origin = np.column_stack([xy, np.full(N, z0)])
    d = np.tile([0.0, 0.0, -1.0], (N, 1))

    # Entrance face.
    denom = d @ n_entrance
    s = ((tri[0] - origin) @ n_entrance) / denom
    p = origin + s[:, None] * d
    entered = (denom < 0) & (s > 0) & _inside_triangle(p, tri)
    d, _ = _refract(d, n_entrance, 1.0 / cube.n)

    # Faces of the tetrahedron as planes  normal . x = offset  with outward normals.
    normals = np.vstack([-e, n_entrance[None, :]])  # back face k has inward normal e_k
    offsets = np.concatenate([-e @ t, [n_entrance @ tri[0]]])
    faces = np.full((N, MAX_BOUNCES), -1)
    n_refl = np.zeros(N, dtype=int)
    alive = entered.copy()
    exit_point = np.full((N, 3), np.nan)
    exit_dir = np.full((N, 3), np.nan)
    for bounce in range(MAX_BOUNCES + 1):
        if not alive.any():
            break
        rate = d @ normals.T  # (N, 4): > 0 where the ray moves towards that face
        dist = (offsets[None, :] - p @ normals.T) / np.where(rate > 0, rate, 1.0)
        dist = np.where(rate > 0, np.maximum(dist, 0.0), np.inf)
        face = np.argmin(dist, axis=1)
        step = dist[np.arange(N), face]
        p = np.where(alive[:, None], p + step[:, None] * d, p)
        at_exit = alive & (face == 3)
        if at_exit.any():
            out, _ = _refract(d[at_exit], -n_entrance, cube.n)
            exit_point[at_exit] = p[at_exit]
            exit_dir[at_exit] = out
            alive &= ~at_exit
        reflect = alive & (face < 3)
        if bounce == MAX_BOUNCES:
            break
        nrm = normals[face]
        d = np.where(reflect[:, None], d - 2.0 * np.sum(d * nrm, -1)[:, None] * nrm, d)
        faces[reflect, np.minimum(n_refl[reflect], MAX_BOUNCES - 1)] = face[reflect]
        n_refl += reflect
    return TraceResult(entered, exit_point, exit_dir, faces, n_refl)
