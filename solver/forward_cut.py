"""The exact returned region of any :class:`~solver.cube_corner.CubeCorner` (docs/cube_corners.md).

In body xy (module :mod:`solver.forward_geometry`) the clear entrance face is a convex set
``K``: the triangle's trace on the entrance surface, the cut (circle or hexagon) and the mount's
hole seen along the beam (an ellipse), each shrunk by the entrance chamfer where it is the face's
outline. A ray entering at ``P`` leaves at ``Q = 2 B - P``, so it needs ``P`` and ``Q`` in
``K``; a cut whose axis misses the apex (an apex offset) also needs the three reflection points
inside the cut's prism (the walls; with the axis through the apex they never bind, see the
docs). Along a half-line ``P = B + s u`` the faces are met in one order and every reflection
point is ``s`` times a fixed vector, so each condition holds on an interval ``[0, s_max]``: the
region is star-shaped about ``B`` and its radial function is the smallest ``s_max``, in closed
form. Lines stay lines under the affine image map and circles become ellipses, so the region's
image is found by walking this radial function round ``B``, with the corners (where the
binding condition changes) found by bisection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner, edge_directions
from solver.errors import ApertureError
from solver.forward_geometry import EntranceGeometry, entrance_geometry

#: Directions sampled round B before the corners are refined (the boundary polyline's density).
N_DIRECTIONS = 2048
#: Interior points per chord at which the polyline's tolerance is measured (at i / 10 of the
#: chord, the midpoint among them); the largest gap found is raised by 2 %, the most that
#: sampling at spacing 1/10 can miss of a gap that varies quadratically along the chord.
TOLERANCE_PROBES = 9
TOLERANCE_SAFETY = 1.02
#: Angle past a corner at which the next piece is identified (radians).
HIDDEN_PIECE_RAD = 1e-12


@dataclass(frozen=True)
class Constraints:
    """The clear entrance face ``K`` in body xy: ``m . P <= o`` and ``|A P + b| <= rho``."""

    m: NDArray[np.float64]  # (h, 2)
    o: NDArray[np.float64]  # (h,)
    A: NDArray[np.float64]  # (k, 2, 2)
    b: NDArray[np.float64]  # (k, 2)
    rho: NDArray[np.float64]  # (k,)
    walls: bool  # the cut's walls can bind (its axis misses the apex)


def face_constraints(geo: EntranceGeometry, cube: CubeCorner) -> Constraints:
    """The convex clear entrance face ``K`` of ``cube`` at this pose, in body xy."""
    u = cube.entrance_chamfer_mm
    norm = np.linalg.norm(geo.alpha, axis=1)
    m = [-geo.alpha / norm[:, None]]  # a_k(P) >= 0: inside the back faces' traces
    o = [geo.beta / norm - (u if cube.cut == "triangle" else 0.0)]
    A, b, rho = [], [], []
    cc = cube.cut_center
    if cube.cut == "hex":
        mh = cube.cut_normals()
        m.append(mh)
        o.append(mh @ cc + cube.cut_inradius - u)
    elif cube.cut == "round":
        A.append(np.eye(2))
        b.append(-cc)
        rho.append(cube.cut_inradius - u)
    if cube.mount_diameter_mm is not None:
        ib = geo.incident
        A.append(np.eye(2) - np.outer(ib[:2], geo.q) / ib[2])
        b.append(cube.mount_height_mm * ib[:2] / ib[2] - cc - np.asarray(cube.mount_center_mm))
        rho.append(cube.mount_diameter_mm / 2.0)
    walls = cube.cut != "triangle" and bool(np.any(cc != 0.0))
    return Constraints(np.concatenate(m), np.concatenate(o), np.array(A).reshape(-1, 2, 2),
                       np.array(b).reshape(-1, 2), np.array(rho), walls)


def _conic_exit(p0: NDArray, v: NDArray, rho: float | NDArray) -> NDArray:
    """Largest ``s`` with ``|p0 + s v| <= rho`` for ``|p0| < rho`` (broadcast over rows)."""
    a2 = np.sum(v * v, axis=-1)
    a1 = np.sum(p0 * v, axis=-1)
    a0 = np.sum(p0 * p0, axis=-1) - rho * rho
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(a2 > 0, (-a1 + np.sqrt(np.maximum(a1 * a1 - a2 * a0, 0.0))) / a2, np.inf)
    return np.where(a0 < 0, s, 0.0)


def _halfplane_exit(slack: NDArray, rate: NDArray) -> NDArray:
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(rate > 0, slack / np.where(rate > 0, rate, 1.0), np.inf)
    return np.where(slack > 0, s, 0.0)


def face_order(geo: EntranceGeometry, u: NDArray) -> NDArray[np.int_]:
    """Faces in the order met by rays entering at ``B + s u`` (s > 0), shape ``(n, 3)``."""
    return np.argsort(-(u @ geo.alpha.T) / geo.g, axis=1, kind="stable")


def radial_limits(geo: EntranceGeometry, cube: CubeCorner, con: Constraints,
                  u: NDArray) -> NDArray[np.float64]:
    """For unit body-xy directions ``u`` (n, 2): each condition's largest ``s``, ``(n, c)``.

    Columns: the half-planes for ``P``, the same for ``Q``, the conics for ``P``, for ``Q``,
    then (with walls) the cut for each of the three reflection points.
    """
    B = geo.B
    slack = con.o - con.m @ B
    rate = u @ con.m.T
    cols = [_halfplane_exit(slack, rate), _halfplane_exit(slack, -rate)]
    for A, b, rho in zip(con.A, con.b, con.rho, strict=True):
        p0 = A @ B + b
        v = u @ A.T
        cols.append(_conic_exit(p0, v, rho)[:, None])
        cols.append(_conic_exit(p0, -v, rho)[:, None])
    if con.walls:
        order = face_order(geo, u)
        au = u @ geo.alpha.T  # (n, 3)
        for r in range(3):
            k = order[:, r]
            w = au - (au[np.arange(len(u)), k] / geo.g[k])[:, None] * geo.g
            rv = (np.abs(w) @ edge_directions())[:, :2]  # reflection point r = s * rv
            cc = cube.cut_center
            if cube.cut == "round":
                cols.append(_conic_exit(-cc, rv, cube.cut_inradius)[:, None])
            else:
                mh = cube.cut_normals()
                cols.append(_halfplane_exit(cube.cut_inradius + mh @ cc, rv @ mh.T))
    return np.concatenate(cols, axis=1)


@dataclass(frozen=True)
class ReturnedRegion:
    """The returned-light region of one pose in the image (world xy, mm).

    Attributes
    ----------
    boundary : ndarray (k, 2)
        Counter-clockwise closed polyline (last point not repeated) whose points lie on the
        exact boundary; it holds every corner.
    tolerance_mm : float
        Largest distance between the polyline and the exact boundary (0 for a polygon).
    corners : ndarray (m, 2)
        Where the binding condition changes, counter-clockwise.
    edges : list of (normal angle rad, distance from centroid mm)
        The straight pieces of the boundary, in order, each from one corner to the next.
    straight : bool
        Every piece is straight: the region is the polygon ``corners``.
    centroid : ndarray (2,)
        Image of ``B``, the region's centre of symmetry.
    area : float
        Area of the polyline, mm^2 (exact for a polygon).
    geometry : EntranceGeometry
    """

    boundary: NDArray[np.float64]
    tolerance_mm: float
    corners: NDArray[np.float64]
    edges: list[tuple[float, float]]
    straight: bool
    centroid: NDArray[np.float64]
    area: float
    geometry: EntranceGeometry


def _keys(lim: NDArray, order: NDArray, n_plain: int) -> NDArray[np.int_]:
    """Which condition binds, with the face order where a wall binds (it is piecewise).

    Conditions that bind together (coincident lines, such as a hexagonal cut's side lying on
    the triangle's) count as the first of them, to rounding.
    """
    low = np.min(lim, axis=1, keepdims=True)
    col = np.argmax(lim <= low * (1.0 + 1e-13) + 1e-14, axis=1)
    perm = order[:, 0] * 3 + order[:, 1]
    return np.where(col >= n_plain, col * 16 + perm, col)


def _refine_corners(evaluate, ang: NDArray, pts: NDArray, straight_after: NDArray) -> NDArray:
    """Move each corner between two straight pieces onto the intersection of their lines.

    Bisection leaves a corner where the binding test flips, which rounding ties spread over
    ~1e-12 mm; the lines, each through two exact boundary points inside its piece, meet to
    rounding.
    """
    if len(ang) < 2:
        return pts
    order = np.argsort(np.mod(ang, 2 * np.pi))
    a = np.mod(ang, 2 * np.pi)[order]
    span = np.diff(np.concatenate([a, [a[0] + 2 * np.pi]]))  # piece after corner i
    probe = np.concatenate([a + span / 3, a + 2 * span / 3])
    p, _ = evaluate(probe)
    k = len(a)
    p1, p2 = p[:k], p[k:]  # two points on the piece after each corner
    out = np.array(pts, float)
    st = straight_after[order]
    for i in range(k):
        before = (i - 1) % k
        if not (st[i] and st[before]):
            continue
        d1, d2 = p2[before] - p1[before], p2[i] - p1[i]
        det = d1[0] * d2[1] - d1[1] * d2[0]
        if abs(det) < 1e-9 * np.linalg.norm(d1) * np.linalg.norm(d2):
            continue  # (nearly) parallel pieces: keep the bisected corner
        r = p1[i] - p1[before]
        s1 = (r[0] * d2[1] - r[1] * d2[0]) / det
        out[order[i]] = p1[before] + s1 * d1
    return out


def returned_region(R: ArrayLike, cube: CubeCorner | None = None,
                    t_xy: ArrayLike | None = None,
                    n_directions: int = N_DIRECTIONS) -> ReturnedRegion:
    """The exact returned region of ``cube`` at rotation ``R``, apex at world xy ``t_xy``.

    With dihedral errors on a straight cut (triangle, hex; no mount) it is the union of the six
    face orders' images through the real faces (:func:`solver.forward_dihedral_region.
    dihedral_region`, a polygon); round cuts and mounts keep the ideal faces (off by
    ~2 ``l delta``, docs/cube_corners.md).

    Raises
    ------
    ApertureError
        If the corner returns no light at this pose.
    """
    cube = cube or CubeCorner()
    from solver.forward_dihedral_region import dihedral_region, supported

    if supported(cube):  # dihedral errors on a straight cut: the exact union of six orders
        return dihedral_region(R, cube, t_xy)
    geo = entrance_geometry(R, cube, t_xy)
    con = face_constraints(geo, cube)
    n_plain = 2 * len(con.o) + 2 * len(con.rho)
    n_cols = radial_limits(geo, cube, con, np.array([[1.0, 0.0]])).shape[1]
    curved = np.zeros(n_cols, bool)
    curved[2 * len(con.o):n_plain] = True
    curved[n_plain:] = cube.cut == "round"  # a wall binds a reflection point: its cut's shape

    def evaluate(ang: NDArray) -> tuple[NDArray, NDArray]:
        u = np.stack([np.cos(ang), np.sin(ang)], -1)
        lim = radial_limits(geo, cube, con, u)
        return np.min(lim, axis=1)[:, None] * u + geo.B, _keys(lim, face_order(geo, u), n_plain)

    ang = np.linspace(0.0, 2 * np.pi, n_directions, endpoint=False)
    pts, keys = evaluate(ang)
    if np.min(np.linalg.norm(pts - geo.B, axis=1)) <= 0.0:
        raise ApertureError("no returned light: at this pose the clear aperture (entrance "
                            f"face of the {cube.cut} cut, mount) does not hold the apex ray")
    # Corners: bisect every change of the binding condition between neighbouring samples;
    # where the piece found after it is not the next sample's, a piece hid between the two
    # samples: bisect again from there, until every change is resolved.
    step = 2 * np.pi / n_directions
    change = np.flatnonzero(keys != np.roll(keys, -1))
    lo, hi = ang[change], ang[change] + step
    klo, kend = keys[change], keys[(change + 1) % n_directions]
    found_ang, found_key = [], []
    for _ in range(8):
        if not len(lo):
            break
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            _, km = evaluate(mid)
            same = km == klo
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        # The piece after the corner, seen a little past it (at the corner itself every
        # condition through it ties); a piece narrower than that (1e-11 mm at 10 mm) is lost.
        _, khi = evaluate(hi + HIDDEN_PIECE_RAD)
        found_ang.append(0.5 * (lo + hi))
        found_key.append(khi)
        more = khi != kend
        lo, klo, kend = hi[more] + HIDDEN_PIECE_RAD, khi[more], kend[more]
        hi = ang[change[more]] + step
        change = change[more]
    corner_ang = np.concatenate(found_ang) if found_ang else np.zeros(0)
    piece_after = np.concatenate(found_key) if found_key else np.zeros(0, int)
    srt = np.argsort(np.mod(corner_ang, 2 * np.pi), kind="stable")
    corner_ang, piece_after = corner_ang[srt], piece_after[srt]
    corner_pts, _ = evaluate(corner_ang)
    col_after = np.where(piece_after >= 16 * n_plain, piece_after // 16, piece_after)
    straight_after = ~curved[np.minimum(col_after, len(curved) - 1)]
    corner_pts = _refine_corners(evaluate, corner_ang, corner_pts, straight_after)

    all_ang = np.concatenate([ang, corner_ang])
    all_pts = np.concatenate([pts, corner_pts])
    is_corner = np.concatenate([np.zeros(len(ang), bool), np.ones(len(corner_ang), bool)])
    idx = np.argsort(np.mod(all_ang, 2 * np.pi), kind="stable")
    all_ang, all_pts, is_corner = all_ang[idx], all_pts[idx], is_corner[idx]
    # Keep samples only on curved pieces: a sample is dropped when the piece it lies in is
    # straight (the corner that starts the piece says so).
    straight_of_sample = np.ones(len(all_ang), bool)
    if len(corner_ang):
        c_sorted = np.argsort(np.mod(corner_ang, 2 * np.pi))
        c_ang = np.mod(corner_ang, 2 * np.pi)[c_sorted]
        c_straight = straight_after[c_sorted]
        prev = np.searchsorted(c_ang, np.mod(all_ang, 2 * np.pi), side="right") - 1
        straight_of_sample = c_straight[prev]  # index -1 wraps to the last corner
    else:
        k0 = int(keys[0])
        straight_of_sample[:] = not curved[k0 // 16 if k0 >= 16 * n_plain else k0]
    keep = is_corner | ~straight_of_sample
    poly_ang, poly_body = all_ang[keep], all_pts[keep]

    tol = 0.0
    if np.any(~straight_of_sample):
        nxt_ang = np.roll(poly_ang, -1)
        nxt_ang = np.where(nxt_ang <= poly_ang, nxt_ang + 2 * np.pi, nxt_ang)
        f = (np.arange(1, TOLERANCE_PROBES + 1) / (TOLERANCE_PROBES + 1))[None, :]
        probe_ang = poly_ang[:, None] + f * (nxt_ang - poly_ang)[:, None]
        probe, _ = evaluate(probe_ang.ravel())
        a_img = geo.to_image(poly_body)
        b_img = np.roll(a_img, -1, axis=0)
        p_img = geo.to_image(probe).reshape(len(poly_ang), TOLERANCE_PROBES, 2)
        chord = b_img - a_img
        nrm = np.stack([chord[:, 1], -chord[:, 0]], -1)
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
        gap = np.abs(np.einsum("nki,ni->nk", p_img - a_img[:, None], nrm))
        tol = TOLERANCE_SAFETY * float(np.max(gap))

    boundary = geo.to_image(poly_body)
    corners = geo.to_image(np.asarray(corner_pts)[np.argsort(np.mod(corner_ang, 2 * np.pi))])
    centroid = geo.centroid
    edges = []
    c_st = straight_after[np.argsort(np.mod(corner_ang, 2 * np.pi))]
    for i in range(len(corners)):
        if c_st[i]:
            a, b = corners[i], corners[(i + 1) % len(corners)]
            nvec = np.array([b[1] - a[1], a[0] - b[0]])
            nvec /= np.linalg.norm(nvec)
            edges.append((float(np.mod(np.arctan2(nvec[1], nvec[0]), 2 * np.pi)),
                          float(nvec @ (a - centroid))))
    x, y = boundary[:, 0], boundary[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    straight = bool(np.all(c_st)) and len(corners) > 0
    return ReturnedRegion(boundary, tol, corners, edges, straight, centroid, area, geo)
