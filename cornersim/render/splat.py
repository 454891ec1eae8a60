"""Deterministic float64 accumulation of leaves into pixels with exact footprints (pure numpy).

The specular integrator (:mod:`cornersim.render.integrator`) records every accepted leaf (a
ray leaving the glass within the acceptance) as an exit point and a power. A leaf stands for
a square beam cell of side ``s``; the entry -> exit map of the cube corner is a point
reflection or a translation, so its image is the same square centred on the exit point. This
module adds that footprint to the pixels with the exact area overlap (:func:`accumulate`), or,
for a cell split along a boundary line, the exact overlap of the square's part on one side of
the line (:func:`accumulate_clipped`, via :func:`halfplane_area`).

Every sum is ``np.bincount`` or ``np.add.at`` over inputs in a fixed order, so the image is the
same bits on every run whatever the thread count. Nothing here needs Mitsuba or Dr.Jit.

The pixel grid is a dict with ``p`` (pitch, mm), ``W``, ``H`` (pixels), ``x0`` (world x of the
image's left edge, mm) and ``y_top`` (world y of its top edge, mm); pixel (u, v) spans
``x0 + [u, u + 1) p`` and ``y_top - [v, v + 1) p`` (docs/conventions.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def accumulate(image: np.ndarray, grid: dict[str, Any], leaves: tuple[np.ndarray, ...],
               keep: np.ndarray | None, s: float) -> None:
    """Splat leaves into the float64 ``image``: each spreads its power over the square of side
    ``s`` (mm) centred on its exit point, with the exact area overlap of that square with the
    (up to four) pixels it touches.

    ``image`` is the flat (row-major, ``H * W``) float64 accumulator, added to in place;
    ``leaves`` is ``(lane, x, y, power)`` (the lane is not used here; exit point in mm, power
    in units of one pixel's full power); ``keep`` selects the leaves to splat (None: all).
    Footprints reaching past the image border are clipped to it.

    ``np.bincount`` sums its weights sequentially in input order, and the input order is fixed,
    so the result is the same bits on every run, whatever the thread count (atomic adds from
    several threads would not be).
    """
    _, px, py, value = leaves
    sel = None if keep is None else np.flatnonzero(keep)
    size = value.size if sel is None else sel.size
    if size == 0:
        return
    p, W, H = grid["p"], grid["W"], grid["H"]
    if float(s) > p * (1.0 + 1e-12):
        _accumulate_wide(image, grid, px, py, value, sel, float(s) / p)
        return
    half = 0.5 * float(s) / p
    base = np.empty(size, np.int64)  # pixel index of each footprint's top-left corner
    wts = np.empty((4, size))  # its power on the 2 x 2 pixels from there
    edges = []  # footprints on the image border (rare): (iu0, iv0, weights, positions)
    # Chunk by chunk, so that the temporaries stay in the cache (the same values as whole
    # arrays: every step is elementwise).
    for a in range(0, size, _CHUNK):
        b = min(a + _CHUNK, size)
        cx, cy, cv = ((px[a:b], py[a:b], value[a:b]) if sel is None else
                      (px[sel[a:b]], py[sel[a:b]], value[sel[a:b]]))
        gu = (cx - grid["x0"]) / p - half  # footprint's low edge, pixel units
        gv = (grid["y_top"] - cy) / p - half
        u0, v0 = np.floor(gu), np.floor(gv)
        fu0 = np.minimum((u0 + 1.0 - gu) / (2.0 * half), 1.0)  # >= 0: u0 <= gu < u0 + 1
        fv0 = np.minimum((v0 + 1.0 - gv) / (2.0 * half), 1.0)
        iu0, iv0 = u0.astype(np.int64), v0.astype(np.int64)
        a0 = cv * fv0
        a1 = np.subtract(cv, a0, out=fv0)  # value * (1 - fv0), never negative
        w = wts[:, a:b]
        np.multiply(a0, fu0, out=w[0])
        np.subtract(a0, w[0], out=w[1])
        np.multiply(a1, fu0, out=w[2])
        np.subtract(a1, w[2], out=w[3])
        np.multiply(iv0, W, out=base[a:b])
        base[a:b] += iu0
        inside = (iu0 >= 0) & (iu0 < W - 1) & (iv0 >= 0) & (iv0 < H - 1)
        if not inside.all():
            out = np.flatnonzero(~inside)
            edges.append((iu0[out], iv0[out], w[:, out], a + out))
    corners = ((0, 0), (1, 0), (0, 1), (1, 1))
    if edges:  # clip the border footprints to the image, then drop them
        iu0, iv0, w, at = (np.concatenate(c, axis=-1) for c in zip(*edges, strict=True))
        for i, (du, dv) in enumerate(corners):
            iu, iv = iu0 + du, iv0 + dv
            ok = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
            _splat(image, (iv * W + iu)[ok], w[i][ok])
        inside = np.ones(size, bool)
        inside[at] = False
        base, wts = base[inside], wts[:, inside]
    if base.size == 0:
        return
    if 4 * base.size < image.size // 8:
        _splat(image, np.concatenate([base + du + W * dv for du, dv in corners]),
               np.concatenate(list(wts)))
        return
    # One bincount per corner of the 2 x 2 block, shifted into place: the same sums in the
    # same order on every run, without building 4N-long index arrays. Only the span of the
    # footprints is counted (the pixels beyond it would get + 0.0).
    lo = int(base.min())
    base -= lo
    span = int(base.max()) + 1
    for (du, dv), w in zip(corners, wts, strict=True):
        at = lo + du + W * dv
        image[at:at + span] += np.bincount(base, weights=w, minlength=span)


#: Leaves per chunk of :func:`accumulate`'s elementwise steps.
_CHUNK = 1 << 15


def _accumulate_wide(image: np.ndarray, grid: dict[str, Any], px: np.ndarray, py: np.ndarray,
                     value: np.ndarray, sel: np.ndarray | None, S: float) -> None:
    """:func:`accumulate` for footprints wider than a pixel (side ``S > 1`` pixels): each
    touches up to ``m x m`` pixels, ``m = ceil(S) + 1``, with the product of its 1-D overlaps.

    A side within 1e-9 px above an integer counts as that integer (float rounding of
    ``cell_px`` pixels): at most 1e-9 of a footprint's power is then dropped. Chunk by chunk
    (consecutive leaves lie in few rows), the chunk's weights are summed by one
    ``np.bincount`` over the span of pixels they reach (``np.add.at`` where that span is much
    longer than the chunk), in input order, so the image is the same bits on every run.
    """
    p, W, H = grid["p"], grid["W"], grid["H"]
    m = int(np.ceil(S - 1e-9)) + 1
    size = value.size if sel is None else sel.size
    step = max(1, _WIDE_CHUNK // (m * m))
    cells = np.arange(m, dtype=np.float64)[:, None]
    rows = (np.arange(m) * W)[:, None, None]    # (row offset, column offset, leaf)
    cols = np.arange(m)[None, :, None]
    for a in range(0, size, step):
        b = min(a + step, size)
        cx, cy, cv = ((px[a:b], py[a:b], value[a:b]) if sel is None else
                      (px[sel[a:b]], py[sel[a:b]], value[sel[a:b]]))
        gu = (cx - grid["x0"]) / p - 0.5 * S  # footprint's low edge, pixel units
        gv = (grid["y_top"] - cy) / p - 0.5 * S
        u0, v0 = np.floor(gu), np.floor(gv)
        # 1-D overlaps of [g, g + S] with the pixels u0 + i, over S (the v side times power).
        ou = np.minimum(u0 + cells + 1.0, gu + S)
        ou -= np.maximum(u0 + cells, gu)
        np.clip(ou, 0.0, None, out=ou)
        ou *= 1.0 / S
        ov = np.minimum(v0 + cells + 1.0, gv + S)
        ov -= np.maximum(v0 + cells, gv)
        np.clip(ov, 0.0, None, out=ov)
        ov *= cv / S
        wts = (ov[:, None, :] * ou[None, :, :]).ravel()
        iu0, iv0 = u0.astype(np.int64), v0.astype(np.int64)
        idx = ((iv0 * W + iu0)[None, None, :] + rows + cols).ravel()
        if not (iu0.min() >= 0 and iu0.max() <= W - m and iv0.min() >= 0
                and iv0.max() <= H - m):  # clip the footprints on the border to the image
            shape = (m, m, b - a)
            iu = np.broadcast_to(iu0[None, None, :] + cols, shape).ravel()
            iv = np.broadcast_to(iv0[None, None, :] + rows // W, shape).ravel()
            ok = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
            idx, wts = idx[ok], wts[ok]
        if idx.size == 0:
            continue
        lo = int(idx.min())
        span = int(idx.max()) - lo + 1
        if span > 8 * idx.size:
            np.add.at(image, idx, wts)
        else:
            image[lo:lo + span] += np.bincount(idx - lo, weights=wts, minlength=span)


#: Footprint weights per chunk of :func:`_accumulate_wide`.
_WIDE_CHUNK = 1 << 16


def _splat(image: np.ndarray, idx: np.ndarray, wts: np.ndarray) -> None:
    """``image[idx] += wts`` with repeated indices summed, in input order (deterministic):
    ``np.add.at`` for few values, a full-length ``np.bincount`` for many."""
    if idx.size == 0:
        return
    if idx.size < image.size // 8:
        np.add.at(image, idx, wts)
    else:
        image += np.bincount(idx, weights=wts, minlength=image.size)


def halfplane_area(x0: np.ndarray, x1: np.ndarray, y0: np.ndarray, y1: np.ndarray,
                   ax: np.ndarray, ay: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Area of ``{ax x + ay y <= c}`` inside the rectangles ``[x0, x1] x [y0, y1]``
    (elementwise, any consistent length unit; empty rectangles give 0)."""
    swap = np.abs(ay) > np.abs(ax)  # integrate along the axis with the smaller coefficient
    x0, y0 = np.where(swap, y0, x0), np.where(swap, x0, y0)
    x1, y1 = np.where(swap, y1, x1), np.where(swap, x1, y1)
    ax, ay = np.where(swap, ay, ax), np.where(swap, ax, ay)
    w = np.maximum(x1 - x0, 0.0)
    hgt = np.maximum(y1 - y0, 0.0)
    safe = np.where(ax == 0.0, 1.0, ax)
    # Width of the rectangle's row at height y inside the half-plane: clip(a + b y, 0, w).
    pos = ax > 0
    a = np.where(pos, c / safe - x0, x1 - c / safe)
    b = np.where(pos, -ay / safe, ay / safe)
    t0, t1 = a + b * y0, a + b * np.maximum(y1, y0)

    def G(t):  # integral of clip(u, 0, w) du from 0 to t
        u = np.clip(t, 0.0, w)
        return 0.5 * u * u + w * np.maximum(t - w, 0.0)

    dt = t1 - t0
    small = np.abs(dt) <= 1e-9 * np.maximum(w, 1e-300)
    mean = np.where(small, np.clip(0.5 * (t0 + t1), 0.0, w),
                    (G(t1) - G(t0)) / np.where(small, 1.0, dt))
    area = hgt * mean
    # No line (ax = ay = 0): everything or nothing.
    return np.where(ax == 0.0, np.where(c >= 0.0, w * hgt, 0.0), area)


def accumulate_clipped(image: np.ndarray, grid: dict[str, Any], cx: np.ndarray,
                       cy: np.ndarray, value: np.ndarray, sgn: np.ndarray, s: float,
                       gx: np.ndarray, gy: np.ndarray, h: np.ndarray) -> None:
    """Splat the part ``gx dx + gy dy <= h`` (entry-plane offsets from the cell centre) of
    cells of side ``s`` whose centres exit at (cx, cy), with the exact area overlap of that
    polygon with each pixel. ``value`` is the whole cell's power; ``sgn`` the exit sign (the
    exit offset is ``sgn`` times the entry offset). Sums in a fixed order, like
    :func:`accumulate`."""
    if value.size == 0:
        return
    p, W, H = grid["p"], grid["W"], grid["H"]
    S = float(s) / p
    cu = (cx - grid["x0"]) / p
    cv = (grid["y_top"] - cy) / p
    # The line in pixel offsets (du, dv) from the footprint centre: x = p du, y = -p dv.
    au, av, hp = sgn * gx, -sgn * gy, h / p
    u0 = np.floor(cu - 0.5 * S)
    v0 = np.floor(cv - 0.5 * S)
    m = 2 if S <= 1.0 else int(np.ceil(S - 1e-12)) + 1  # pixels per axis it may touch
    idx, wts = [], []
    for du in range(m):
        lo_u = np.maximum(u0 + du, cu - 0.5 * S) - cu
        hi_u = np.minimum(u0 + du + 1.0, cu + 0.5 * S) - cu
        for dv in range(m):
            lo_v = np.maximum(v0 + dv, cv - 0.5 * S) - cv
            hi_v = np.minimum(v0 + dv + 1.0, cv + 0.5 * S) - cv
            area = halfplane_area(lo_u, hi_u, lo_v, hi_v, au, av, hp)
            iu, iv = (u0 + du).astype(np.int64), (v0 + dv).astype(np.int64)
            ok = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H) & (area > 0.0)
            idx.append((iv * W + iu)[ok])
            wts.append((value * area / (S * S))[ok])
    _splat(image, np.concatenate(idx), np.concatenate(wts))
