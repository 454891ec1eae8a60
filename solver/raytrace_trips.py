"""An independent multi-trip ray trace of an uncoated solid cube corner (the renderer's judge).

:func:`solver.raytrace_cube.trace_cube` stops at one trip: a ray meeting the entrance face from
inside leaves or is lost. Here every ray of the collimated beam (world ``-z``) is followed
through the same surfaces (:func:`solver.raytrace_cube.beam_on_entrance`,
:func:`~solver.raytrace_cube.body_planes`, :func:`~solver.raytrace_cube.next_surface`), in
float64, for a fixed number of surface hits, and at every hit of an uncoated glass face (the
entrance face or a back face) it is split in two, as the renderer's chain does
(:mod:`cornersim.render.chain`: the unpolarised power reflectance, the mean of the s and p ones,
at every interface):

* the transmitted part, weight ``1 - R`` (none at total internal reflection), is a *leaf*: a ray
  leaving the glass at that point along the refracted direction;
* the reflected part, weight ``R`` (1 at total internal reflection), goes on inside.

``R`` is ``(|r_s|^2 + |r_p|^2) / 2`` of the complex amplitudes of
:func:`solver.polarization.fresnel.amplitudes` (checked against Maxwell's boundary conditions
there), not the renderer's formula. The reflection of the beam off the entrance face from
outside is leaf 0. A ray that meets a chamfer, the cut's wall or the entrance face off its clear
part is lost (absorbed), as in :func:`~solver.raytrace_cube.trace_cube`.

Hits are numbered as in the renderer's chain: hit 0 is the entry, hit ``k >= 1`` the ``k``-th
surface met inside, so ``round_trips`` trips of the renderer are hits ``1 .. 4 round_trips``.
:func:`trip_image` bins the accepted leaves (direction within the acceptance half-angle of
``+z``; the mount's hole) at the world xy of their exit point, the geometric image of the
renderer's orthographic telecentric camera (:mod:`cornersim.render.splat`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.pixel_grid import PixelGrid
from solver.polarization.fresnel import unpolarised_reflectance as reflectance
from solver.raytrace import _refract  # per-ray normals (raytrace_cube's takes one)
from solver.raytrace_cube import (
    LOST_NONE,
    _clear_face,
    _mount_ok,
    beam_on_entrance,
    body_planes,
    next_surface,
)

#: Index of the entrance plane in :func:`solver.raytrace_cube.body_planes` (0-2: back faces).
ENTRANCE = 3
#: Surface names of a path (:func:`path_label`).
SURFACE_NAMES = ("B0", "B1", "B2", "E")


@dataclass(frozen=True)
class TripTrace:
    """The leaves of the traced rays (world frame, mm) and the paths inside.

    Attributes
    ----------
    ray : ndarray of int, shape (L,)
        The beam ray of each leaf.
    hit : ndarray of int, shape (L,)
        Its hit number (0: the entrance face from outside; ``k >= 1``: the ``k``-th surface
        met inside).
    surface : ndarray of int, shape (L,)
        The face it left through (0-2 back faces, 3 the entrance face).
    point : ndarray, shape (L, 3)
        World exit point.
    direction : ndarray, shape (L, 3)
        Unit world direction in air.
    power : ndarray, shape (L,)
        Fraction of the ray's incident power.
    mount_ok : ndarray of bool, shape (L,)
        The leaf passes the mount's hole (always true without a mount).
    history : ndarray of int, shape (N, hits)
        Surfaces met inside by each ray, in order (-1: lost or not entered).
    total : ndarray of bool, shape (N, hits)
        Whether that hit was a total internal reflection.
    inside_power : ndarray, shape (N,)
        Fraction of each ray's power still inside after the last hit followed (0 where the
        ray was lost: absorbed by a chamfer, the cut's wall or the entrance border, or never
        entered).
    opl : ndarray, shape (L,)
        Optical path of each leaf, mm: from the world plane ``z = 0`` down to the entry
        point (signed: the part above ``z = 0`` counts negative), ``n`` times the glass path,
        and along the exit direction back up to ``z = 0`` (NaN for a leaf not moving up).
    """

    ray: NDArray[np.int_]
    hit: NDArray[np.int_]
    surface: NDArray[np.int_]
    point: NDArray[np.float64]
    direction: NDArray[np.float64]
    power: NDArray[np.float64]
    mount_ok: NDArray[np.bool_]
    history: NDArray[np.int_]
    total: NDArray[np.bool_]
    inside_power: NDArray[np.float64]
    opl: NDArray[np.float64]

    def accepted(self, acceptance_deg: float) -> NDArray[np.bool_]:
        """Leaves within ``acceptance_deg`` of ``+z`` that pass the mount (as the renderer)."""
        return (self.direction[:, 2] >= np.cos(np.deg2rad(acceptance_deg))) & self.mount_ok


def trace_trips(
    R: ArrayLike, cube: CubeCorner, xy: ArrayLike, t: ArrayLike = (0.0, 0.0, 0.0),
    hits: int = 12,
) -> TripTrace:
    """Trace rays of the collimated beam through ``cube`` for ``hits`` surface hits inside.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    cube : CubeCorner
        An uncoated solid corner (``n > 1``).
    xy : array_like, shape (N, 2)
        World xy of each ray of the beam (travelling along ``-z``), mm.
    t : array_like, shape (3,)
        World position of the apex, mm.
    hits : int
        Surface hits followed inside (the renderer's ``4 round_trips``).

    Returns
    -------
    TripTrace
    """
    if not cube.n > 1.0:
        raise ValueError(f"trace_trips needs a solid corner (n > 1), got n = {cube.n}")
    R = np.asarray(R, float)
    t = np.asarray(t, float)
    p, d_air, lost = beam_on_entrance(R, cube, xy, t)
    N = len(p)
    n = float(cube.n)
    nw = cube.entrance_normal()
    f = cube.face_normals()
    nrm, off = body_planes(cube)
    leaves: list[tuple] = []

    def leaf(idx, k, surf, pk, dk, wk, gk):
        leaves.append((idx, np.full(len(idx), k), np.full(len(idx), surf) if np.isscalar(surf)
                       else surf, pk, dk, wk, gk))

    idx = np.flatnonzero(lost == LOST_NONE)
    pk, dk = p[idx], d_air[idx]
    r0 = reflectance(-(dk @ nw), 1.0, n)
    gk = np.zeros(idx.size)  # glass path so far, mm
    leaf(idx, 0, ENTRANCE, pk, dk - 2.0 * (dk @ nw)[:, None] * nw, r0, gk)
    dk, _ = _refract(dk, nw, 1.0 / n)
    wk = 1.0 - r0
    history = np.full((N, hits), -1)
    total = np.zeros((N, hits), bool)
    for k in range(1, hits + 1):
        if idx.size == 0:
            break
        step, hit, at_wall = next_surface(cube, pk, dk, nrm, off)
        pk = pk + step[:, None] * dk
        gk = gk + step
        keep = ~at_wall & (hit <= ENTRANCE)
        on_e = keep & (hit == ENTRANCE)
        keep[on_e] = _clear_face(cube, pk[on_e], f)
        idx, pk, dk, wk, gk, hit = idx[keep], pk[keep], dk[keep], wk[keep], gk[keep], hit[keep]
        normal = nrm[hit]  # outward
        cos_i = np.sum(dk * normal, axis=1)
        rk = reflectance(cos_i, n, 1.0)
        tir = rk >= 1.0
        d_out, _ = _refract(dk[~tir], -normal[~tir], n)
        leaf(idx[~tir], k, hit[~tir], pk[~tir], d_out, wk[~tir] * (1.0 - rk[~tir]), gk[~tir])
        history[idx, k - 1] = hit
        total[idx, k - 1] = tir
        dk = dk - 2.0 * cos_i[:, None] * normal
        wk = wk * rk

    ray, hit_no, surf, pts, dirs, pw, glass = (np.concatenate(c)
                                               for c in zip(*leaves, strict=True))
    mount = np.ones(len(ray), bool)
    up = dirs[:, 2] > 0.0  # the mount's plane z_b = l + h is only met moving up the body axis
    mount[up] = _mount_ok(cube, pts[up], dirs[up])
    mount[~up] = cube.mount_diameter_mm is None
    inside = np.zeros(N)
    inside[idx] = wk
    pts, dirs = pts @ R.T + t, dirs @ R.T
    # Optical path from the world plane z = 0 down to the entry point (signed: negative above
    # it), through the glass, and along the exit direction back up to z = 0.
    z_in = (p @ R.T + t)[ray, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        air_out = np.where(dirs[:, 2] > 0.0, -pts[:, 2] / dirs[:, 2], np.nan)
    opl = -z_in + n * glass + air_out
    return TripTrace(ray, hit_no, surf, pts, dirs, pw, mount, history, total, inside, opl)


def beam_grid(grid: PixelGrid, per_pixel: int) -> tuple[NDArray[np.float64], float]:
    """Entry points of a square ray grid, ``per_pixel`` x ``per_pixel`` rays per pixel of
    ``grid`` (cell centres), and each ray's power in units of one pixel's full power."""
    m = int(per_pixel)
    s = grid.pixel_mm / m
    x0, y_top = grid.center_x - 0.5 * grid.width * grid.pixel_mm, \
        grid.center_y + 0.5 * grid.height * grid.pixel_mm
    x = x0 + (np.arange(grid.width * m) + 0.5) * s
    y = y_top - (np.arange(grid.height * m) + 0.5) * s
    X, Y = np.meshgrid(x, y)
    return np.column_stack([X.ravel(), Y.ravel()]), 1.0 / (m * m)


def trip_image(trace: TripTrace, grid: PixelGrid, ray_power: float | NDArray,
               acceptance_deg: float, select: NDArray[np.bool_] | None = None
               ) -> NDArray[np.float64]:
    """The geometric image (H, W) of the accepted leaves, in units of one pixel's full power.

    Parameters
    ----------
    trace : TripTrace
    grid : PixelGrid
        The image's pixels; each leaf lands on the pixel holding its exit point's world xy.
    ray_power : float or ndarray, shape (N,)
        Incident power of each beam ray, in units of one pixel's full power.
    acceptance_deg : float
        Acceptance half-angle of the camera (asin NA), degrees.
    select : ndarray of bool, shape (L,), optional
        Leaves to image (default all; e.g. ``trace.hit > 4``: the light of later trips).
    """
    keep = trace.accepted(acceptance_deg)
    if select is not None:
        keep &= select
    uv = np.floor(grid.world_to_pixel(trace.point[keep, :2])).astype(np.int64)
    inside = ((uv[:, 0] >= 0) & (uv[:, 0] < grid.width) & (uv[:, 1] >= 0)
              & (uv[:, 1] < grid.height))
    w = trace.power[keep] * np.broadcast_to(ray_power, trace.history.shape[:1])[trace.ray[keep]]
    flat = uv[inside, 1] * grid.width + uv[inside, 0]
    img = np.bincount(flat, weights=w[inside], minlength=grid.width * grid.height)
    return img.reshape(grid.height, grid.width)


def path_label(trace: TripTrace, leaf: int) -> str:
    """The path of leaf ``leaf``: the surfaces met inside, ``*`` after a total reflection,
    and the face it left through in brackets, e.g. ``"B1 B0* B2* [E]"``."""
    r, k = int(trace.ray[leaf]), int(trace.hit[leaf])
    inside = max(k - 1, 0)  # hit 0, the external reflection, met nothing inside
    parts = [SURFACE_NAMES[s] + ("*" if tir else "")
             for s, tir in zip(trace.history[r, :inside], trace.total[r, :inside], strict=True)]
    return " ".join(parts + [f"[{SURFACE_NAMES[int(trace.surface[leaf])]}]"])
