"""Finding the returned-light polygon: levels, the bright region's hull, its long edges."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError

#: The bright level of a small polygon: the value this many pixels from the top of the whole
#: image (fewer than the smallest region accepted, 64 pixels; a few hot pixels do not reach it).
TOP_RANK = 32


def levels(img: NDArray[np.float32], fraction: float = 0.5
           ) -> tuple[float, float, NDArray[np.uint8]]:
    """Threshold (image units), bright-minus-dark spread and the binary mask of the bright area.

    The dark level is the 1st percentile of a subsample (~256 x 256) of the image, the bright
    level its 99.5th percentile. A polygon under ~0.5 % of the frame is missed by that
    percentile (it is then the dark level's noise): where the image's maximum lies more than
    twice as far above the dark level, the bright level is the :data:`TOP_RANK`-th largest
    value of the whole image instead (if that too lies over twice as far). The threshold lies
    ``fraction`` of the way from the dark to the bright level (halfway by default).
    """
    sub = img[:: max(1, img.shape[0] // 256), :: max(1, img.shape[1] // 256)]
    lo, hi = (float(v) for v in np.percentile(sub, [1.0, 99.5]))
    if float(img.max()) - lo > 2.0 * (hi - lo):
        flat = img.ravel()
        k = min(TOP_RANK, flat.size)
        top = float(np.partition(flat, flat.size - k)[flat.size - k])
        if top - lo > 2.0 * (hi - lo):
            hi = top
    if not hi > lo:
        raise SolverError("no returned-light polygon: the image is uniform (blank or saturated)")
    thr = lo + fraction * (hi - lo)
    mask = (img > thr).astype(np.uint8)
    return float(thr), float(hi - lo), mask


#: Consecutive long hull edges less than MERGE_MAX_DEG apart are one edge where the vertex
#: between them lies within MERGE_OFF_CHORD_PX of the chord of both: a noisy hull near the
#: border split an 88 px edge 6.2 deg at a vertex 1.7 px off its chord, and the two pieces'
#: corner clearances left 2 and 0 pixels to fit (a real corner between a hexagon's edges
#: turns by tens of degrees).
MERGE_MAX_DEG = 10.0
MERGE_OFF_CHORD_PX = 2.0


def _off_chord(a: NDArray, v: NDArray, b: NDArray) -> float:
    """Distance (pixels) of ``v`` from the chord ``a -> b``."""
    d = b - a
    return float(abs(d[0] * (v[1] - a[1]) - d[1] * (v[0] - a[0])) / max(np.hypot(*d), 1e-12))


def _simplify(hull: NDArray[np.float64], min_len: float) -> NDArray[np.float64]:
    """Vertices of the hull's long edges: drop short edges, merge nearly collinear ones."""
    pts = hull
    for _ in range(3):
        k = len(pts)
        if k < 3:
            break
        nxt = np.roll(pts, -1, axis=0)
        seg = nxt - pts
        length = np.hypot(seg[:, 0], seg[:, 1])
        ang = np.arctan2(seg[:, 1], seg[:, 0])
        # Lines of the long edges, then vertices where consecutive long lines meet.
        keep = length >= min_len
        if keep.sum() < 3:
            return pts[:0]
        idx = np.flatnonzero(keep)
        merged: list[list[int]] = []
        for i in idx:
            if merged:
                j = merged[-1][-1]
                d = np.abs(np.angle(np.exp(1j * (ang[i] - ang[j]))))
                if d < np.deg2rad(4.0) or (d < np.deg2rad(MERGE_MAX_DEG)
                                           and _off_chord(pts[merged[-1][0]], pts[i], nxt[i])
                                           < MERGE_OFF_CHORD_PX):
                    merged[-1].append(i)
                    continue
            merged.append([i])
        if len(merged) > 1:
            d = np.abs(np.angle(np.exp(1j * (ang[merged[0][0]] - ang[merged[-1][-1]]))))
            if d < np.deg2rad(4.0):
                merged[0] = merged.pop() + merged[0]
        lines = []
        for grp in merged:
            p0 = pts[grp[0]]
            p1 = nxt[grp[-1]]
            lines.append((p0, p1))
        verts = []
        for i in range(len(lines)):
            (a0, a1), (b0, b1) = lines[i], lines[(i + 1) % len(lines)]
            da, db = a1 - a0, b1 - b0
            den = da[0] * db[1] - da[1] * db[0]
            if abs(den) < 1e-9:
                verts.append(a1)
                continue
            tpar = ((b0[0] - a0[0]) * db[1] - (b0[1] - a0[1]) * db[0]) / den
            verts.append(a0 + tpar * da)
        new = np.array(verts)
        if len(new) == len(pts) and np.allclose(new, pts):
            break
        pts = new
    return pts


#: A hull edge whose two ends lie within this of one image border (pixels, from the border
#: pixels' centres) is the border's, not the polygon's.
FRAME_EDGE_PX = 1.5


def frame_edges(poly: NDArray[np.float64], H: int, W: int) -> NDArray[np.bool_]:
    """Which edges ``poly[i - 1] -> poly[i]`` (pixel coordinates) run along the image border."""
    a, b = np.roll(poly, 1, axis=0), poly
    out = np.zeros(len(poly), dtype=bool)
    for k, lo, hi in ((0, 0.5, W - 0.5), (1, 0.5, H - 0.5)):
        for edge in (lo, hi):
            out |= (np.abs(a[:, k] - edge) <= FRAME_EDGE_PX) & (np.abs(b[:, k] - edge)
                                                                 <= FRAME_EDGE_PX)
    return out


def find_polygon(img: NDArray[np.float32], mask: NDArray[np.uint8]
                 ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Rough polygon (continuous pixel coordinates (u, v), counter-clockwise in the world) and
    which of its edges ``poly[i - 1] -> poly[i]`` are the image border's (a polygon cut by the
    frame; :func:`frame_edges`)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        raise SolverError("no returned-light polygon: no bright region")
    areas = np.array([cv2.contourArea(c) for c in contours])
    order = np.argsort(areas)[::-1]
    big = contours[order[0]]
    if areas[order[0]] < 64:
        raise SolverError("no returned-light polygon: the bright region is too small")
    if len(order) > 1 and areas[order[1]] > 0.05 * areas[order[0]]:
        raise SolverError(
            "more than one bright region: not a single cube-corner image (pure noise?)"
        )
    x, y, w, h = cv2.boundingRect(big)
    H, W = mask.shape
    clipped = x <= 0 or y <= 0 or x + w >= W or y + h >= H
    hull = cv2.convexHull(big)[:, 0, :].astype(float) + 0.5  # pixel centres
    hull_area = cv2.contourArea(hull.astype(np.float32))
    if hull_area <= 0 or areas[order[0]] < 0.9 * hull_area:
        raise SolverError("the bright region is not a convex polygon: not a cube-corner image")
    approx = cv2.approxPolyDP(hull.astype(np.float32)[:, None, :], 1.5, True)[:, 0, :]
    approx = approx.astype(float)
    # In (u, v) with v down, OpenCV's hull order is clockwise on screen = ccw in the world?
    # Make it counter-clockwise in world coordinates (x = u, y = -v).
    xy = np.stack([approx[:, 0], -approx[:, 1]], -1)
    area = 0.5 * np.sum(xy[:, 0] * np.roll(xy[:, 1], -1) - np.roll(xy[:, 0], -1) * xy[:, 1])
    if area < 0:
        approx = approx[::-1]
    poly = _simplify(approx, 8.0)
    on_frame = frame_edges(poly, H, W) if clipped and len(poly) else np.zeros(len(poly), bool)
    return poly, on_frame
