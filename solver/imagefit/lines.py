"""Convex polygons as intersections of half-planes: vertices, their line derivatives, clipping.

A line is ``(cos angle, sin angle) . w = offset`` (world xy, mm) with the polygon on the side
``<= offset`` (the normal points outward). The fitted polygon has ``k`` lines in counter-
clockwise order; vertex ``i`` is where line ``i`` meets line ``i + 1`` (it ends edge ``i``, as
in :class:`solver.measure.PolygonMeasurement`). A clipped polygon (the part of the polygon in a
depth strip) is a list of vertices, each tagged with the two lines it lies on; lines with an
index ``>= k`` are fixed (the strip's sides) and carry no parameters.

Parameters are ordered ``(angle_0, offset_0, angle_1, offset_1, ...)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.errors import SolverError


def lines_of_polygon(vertices: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Outward normal angles (rad, [0, 2 pi)) and offsets (mm) of a ccw convex polygon's edges.

    Edge ``i`` runs from ``vertices[i - 1]`` to ``vertices[i]``.
    """
    v = np.asarray(vertices, float)
    d = v - np.roll(v, 1, axis=0)
    n = np.stack([d[:, 1], -d[:, 0]], -1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    angle = np.mod(np.arctan2(n[:, 1], n[:, 0]), 2.0 * np.pi)
    return angle, np.sum(n * v, axis=1)


def polygon_tags(k: int) -> NDArray[np.int_]:
    """Tags ``(line before, line after)`` of the ``k`` vertices of the unclipped polygon."""
    i = np.arange(k)
    return np.stack([i, (i + 1) % k], -1)


def intersect(
    angle: NDArray[np.float64], offset: NDArray[np.float64], tags: NDArray[np.int_], k: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vertices of tagged line pairs and their derivatives with respect to the ``k`` lines.

    Parameters
    ----------
    angle, offset : ndarray, shape (m,)
        All lines (the first ``k`` are the fitted ones).
    tags : ndarray of int, shape (nv, 2)
    k : int

    Returns
    -------
    vertices : ndarray, shape (nv, 2)
    dv : ndarray, shape (nv, 2, 2 k)
        ``dv[j, :, 2 i]`` = d vertex_j / d angle_i, ``dv[j, :, 2 i + 1]`` = d / d offset_i.
    """
    nv = tags.shape[0]
    verts = np.zeros((nv, 2))
    dv = np.zeros((nv, 2, 2 * k))
    for j, (p, q) in enumerate(tags):
        n = np.array([[np.cos(angle[p]), np.sin(angle[p])], [np.cos(angle[q]), np.sin(angle[q])]])
        det = n[0, 0] * n[1, 1] - n[0, 1] * n[1, 0]
        if abs(det) < 1e-12:
            raise SolverError("two consecutive polygon edges are parallel")
        inv = np.array([[n[1, 1], -n[0, 1]], [-n[1, 0], n[0, 0]]]) / det
        w = inv @ np.array([offset[p], offset[q]])
        verts[j] = w
        for col, line in ((0, p), (1, q)):
            if line >= k:
                continue
            t = np.array([-np.sin(angle[line]), np.cos(angle[line])])
            dv[j, :, 2 * line + 1] += inv[:, col]
            dv[j, :, 2 * line] -= inv[:, col] * float(t @ w)
    return verts, dv


def clip(
    vertices: NDArray[np.float64], tags: NDArray[np.int_], angle: float, offset: float,
    line_id: int,
) -> tuple[NDArray[np.float64], NDArray[np.int_]]:
    """Sutherland-Hodgman clip of a tagged convex polygon to ``n(angle) . w <= offset``."""
    n = np.array([np.cos(angle), np.sin(angle)])
    s = vertices @ n - offset  # > 0 outside
    out_v, out_t = [], []
    m = len(vertices)
    for i in range(m):
        j = (i + 1) % m
        edge_line = tags[i, 1]  # the edge i -> j lies on vertex i's "after" line
        inside_i, inside_j = s[i] <= 0, s[j] <= 0
        if inside_i != inside_j:
            t = s[i] / (s[i] - s[j])
            out_v.append(vertices[i] + t * (vertices[j] - vertices[i]))
            out_t.append((edge_line, line_id) if inside_i else (line_id, edge_line))
        if inside_j:
            out_v.append(vertices[j])
            out_t.append(tuple(tags[j]))
    if not out_v:
        return np.zeros((0, 2)), np.zeros((0, 2), int)
    return np.array(out_v), np.array(out_t, int)


def clipped_tags(
    angle: NDArray[np.float64], offset: NDArray[np.float64], strip_vertices: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int_]]:
    """Lines and vertex tags of the polygon's part inside a convex (ccw) strip polygon.

    Returns all lines (the polygon's ``k`` first, then the strip's sides) and the tags of the
    clipped polygon's vertices (fewer than 3 rows: the part is empty).
    """
    k = len(angle)
    s_ang, s_off = lines_of_polygon(strip_vertices)
    all_ang = np.concatenate([angle, s_ang])
    all_off = np.concatenate([offset, s_off])
    tags = polygon_tags(k)
    verts, _ = intersect(all_ang, all_off, tags, k)
    for i in range(len(s_ang)):
        verts, tags = clip(verts, tags, s_ang[i], s_off[i], k + i)
        if len(verts) < 3:
            return all_ang, all_off, np.zeros((0, 2), int)
    return all_ang, all_off, tags


def ghost_part(
    angle: NDArray[np.float64], offset: NDArray[np.float64], shift: NDArray[np.float64],
    strip_vertices: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Vertices and line derivatives of ``H  (H + shift)`` (clipped to a strip), or None.

    ``H`` is the polygon of the ``k`` lines; ``H + shift`` has the same normals and offsets
    ``offset_i + n_i . shift`` (:mod:`solver.imagefit.ghost`). The shifted lines are tagged
    ``k + i`` and their derivatives folded back onto line ``i``:
    ``d/d angle_i += t_i . shift d/d offset_(k+i)`` (``t_i`` the line's direction).
    """
    k = len(angle)
    nrm = np.stack([np.cos(angle), np.sin(angle)], -1)
    tng = np.stack([-np.sin(angle), np.cos(angle)], -1)
    s = np.asarray(shift, float)
    sh = offset + nrm @ s
    all_a, all_o = np.concatenate([angle, angle]), np.concatenate([offset, sh])
    if strip_vertices is not None:
        s_ang, s_off = lines_of_polygon(strip_vertices)
        all_a, all_o = np.concatenate([all_a, s_ang]), np.concatenate([all_o, s_off])
    tags = polygon_tags(k)
    verts, _ = intersect(all_a, all_o, tags, k)
    cuts = [(all_a[i], all_o[i], i) for i in range(k, 2 * k) if nrm[i - k] @ s < 0]
    cuts += [(all_a[i], all_o[i], i) for i in range(2 * k, len(all_a))]
    for a_i, o_i, line in cuts:
        verts, tags = clip(verts, tags, a_i, o_i, line)
        if len(verts) < 3:
            return None
    v, dv = intersect(all_a, all_o, tags, 2 * k)
    out = dv[..., :2 * k].copy()
    out[..., 0::2] += dv[..., 2 * k::2] + dv[..., 2 * k + 1::2] * (tng @ s)
    out[..., 1::2] += dv[..., 2 * k + 1::2]
    return v, out
