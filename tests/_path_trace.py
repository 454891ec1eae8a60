"""An independent float64 ray trace of the cube corner with internal reflections at the entrance
face and the optical path length accumulated segment by segment (the judge of
:mod:`cornersim.render.paths`).

Unlike :mod:`solver.raytrace` it does not stop at the first arrival at the entrance face: there
the ray is reflected back into the glass until its ``trips``-th arrival, where it is refracted
out. Nothing here uses the point-reflection argument or the closed forms it checks.
"""

from __future__ import annotations

import numpy as np

from solver.cube_corner import CubeCorner, edge_directions


def _refract(d, normal, eta):
    """Snell: unit ``d`` through a surface whose unit ``normal`` faces it, ``eta = n_i / n_t``."""
    cos_i = -np.sum(d * normal, axis=-1)
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    cos_t = np.sqrt(np.maximum(1.0 - sin2_t, 0.0))
    return eta * d + (eta * cos_i - cos_t)[..., None] * normal


def trace_opl(R, cube: CubeCorner, xy, t=(0.0, 0.0, 0.0), trips: int = 1):
    """Trace beam rays (travelling along world -z, starting at world xy) to their ``trips``-th
    arrival at the entrance face from inside, and out.

    Returns ``(opl, exit_point, exit_direction, back_hits)``: the optical path (mm) from the
    world plane z = 0 to the glass and back to z = 0 (signed: path above the plane counts
    negative), the world exit point and direction, and the number of back-face reflections;
    NaN / -1 for rays that miss the entrance triangle.
    """
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    xy = np.atleast_2d(np.asarray(xy, float))
    N = xy.shape[0]
    e = edge_directions() @ R.T
    tri = cube.l * np.sqrt(3.0) * e + t
    n_ent = R[:, 2]
    origin = np.column_stack([xy, np.zeros(N)])  # on the reference plane z = 0
    d = np.tile([0.0, 0.0, -1.0], (N, 1))
    s = ((tri[0] - origin) @ n_ent) / (d @ n_ent)  # signed: < 0 if the face is above z = 0
    p = origin + s[:, None] * d
    a, b, c = tri
    nrm = np.cross(b - a, c - a)
    inside = np.ones(N, bool)
    for q0, q1 in ((a, b), (b, c), (c, a)):
        inside &= np.sum(np.cross(q1 - q0, p - q0) * nrm, axis=-1) >= 0
    opl = s.copy()
    d = _refract(d, n_ent, 1.0 / cube.n)
    normals = np.vstack([-e, n_ent[None, :]])
    offsets = np.concatenate([-e @ t, [n_ent @ tri[0]]])
    arrivals = np.zeros(N, int)
    back = np.zeros(N, int)
    out_p = np.full((N, 3), np.nan)
    out_d = np.full((N, 3), np.nan)
    alive = inside.copy()
    for _ in range(8 * trips + 8):
        if not alive.any():
            break
        rate = d @ normals.T
        dist = (offsets[None, :] - p @ normals.T) / np.where(rate > 0, rate, 1.0)
        dist = np.where(rate > 0, np.maximum(dist, 0.0), np.inf)
        face = np.argmin(dist, axis=1)
        step = dist[np.arange(N), face]
        p = np.where(alive[:, None], p + step[:, None] * d, p)
        opl = np.where(alive, opl + cube.n * step, opl)
        at_ent = alive & (face == 3)
        arrivals += at_ent
        leave = at_ent & (arrivals == trips)
        if leave.any():
            dout = _refract(d[leave], -n_ent, cube.n)
            out_p[leave], out_d[leave] = p[leave], dout
            opl[leave] += (0.0 - p[leave, 2]) / dout[:, 2]  # back up to z = 0
            alive &= ~leave
        back += alive & (face < 3)
        fn = normals[face]
        d = np.where(alive[:, None], d - 2.0 * np.sum(d * fn, -1)[:, None] * fn, d)
    opl = np.where(inside & ~alive, opl, np.nan)
    return opl, out_p, out_d, np.where(inside, back, -1)
