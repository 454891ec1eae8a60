"""The exact returned region of a straight-cut corner with dihedral-angle errors.

:func:`solver.forward_cut.returned_region` unfolds the path through mutually orthogonal back
faces. With dihedral errors (docs/cube_corners.md, §6) the faces are the planes
``f_m . x = 0`` of :meth:`CubeCorner.face_normals`, and the unfolding no longer holds; but for
one face order ``(i, j, k)`` every point of the path is an affine function of the entry point
``P`` (body xy on the entrance surface): the hit on plane ``i`` is ``X1 = X0 + t1 d0`` with
``t1 = -(f_i . X0) / (f_i . d0)``, the reflected direction ``H_i d0`` is a constant, and so on to
the exit ``X4`` on the entrance plane. Every condition for that order to be the real path is
then a half-plane in ``P``:

* the entry point on the clear face (inside the traces of the real faces, the hex cut, the
  entrance border);
* each reflection point inside the other faces' half-spaces (the glass is convex: a segment
  lies in it when its ends do) and inside the hex cut's walls;
* the exit point ``X4`` on the clear face.

So each order's entry set is a convex polygon (clipped exactly), its image (the world xy of
``X4``) a convex polygon, and the region is the union of the six. Their seams (where two orders
meet at a dihedral edge) no longer match to the last ``l delta``; the region returned here is
the union's outer boundary, found as the farthest of the six along each ray from the image of
``B`` (they nearly tile a convex region, which is star-shaped about it), with every corner the
exact intersection of the two edges that meet there. Straight cuts only (triangle, hex; no
mount): a circle's image would be an ellipse.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.errors import ApertureError, SolverError
from solver.forward_dihedral import ORDERS
from solver.forward_geometry import entrance_geometry

#: Directions sampled round the centre before the corners are found.
N_DIRECTIONS = 4096


def supported(cube: CubeCorner) -> bool:
    """Whether :func:`dihedral_region` applies: dihedral errors on a straight cut, no mount."""
    return (any(cube.dihedral_errors_arcsec) and cube.cut in ("triangle", "hex")
            and cube.mount_diameter_mm is None)


def ideal_faces(cube: CubeCorner) -> CubeCorner:
    """``cube`` without its dihedral errors: the corner whose region the unfolded model of
    :mod:`solver.forward_cut` gives (the region every caller had before this model; the
    solver's six lines and the tolerance study's displaced boundary start from it)."""
    if not any(cube.dihedral_errors_arcsec):
        return cube
    return dataclasses.replace(cube, dihedral_errors_arcsec=(0.0, 0.0, 0.0))


class _Affine:
    """``value(P) = A P + b`` for body-xy entry points ``P`` (A: (..., 2), b: (...))."""

    def __init__(self, A: NDArray, b: NDArray) -> None:
        self.A, self.b = np.asarray(A, float), np.asarray(b, float)

    def dot(self, v: NDArray) -> _Affine:  # a point's component along v: a scalar function
        return _Affine(v @ self.A, float(v @ self.b))

    def step(self, t: _Affine, d: NDArray) -> _Affine:  # X + t d
        return _Affine(self.A + np.outer(d, t.A), self.b + t.b * d)


def _clear_face(cube: CubeCorner, f: NDArray, nw: NDArray, X: _Affine) -> list[_Affine]:
    """Half-planes (``>= 0``) for the point ``X`` on the clear entrance face (the definitions
    of :func:`solver.raytrace_cube.trace_cube`: the faces' traces, border measured in body xy
    from the triangle's sides or the hex's)."""
    u = cube.entrance_chamfer_mm
    xy = _Affine(X.A[:2], X.b[:2])
    out = []
    for fk in f:
        g = fk[:2] - fk[2] * nw[:2] / nw[2]
        norm = float(np.linalg.norm(g))
        out.append(_Affine((g @ xy.A) / norm,
                           (float(g @ xy.b) + fk[2] * cube.l) / norm
                           - (u if cube.cut == "triangle" else 0.0)))
    if cube.cut == "hex":
        cc, r = cube.cut_center, cube.cut_inradius
        for m in cube.cut_normals():
            out.append(_Affine(-(m @ xy.A), r - u + float(m @ cc) - float(m @ xy.b)))
    return out


def _walls(cube: CubeCorner, X: _Affine) -> list[_Affine]:
    """Half-planes for a reflection point inside the hex cut's prism (none for the triangle)."""
    if cube.cut != "hex":
        return []
    cc, r = cube.cut_center, cube.cut_inradius
    return [_Affine(-(m @ X.A[:2]), r + float(m @ cc) - float(m @ X.b[:2]))
            for m in cube.cut_normals()]


def _clip(poly: NDArray, tags: NDArray, h: _Affine, tag: bool) -> tuple[NDArray, NDArray]:
    """The convex polygon ``poly`` (k, 2) cut to ``h(P) >= 0``; ``tags[i]`` belongs to the edge
    from vertex i to i + 1 (the new edge on the cut line gets ``tag``)."""
    if len(poly) == 0:
        return poly, tags
    v = poly @ h.A + h.b
    out, out_tags = [], []
    for i in range(len(poly)):
        a, b, va, vb = poly[i], poly[(i + 1) % len(poly)], v[i], v[(i + 1) % len(poly)]
        if va >= 0:
            out.append(a)
            out_tags.append(tags[i] if vb >= 0 else tags[i])
        if (va >= 0) != (vb >= 0):
            out.append(a + (va / (va - vb)) * (b - a))
            out_tags.append(tag if va >= 0 else tags[i])
    out = np.array(out).reshape(-1, 2)
    out_tags = np.array(out_tags, bool)
    if len(out) > 1:  # drop repeated vertices (a cut through a vertex)
        keep = np.linalg.norm(out - np.roll(out, -1, axis=0), axis=1) > 1e-12
        out, out_tags = out[keep], out_tags[keep]
    return out, out_tags


def order_polygons(R: ArrayLike, cube: CubeCorner, t_xy: ArrayLike | None = None
                   ) -> list[tuple[tuple[int, int, int], NDArray, NDArray, NDArray]]:
    """Each face order's entry polygon (body xy) and its image (world xy of the exit points).

    Returns a list of ``(order, entry polygon (k, 2), image polygon (k, 2), seam (k,))`` for
    the orders whose polygon is not empty, counter-clockwise in the image; ``seam[i]`` says
    that the edge from vertex i to i + 1 is where the face order changes (a seam between two
    orders), not the clear face's outline or a wall.
    """
    R = np.asarray(R, float)
    geo = entrance_geometry(R, cube, t_xy)
    t = np.zeros(2) if t_xy is None else np.asarray(t_xy, float).reshape(2)
    f = cube.face_normals()
    nw = geo.normal
    d0 = geo.d
    X0 = _Affine(np.vstack([np.eye(2), geo.q]), np.array([0.0, 0.0, cube.l]))
    box = 4.0 * cube.circumradius
    start = geo.B + box * np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    out = []
    for order in ORDERS:
        cond = [(h, False) for h in _clear_face(cube, f, nw, X0)]
        X, d = X0, d0
        for m in order:
            fm = f[m]
            t_hit = X.dot(fm)
            t_hit = _Affine(-t_hit.A / (fm @ d), -t_hit.b / (fm @ d))
            cond.append((t_hit, True))
            X = X.step(t_hit, d)
            others = [k for k in range(3) if k != m]
            cond += [(X.dot(f[k]), True) for k in others]
            below = X.dot(-nw)
            # below the entrance plane: else the ray leaves before this face (a stray that
            # met too few faces): an outline condition, not a seam
            cond.append((_Affine(below.A, below.b + cube.l * nw[2]), False))
            cond += [(h, False) for h in _walls(cube, X)]
            d = d - 2.0 * (d @ fm) * fm
        if d @ nw <= 0:  # it does not head back to the entrance face
            continue
        lift = X.dot(nw)
        t_out = _Affine(-lift.A / (nw @ d), (cube.l * nw[2] - lift.b) / (nw @ d))
        X4 = X.step(t_out, d)
        cond += [(h, False) for h in _clear_face(cube, f, nw, X4)]
        poly, tags = start.copy(), np.zeros(4, bool)
        # The outline's conditions first (the tags are provisional: an order condition can
        # bound the outline too, so _mark_seams decides from the neighbours).
        for h, tag in sorted(cond, key=lambda c: c[1]):
            poly, tags = _clip(poly, tags, h, tag)
        if len(poly) < 3:
            continue
        img_A = R[:2, :] @ X4.A
        img_b = R[:2, :] @ X4.b + t
        img = poly @ img_A.T + img_b
        x, y = img[:, 0], img[:, 1]
        if 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
            # reversed vertex order: edge i (i -> i+1) becomes edge k-2-i (mod k)
            img, poly, tags = img[::-1], poly[::-1], np.roll(tags[::-1], -1)
        out.append((order, poly, img, tags))
    return _mark_seams(out, 1e-7 * cube.l)


def _inside_convex(poly: NDArray, p: NDArray) -> bool:
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * (p[1] - poly[:, 1]) - e[:, 1] * (p[0] - poly[:, 0])
    return bool(np.all(cross > 0) or np.all(cross < 0))


def _mark_seams(pieces: list, eps: float) -> list:
    """Flag the edges that two orders share: the six entry polygons tile the returned entry
    set exactly, so an edge is a seam when just across its midpoint lies another order's
    polygon (else it is the outline: the clear face, a wall, or a path that leaves early)."""
    out = []
    for i, (order, poly, img, _) in enumerate(pieces):
        e = np.roll(poly, -1, axis=0) - poly
        mid = poly + 0.5 * e
        nrm = np.stack([e[:, 1], -e[:, 0]], -1) / np.linalg.norm(e, axis=1)[:, None]
        inward = np.array([_inside_convex(poly, m - eps * nv) for m, nv in zip(
            mid, nrm, strict=True)])
        nrm = np.where(inward[:, None], nrm, -nrm)  # outward normals
        seam = np.array([any(_inside_convex(q[1], m + eps * nv)
                             for j, q in enumerate(pieces) if j != i)
                         for m, nv in zip(mid, nrm, strict=True)])
        out.append((order, poly, img, seam))
    return out


#: A corner further than this from the bisected transition is no crossing of the two pieces
#: but a step between (nearly) parallel ones (mm; the bisection resolves ~1e-13 mm).
STEP_MM = 1e-7
#: Two polygon edges on one line (normals and offsets within this, mm) are one piece: the
#: orders' images share the clear face's outline exactly, which rounding would split.
SAME_LINE = 1e-9


def _line_groups(polys: list[NDArray], seams: list[NDArray]
                 ) -> tuple[NDArray, list[tuple[NDArray, float]], NDArray]:
    """Each polygon edge's line id (polygon * 64 + edge -> id), the lines (normal, offset) and
    whether each line is a seam (all its edges are)."""
    ids = np.full(len(polys) * 64, -1)
    lines: list[tuple[NDArray, float]] = []
    seam: list[bool] = []
    for p, poly in enumerate(polys):
        e = np.roll(poly, -1, axis=0) - poly
        nrm = np.stack([e[:, 1], -e[:, 0]], -1) / np.linalg.norm(e, axis=1)[:, None]
        for k in range(len(poly)):
            off = float(nrm[k] @ poly[k])
            for g, (ng, og) in enumerate(lines):
                if np.max(np.abs(ng - nrm[k])) < SAME_LINE and abs(og - off) < SAME_LINE:
                    ids[p * 64 + k] = g
                    seam[g] = seam[g] and bool(seams[p][k])
                    break
            else:
                ids[p * 64 + k] = len(lines)
                lines.append((nrm[k], off))
                seam.append(bool(seams[p][k]))
    return ids, lines, np.array(seam, bool)


def _far(polys: list[NDArray], c: NDArray, ang: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Along each ray ``c + s u(ang)``: the farthest exit from the polygons, its point and
    its key (polygon * 64 + edge); key -1 where the ray meets none."""
    u = np.stack([np.cos(ang), np.sin(ang)], -1)
    best = np.full(len(ang), -np.inf)
    key = np.full(len(ang), -1)
    for p, poly in enumerate(polys):
        a, b = poly, np.roll(poly, -1, axis=0)
        e = b - a
        nrm = np.stack([e[:, 1], -e[:, 0]], -1)  # outward for a ccw polygon
        off = np.sum(nrm * (a - c), axis=1)  # n . (v - c)
        rate = u @ nrm.T  # (m, k)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = off[None, :] / rate
        s_out = np.where(rate > 0, s, np.inf)
        s_in = np.where(rate < 0, s, -np.inf)
        exit_s, edge = np.min(s_out, axis=1), np.argmin(s_out, axis=1)
        # c inside a polygon's closure (its entry time <= 0) or the ray crossing it
        hit = (np.max(s_in, axis=1) <= exit_s) & (exit_s > 0)
        better = hit & (exit_s > best)
        best = np.where(better, exit_s, best)
        key = np.where(better, p * 64 + edge, key)
    return c + np.maximum(best, 0.0)[:, None] * u, key, best


def _meet(lines: list[tuple[NDArray, float]], g1: int, g2: int) -> NDArray | None:
    """Where lines ``g1`` and ``g2`` (``n . x = o``) meet; None for (nearly) parallel ones."""
    (n1, o1), (n2, o2) = lines[g1], lines[g2]
    det = n1[0] * n2[1] - n1[1] * n2[0]
    if abs(det) < 1e-12:
        return None
    return np.array([o1 * n2[1] - o2 * n1[1], n1[0] * o2 - n2[0] * o1]) / det


def _inner_point(polys: list[NDArray], c: NDArray, size: float) -> NDArray:
    """A point strictly inside one of the polygons, next to ``c``: with the errors the seams
    between the orders' images leave slits ~``l delta`` wide through the image of ``B``, and a
    ray from a point in a slit can run along it and meet no polygon."""
    best, where = np.inf, c
    for poly in polys:
        a, b = poly, np.roll(poly, -1, axis=0)
        e = b - a
        t = np.clip(np.sum((c - a) * e, axis=1) / np.sum(e * e, axis=1), 0.0, 1.0)
        q = a + t[:, None] * e
        dist = np.linalg.norm(q - c, axis=1)
        nrm = np.stack([e[:, 1], -e[:, 0]], -1)
        inside = np.all(np.sum(nrm * (c - a), axis=1) < 0)
        j = int(np.argmin(dist))
        dj = 0.0 if inside else float(dist[j])
        if dj < best:
            centre = poly.mean(axis=0)
            base = c if inside else q[j]
            step = centre - base
            best, where = dj, base + 1e-9 * size * step / np.linalg.norm(step)
    return where


def outline(polys: list[NDArray], seams: list[NDArray], c: NDArray,
            n_directions: int = N_DIRECTIONS) -> NDArray:
    """The outer boundary of the union of convex polygons about ``c`` (star-shaped about it):
    its corners, counter-clockwise, each the intersection of the two edges that meet there.

    Edges flagged in ``seams`` lie between two pieces: where they open a slit to the outside
    (a dark line of the dihedral errors), the outline bridges its mouth from one piece's
    corner to the next instead of following it in.
    """
    ids, lines, seam = _line_groups(polys, seams)

    def key_at(a: NDArray) -> NDArray:
        k = _far(polys, c, a)[1]
        return np.where(k >= 0, ids[np.maximum(k, 0)], -1)

    ang = np.linspace(0.0, 2 * np.pi, n_directions, endpoint=False)
    keys = key_at(ang)
    good = keys >= 0
    ang, keys = ang[good], keys[good]
    n = len(ang)
    idx = np.flatnonzero(keys != np.roll(keys, -1))
    hi0 = ang[(idx + 1) % n] + np.where(idx + 1 >= n, 2 * np.pi, 0.0)
    lo, hi = ang[idx], hi0.copy()
    k_lo, k_end = keys[idx], keys[(idx + 1) % n]
    found: list[tuple[NDArray, NDArray, NDArray]] = []
    for _ in range(12):  # pieces hidden between two samples: resolved one by one
        if not len(lo):
            break
        for _ in range(64):  # bisection of every change at once
            mid = 0.5 * (lo + hi)
            same = key_at(mid) == k_lo
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        k_hi = key_at(hi)
        found.append((hi.copy(), k_lo.copy(), k_hi.copy()))
        more = k_hi != k_end
        lo, hi, k_lo, k_end, hi0 = hi[more], hi0[more], k_hi[more], k_end[more], hi0[more]
    corners = []
    for hs, kls, khs in found:
        ats = _far(polys, c, hs)[0]
        for at, k_lo, k_hi in zip(ats, kls, khs, strict=True):
            p = _meet(lines, k_lo, k_hi)
            u = (at - c) / np.linalg.norm(at - c)
            if seam[k_lo] and seam[k_hi]:
                pts = []  # inside a slit (its two sides, or their ends near c)
            elif p is not None and np.linalg.norm(p - at) < STEP_MM:
                pts = [p]  # the two pieces cross there: an exact corner (also a slit's mouth)
            else:  # a step along the ray (between parallel pieces, or a slit's mouth):
                # the ends of the outer pieces on it (the ray runs through their corners)
                pts = [c + (lines[k][1] - lines[k][0] @ c) / (lines[k][0] @ u) * u
                       for k in (k_lo, k_hi) if not seam[k]]
            for q in pts:
                corners.append((float(np.mod(np.arctan2(q[1] - c[1], q[0] - c[0]),
                                             2 * np.pi)), q))
    corners.sort(key=lambda a: a[0])
    return np.array([p for _, p in corners])


def dihedral_region(R: ArrayLike, cube: CubeCorner, t_xy: ArrayLike | None = None):
    """The exact returned region (:class:`solver.forward_cut.ReturnedRegion`, a polygon) of a
    straight-cut corner with dihedral errors (:func:`supported`).

    ``centroid`` stays the image of ``B`` (the ideal centre of symmetry: with the errors the
    region is symmetric only to ~``l delta``); ``edges`` are its straight pieces.

    Raises
    ------
    ApertureError
        If the corner returns no light at this pose.
    """
    from solver.forward_cut import ReturnedRegion

    if not supported(cube):
        raise SolverError("dihedral_region needs dihedral errors on a triangle or hex cut "
                          "without a mount")
    geo = entrance_geometry(R, cube, t_xy)
    pieces = order_polygons(R, cube, t_xy)
    polys = [img for _, _, img, _ in pieces]
    if not polys:
        raise ApertureError("no returned light: at this pose no face order reaches the clear "
                            "entrance face")
    c = geo.centroid
    corners = outline(polys, [sm for _, _, _, sm in pieces],
                      _inner_point(polys, c, cube.circumradius))
    edges = []
    for i in range(len(corners)):
        a, b = corners[i], corners[(i + 1) % len(corners)]
        nvec = np.array([b[1] - a[1], a[0] - b[0]])
        length = np.linalg.norm(nvec)
        if length == 0:
            continue
        nvec /= length
        edges.append((float(np.mod(np.arctan2(nvec[1], nvec[0]), 2 * np.pi)),
                      float(nvec @ (a - c))))
    x, y = corners[:, 0], corners[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return ReturnedRegion(corners, 0.0, corners, edges, True, c, area, geo)
