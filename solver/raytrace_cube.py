"""An independent ray trace of a real cube corner (every feature of :class:`CubeCorner`).

The judge of :mod:`solver.forward_cut`: no unfolding, no point inversion, no slabs. Each ray of
the collimated beam (travelling along world ``-z``) is taken into the body frame and followed
through the actual surfaces, all in float64:

1. the mount's circular hole in the plane ``z_b = l + mount_height`` (outside it: blocked);
2. the entrance face (the plane through ``(0, 0, l)`` with the wedged normal), where the ray
   must land on the clear face: inside every back face's half-space, inside the cut's prism,
   and at least ``entrance_chamfer_mm`` (in body xy) from the clear face's outline; Snell in
   (index ``n``; a hollow corner has ``n = 1``);
3. inside the convex body bounded by the back faces (mirrors, normals with the dihedral
   errors), the dihedral-edge chamfer planes (absorbing), the cut's walls (a cylinder or six
   planes, absorbing) and the entrance plane: the ray goes to the nearest surface it moves
   towards, is mirror-reflected at a back face and lost at any other surface but the entrance;
4. at the entrance plane again: the clear-face test, Snell out (total reflection: lost), and
   the mount's hole once more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner

#: Reflections followed before a ray is given up on (a ray meets each back face at most once).
MAX_BOUNCES = 8
#: Surface codes of :attr:`CubeTrace.lost_at`.
LOST_NONE, LOST_MOUNT_IN, LOST_FACE_IN, LOST_CHAMFER, LOST_WALL, LOST_FACE_OUT, LOST_TIR, \
    LOST_MOUNT_OUT, LOST_BOUNCES, LOST_STRAY = range(10)


@dataclass(frozen=True)
class CubeTrace:
    """Where each traced ray went (world frame, mm).

    Attributes
    ----------
    returned : ndarray of bool, shape (N,)
        The ray met each back face once, left through the clear entrance face and passed
        the mount (one of the six retroreflected sub-beams).
    exit_point : ndarray, shape (N, 3)
        World point where the ray left the entrance face (NaN where it did not).
    exit_direction : ndarray, shape (N, 3)
        Unit world direction after leaving (NaN where it did not).
    faces : ndarray of int, shape (N, MAX_BOUNCES)
        Back faces hit, in order (-1 padding).
    n_reflections : ndarray of int, shape (N,)
    lost_at : ndarray of int, shape (N,)
        Where the ray was lost (``LOST_*`` codes; ``LOST_NONE`` for returned rays).
    """

    returned: NDArray[np.bool_]
    exit_point: NDArray[np.float64]
    exit_direction: NDArray[np.float64]
    faces: NDArray[np.int_]
    n_reflections: NDArray[np.int_]
    lost_at: NDArray[np.int_]


def _refract(d: NDArray, normal: NDArray, eta: float) -> tuple[NDArray, NDArray]:
    """Snell refraction of unit ``d`` at a surface whose unit ``normal`` faces the rays."""
    cos_i = -(d @ normal)
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    tir = sin2_t > 1.0
    cos_t = np.sqrt(np.where(tir, 0.0, 1.0 - sin2_t))
    return eta * d + (eta * cos_i - cos_t)[:, None] * normal, tir


def _clear_face(cube: CubeCorner, p: NDArray, normals: NDArray) -> NDArray[np.bool_]:
    """Points ``p`` (N, 3) of the entrance plane on its clear (transmitting) part."""
    u = cube.entrance_chamfer_mm
    xy = p[:, :2]
    ok = cube.cut_contains(xy, margin=u) if cube.cut != "triangle" else np.ones(len(p), bool)
    # Inside every back face's half-space; for the triangle cut its sides (the faces' traces
    # on the entrance plane) are also where the border of width u is measured, in body xy.
    nw = cube.entrance_normal()
    for f in normals:
        # Trace of f . x = 0 on the plane z = l - (nw_x x + nw_y y) / nw_z, as a line in xy.
        g = f[:2] - f[2] * nw[:2] / nw[2]
        c0 = f[2] * cube.l
        dist = (xy @ g + c0) / np.linalg.norm(g)
        ok &= dist >= (u if cube.cut == "triangle" else 0.0)
    return ok


def _mount_ok(cube: CubeCorner, p: NDArray, direction: NDArray) -> NDArray[np.bool_]:
    """Whether the air ray through ``p`` along ``direction`` passes the mount's hole."""
    if cube.mount_diameter_mm is None:
        return np.ones(len(p), bool)
    zm = cube.l + cube.mount_height_mm
    s = (zm - p[:, 2]) / direction[:, 2]
    q = p[:, :2] + s[:, None] * direction[:, :2] - cube.cut_center - cube.mount_center_mm
    return np.hypot(q[:, 0], q[:, 1]) <= cube.mount_diameter_mm / 2.0


def _wall_distance(cube: CubeCorner, p: NDArray, d: NDArray) -> NDArray:
    """Distance along ``d`` to the cut's wall for points ``p`` inside the prism (inf: none)."""
    if cube.cut == "triangle":
        return np.full(len(p), np.inf)
    q = p[:, :2] - cube.cut_center
    v = d[:, :2]
    r = cube.cut_inradius
    if cube.cut == "round":
        a = np.sum(v * v, axis=1)
        b = np.sum(q * v, axis=1)
        c = np.sum(q * q, axis=1) - r * r
        disc = np.sqrt(np.maximum(b * b - a * c, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(a > 0, (-b + disc) / a, np.inf)
        return np.maximum(s, 0.0)
    m = cube.cut_normals()
    rate = v @ m.T
    with np.errstate(divide="ignore"):
        dist = np.where(rate > 0, (r - q @ m.T) / np.where(rate > 0, rate, 1.0), np.inf)
    return np.maximum(dist, 0.0).min(axis=1)


def beam_on_entrance(
    R: NDArray, cube: CubeCorner, xy: ArrayLike, t: NDArray
) -> tuple[NDArray, NDArray, NDArray[np.int_]]:
    """Carry the beam's rays (world ``-z``) through the mount to the entrance plane.

    Parameters
    ----------
    R : ndarray, shape (3, 3)
        Body-to-world rotation.
    cube : CubeCorner
    xy : array_like, shape (N, 2)
        World xy of each ray, mm.
    t : ndarray, shape (3,)
        World position of the apex, mm.

    Returns
    -------
    p : ndarray, shape (N, 3)
        Body-frame point where each ray meets the entrance plane, mm.
    d : ndarray, shape (N, 3)
        The rays' (air) direction in the body frame, unit.
    lost : ndarray of int, shape (N,)
        ``LOST_MOUNT_IN``, ``LOST_FACE_IN`` (off the clear face) or ``LOST_NONE`` (entered).
    """
    xy = np.atleast_2d(np.asarray(xy, float))
    N = len(xy)
    lost = np.full(N, LOST_NONE)
    # Body frame: start points far above the corner, direction -R^T z.
    start = np.column_stack([xy, np.full(N, t[2] + 10.0 * cube.l + 10.0)])
    p = (start - t) @ R
    d = np.tile(-R[2, :], (N, 1))
    alive = _mount_ok(cube, p, d)
    lost[~alive] = LOST_MOUNT_IN
    nw = cube.entrance_normal()
    off_w = cube.l * nw[2]
    s = (off_w - p @ nw) / (d @ nw)
    p = p + s[:, None] * d
    face_ok = _clear_face(cube, p, cube.face_normals()) & (d @ nw < 0)
    lost[alive & ~face_ok] = LOST_FACE_IN
    return p, d, lost


def body_planes(cube: CubeCorner) -> tuple[NDArray, NDArray]:
    """The planes bounding the glass, ``nrm[k] . x <= off[k]`` inside (body frame, mm).

    Returns
    -------
    nrm : ndarray, shape (K, 3)
        Outward unit normals: 0-2 the back faces (``-face_normals()``), 3 the entrance
        plane, 4-6 the dihedral-edge chamfers (only with ``chamfer_mm > 0``).
    off : ndarray, shape (K,)
    """
    f = cube.face_normals()
    nw = cube.entrance_normal()
    planes = [(-f[k], 0.0) for k in range(3)]
    planes.append((nw, cube.l * nw[2]))
    if cube.chamfer_mm > 0:
        for k in range(3):
            b = f[(k + 1) % 3] + f[(k + 2) % 3]
            planes.append((-b / np.linalg.norm(b), -cube.chamfer_mm / 2.0))
    return np.array([pl[0] for pl in planes]), np.array([pl[1] for pl in planes])


def next_surface(
    cube: CubeCorner, p: NDArray, d: NDArray, nrm: NDArray, off: NDArray
) -> tuple[NDArray, NDArray[np.int_], NDArray[np.bool_]]:
    """The surface each ray inside the glass meets next (the nearest one it moves towards).

    Parameters
    ----------
    cube : CubeCorner
    p, d : ndarray, shape (N, 3)
        Body-frame points (inside or on the glass, mm) and unit directions.
    nrm, off : ndarray
        :func:`body_planes`.

    Returns
    -------
    step : ndarray, shape (N,)
        Distance to it, mm.
    hit : ndarray of int, shape (N,)
        The plane's index in ``nrm`` (meaningless where ``at_wall``).
    at_wall : ndarray of bool, shape (N,)
        The cut's wall comes first.
    """
    rate = d @ nrm.T
    dist = np.where(rate > 0, (off - p @ nrm.T) / np.where(rate > 0, rate, 1.0), np.inf)
    dist = np.maximum(dist, 0.0)
    wall = _wall_distance(cube, p, d)
    hit = np.argmin(dist, axis=1)
    step = dist[np.arange(len(p)), hit]
    at_wall = wall < step
    return np.minimum(step, wall), hit, at_wall


def trace_cube(
    R: ArrayLike, cube: CubeCorner, xy: ArrayLike, t: ArrayLike = (0.0, 0.0, 0.0)
) -> CubeTrace:
    """Trace rays of the collimated beam through ``cube`` at pose ``(R, t)``.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    cube : CubeCorner
    xy : array_like, shape (N, 2)
        World xy of each ray of the beam (travelling along ``-z``), mm.
    t : array_like, shape (3,)
        World position of the apex, mm.

    Returns
    -------
    CubeTrace
    """
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    p, d, lost = beam_on_entrance(R, cube, xy, t)
    N = len(p)
    alive = lost == LOST_NONE
    nw = cube.entrance_normal()
    d, _ = _refract(d, nw, 1.0 / cube.n)
    f = cube.face_normals()
    nrm, off = body_planes(cube)
    faces = np.full((N, MAX_BOUNCES), -1)
    n_refl = np.zeros(N, dtype=int)
    exit_point = np.full((N, 3), np.nan)
    exit_dir = np.full((N, 3), np.nan)
    inside = alive.copy()
    for _ in range(MAX_BOUNCES + 1):
        if not inside.any():
            break
        step, hit, at_wall = next_surface(cube, p, d, nrm, off)
        p = np.where(inside[:, None], p + step[:, None] * d, p)
        gone = inside & (at_wall | (hit >= 4))
        lost[gone] = np.where(at_wall[gone], LOST_WALL, LOST_CHAMFER)
        inside &= ~gone
        out = inside & (hit == 3)
        if out.any():
            ok = _clear_face(cube, p[out], f)
            dout, tir = _refract(d[out], -nw, cube.n)
            idx = np.flatnonzero(out)
            good = ok & ~tir
            exit_point[idx[good]] = p[idx[good]]
            exit_dir[idx[good]] = dout[good]
            lost[idx[~ok]] = LOST_FACE_OUT
            lost[idx[ok & tir]] = LOST_TIR
            inside &= ~out
        refl = inside & (hit < 3)
        fn = f[np.minimum(hit, 2)]
        d = np.where(refl[:, None], d - 2.0 * np.sum(d * fn, axis=1)[:, None] * fn, d)
        faces[refl, np.minimum(n_refl[refl], MAX_BOUNCES - 1)] = hit[refl]
        n_refl += refl
    lost[inside] = LOST_BOUNCES
    left = np.all(np.isfinite(exit_point), axis=1)
    mount = np.zeros(N, bool)
    mount[left] = _mount_ok(cube, exit_point[left], exit_dir[left])
    lost[left & ~mount] = LOST_MOUNT_OUT
    # A retroreflected ray has met each back face once; one that left after fewer reflections
    # goes elsewhere (a stray beam, outside any telecentric acceptance).
    three = (n_refl == 3) & (np.sort(faces[:, :3], axis=1) == [0, 1, 2]).all(axis=1)
    lost[left & mount & ~three] = LOST_STRAY
    returned = left & mount & three
    world_p = exit_point @ R.T + t
    world_d = exit_dir @ R.T
    return CubeTrace(returned, world_p, world_d, faces, n_refl, lost)
