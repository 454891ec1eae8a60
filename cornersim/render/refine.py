"""Edge-cell refinement of the specular integrator's beam cells.

A beam cell is exact wherever all of its light takes the same path (its footprint tiles the
image, :mod:`cornersim.render.splat`); only cells that straddle a discontinuity (an aperture
edge, a TIR boundary, a change in which leaves are accepted) are approximated, and those are
refined:

1. a cell is flagged if its signature (accepted throughput and the set of accepted leaves)
   differs from any of its 8 neighbours (:func:`flag_cells`, :meth:`BlockLevel.flags`). Every
   cell that a straight edge crosses is flagged: the edge passes through the interior of the
   convex hull of the 3 x 3 neighbour centres, so it separates two of them, and the cell
   differs from the one on the other side of the edge;
2. each flagged cell is replaced (its own leaves dropped) by q x q sub-cells, level by level
   (:func:`refine_factors`, :func:`refine_cells`);
3. on the last level every cell is split exactly along the nearest line where its centre
   ray's face sequence changes, the far side traced by a second ray, and both parts splatted
   as exact polygon images; a cell that two lines cross (a vertex) is subdivided
   ``CORNER_SPLIT`` x ``CORNER_SPLIT`` instead (:func:`last_level`, :func:`split_cells`).
   A lit cell's lines are those up to its last accepted leaf, unless a later line crosses it
   and its corners accept other leaves (:func:`_later_line`, :func:`_probes_differ`): then
   all of them.

Lengths in mm; cell indices count cells of the current level from the level-0 origin.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cornersim.render.chain import INF, Optics, collect, trace
from cornersim.render.splat import accumulate, accumulate_clipped

#: Default sub-division of flagged cells (refine x refine sub-cells).
DEFAULT_REFINE = 2
#: Two cell signatures differ when their accepted throughputs differ by more than this.
#: Cells with the same face sequence get bitwise-identical float32 weights, so anything
#: above float32 rounding (1e-7) works; 1e-6 keeps clear of it.
SIGNATURE_TOL = 1e-6
#: Last-level cells that two boundary lines cross (corners) are split into CORNER_SPLIT^2
#: sub-cells, up to CORNER_LEVELS times, and further (at most CORNER_LEVELS_WIDE times in
#: all) while they are wider than 1 / CORNER_SPLIT^2 of a pixel: that only happens for cells
#: wider than a pixel (``cell_px`` > 1: the optics' supersampled render), whose corner pixels
#: would otherwise keep up to cell_px^2 times the sampling error of the camera's.
CORNER_SPLIT = 4
CORNER_LEVELS = 2
CORNER_LEVELS_WIDE = 4


def refine_cells(dr: Any, mi: Any, optics: Optics, refine: int, scene: Any,
                 grid: dict[str, Any], image: np.ndarray, level: DenseLevel, jj: np.ndarray,
                 ii: np.ndarray, j0: int, i0: int, sc: float, stats: dict[str, int]) -> None:
    """Replace the flagged level-0 cells (jj, ii) by sub-cells, level by level, and splat them.

    ``level`` holds the level-0 signatures, ``(j0, i0)`` is the level-0 lattice's origin in
    cells of side ``sc`` (mm) from the image's top-left corner, ``refine`` the total
    sub-division (:func:`refine_factors`). Each level's flagged cells are split into q x q
    sub-cells; the last level is split exactly along its boundary lines
    (:func:`last_level`). Counts go into ``stats``.
    """
    size = sc
    factors = refine_factors(refine) or [1]  # refine 1: flagged cells re-traced
    for depth, q in enumerate(factors):
        stats[f"flagged_{depth}"] = int(jj.size)
        if jj.size == 0:
            break
        cj = (jj[:, None, None] * q + np.arange(q)[None, :, None]).repeat(q, 2)
        ci = (ii[:, None, None] * q + np.arange(q)[None, None, :]).repeat(q, 1)
        size = size / q
        xs, ys = centres(mi, grid, cj.ravel(), ci.ravel(), j0, i0, sc, size)
        if depth == len(factors) - 1:
            # Last level: each cell's light is split exactly along its boundary line.
            last_level(dr, mi, optics, scene, grid, image, xs, ys, size, stats)
            break  # the last level needs no flags
        sink = []
        w_c, b_c = trace(dr, mi, optics, scene, grid, xs, ys, size, sink)
        bits = np.asarray(b_c)
        leaves = collect(dr, mi, sink, bits)
        level = BlockLevel(jj, ii, q, np.asarray(w_c).reshape(-1, q, q),
                           bits.reshape(-1, q, q), level)
        flags = level.flags()
        accumulate(image, grid, leaves, ~flags.ravel()[leaves[0]], size)
        jj, ii = cj[flags], ci[flags]


def last_level(dr: Any, mi: Any, optics: Optics, scene: Any, grid: dict[str, Any],
               image: np.ndarray, xs: Any, ys: Any, size: float, stats: dict[str, int],
               depth: int = 0) -> None:
    """Trace the last level's cells and splat them, each split along its boundary.

    A cell whose centre path's nearest constraint line crosses the cell is split by
    that line: the centre's leaves get the part of the cell on its side, and a second
    ray, traced on the far side, gives the leaves of the other part. Each part is
    splatted as the exact image of its polygon (square cut by a line). A cell that a
    second line also crosses (a corner, seen from either ray) is split into
    ``CORNER_SPLIT^2`` sub-cells instead, ``CORNER_LEVELS`` times at most (more for cells
    still wider than ``1 / CORNER_SPLIT^2`` px, up to ``CORNER_LEVELS_WIDE``); after that it
    keeps a sampling error.
    """
    xs_np = np.asarray(xs, dtype=np.float64)
    ys_np = np.asarray(ys, dtype=np.float64)
    bound: list = []
    sink: list = []
    _, b_c = trace(dr, mi, optics, scene, grid, xs, ys, size, sink, bound)
    bits_c = np.asarray(b_c)
    gx, gy, h, key2, *every = (np.asarray(a, dtype=np.float64) for a in bound)
    # A later line (after the cell's last accepted leaf) that crosses the cell and changes
    # its accepted leaves bounds it too: then all of the chain's lines count.
    later = _later_line(gx, gy, h, key2, *every, bits_c, 0.5 * size)
    later[later] = _probes_differ(dr, mi, optics, scene, grid, xs_np[later], ys_np[later],
                                  size, bits_c[later], gx[later], gy[later], h[later], 1.0)
    stats[f"later_cells_{depth}"] = int(later.sum())
    for a, b in zip((gx, gy, h, key2), every, strict=True):
        a[later] = b[later]
    lane_a = collect(dr, mi, sink, np.asarray(b_c), signs=True)
    may_split = depth < CORNER_LEVELS or (depth < CORNER_LEVELS_WIDE
                                          and size > grid["p"] / CORNER_SPLIT ** 2)
    l1 = np.abs(gx) + np.abs(gy)
    corner = (key2 < 0.5 * size) & (np.abs(h) < 0.5 * size * l1) & may_split
    h = np.where(corner, INF, h)  # corners are subdivided, not split
    split, bx, by = split_cells(gx, gy, h, xs_np, ys_np, size)  # flips gx, gy, h
    gx, gy, h = gx[split], gy[split], h[split]
    if split.size:
        bound_b: list = []
        sink_b: list = []
        _, b_b = trace(dr, mi, optics, scene, grid, mi.Float(bx), mi.Float(by), size,
                       sink_b, bound_b)
        lane_b = collect(dr, mi, sink_b, np.asarray(b_b), signs=True)
        if may_split:
            # The far side must be bounded by the same line alone: the far ray's
            # nearest line, moved to the cell centre, must be the near one turned
            # round, and no other line of its may come within a cell of it.
            fx, fy, fh, fk2, *f_every = (np.asarray(a, dtype=np.float64) for a in bound_b)
            # A later line of the far ray's within a cell of it: corner if it changes the
            # accepted leaves at a corner of the far side.
            bits_b = np.asarray(b_b)
            f_later = _later_line(fx, fy, fh, fk2, *f_every, bits_b, size)
            f_later[f_later] = _probes_differ(
                dr, mi, optics, scene, grid, xs_np[split][f_later], ys_np[split][f_later],
                size, bits_b[f_later], gx[f_later], gy[f_later], h[f_later], -1.0)
            fh = fh - fx * (xs_np[split] - bx) - fy * (ys_np[split] - by)
            fl1 = np.abs(fx) + np.abs(fy) + 1e-300
            al1 = np.abs(gx) + np.abs(gy)
            same = ((np.abs(fx / fl1 + gx / al1) + np.abs(fy / fl1 + gy / al1) < 1e-3)
                    & (np.abs(fh / fl1 + h / al1) < 1e-3 * size))
            crossed = np.abs(fh) < 0.5 * size * fl1
            bad = (crossed & ~same) | (fk2 < size) | f_later
            corner[split[bad]] = True
    stats[f"last_cells_{depth}"] = int(xs_np.size)
    stats[f"split_cells_{depth}"] = int(split.size)
    # Centre rays: whole cells where no line crosses, the centre's side elsewhere.
    part = np.full(xs_np.size, -1, np.int64)
    part[split] = np.arange(split.size)
    part[corner] = -2
    k = part[lane_a[0]]
    accumulate(image, grid, lane_a[:4], k == -1, size)
    cut = k >= 0
    kk = k[cut]
    accumulate_clipped(image, grid, lane_a[1][cut], lane_a[2][cut], lane_a[3][cut],
                        lane_a[4][cut], size, gx[kk], gy[kk], h[kk])
    if split.size:
        # Far rays: the far side of the line, placed as the exit of the cell centre.
        kb = lane_b[0]
        ok = ~corner[split][kb]
        kb, sgn = kb[ok], lane_b[4][ok]
        cx = lane_b[1][ok] + sgn * (xs_np[split][kb] - bx[kb])
        cy = lane_b[2][ok] + sgn * (ys_np[split][kb] - by[kb])
        accumulate_clipped(image, grid, cx, cy, lane_b[3][ok], sgn, size,
                            -gx[kb], -gy[kb], -h[kb])
    if corner.any():
        q = CORNER_SPLIT
        eps = ((np.arange(q) + 0.5) / q - 0.5) * size
        shape = (int(corner.sum()), q, q)
        cx = np.broadcast_to(xs_np[corner][:, None, None] + eps[None, None, :],
                             shape).ravel()
        cy = np.broadcast_to(ys_np[corner][:, None, None] - eps[None, :, None],
                             shape).ravel()
        last_level(dr, mi, optics, scene, grid, image, mi.Float(cx), mi.Float(cy), size / q,
                   stats, depth + 1)


#: Probes of a cell (:func:`_probes_differ`) sit this fraction of its half-side inside its
#: corners: a later line that cuts off less of a corner (an area below 5e-7 of the cell) is
#: not seen.
PROBE_INSET = 1e-3


def _later_line(gx: np.ndarray, gy: np.ndarray, h: np.ndarray, key2: np.ndarray,
                ax: np.ndarray, ay: np.ndarray, ah: np.ndarray, akey2: np.ndarray,
                bits: np.ndarray, reach: float) -> np.ndarray:
    """Lit cells whose lines up to the last accepted leaf (``gx, gy, h, key2``, as
    :func:`cornersim.render.chain.trace` gives them) miss a later line of all of the chain's
    (``ax, ay, ah, akey2``) that comes within ``reach`` (L1 distance, mm) of the traced
    point, and that are not already corners of their own lines."""
    l1 = np.abs(gx) + np.abs(gy)
    key = np.where(l1 > 0, np.abs(h) / np.where(l1 > 0, l1, 1.0), np.inf)
    al1 = np.abs(ax) + np.abs(ay)
    akey = np.where(al1 > 0, np.abs(ah) / np.where(al1 > 0, al1, 1.0), np.inf)
    own_corner = (key2 < reach) & (key < reach)
    nearer = ((akey < key) & (akey < reach)) | ((akey2 < key2) & (akey2 < reach))
    return (bits != 0) & nearer & ~own_corner


def _probes_differ(dr: Any, mi: Any, optics: Optics, scene: Any, grid: dict[str, Any],
                   cx: np.ndarray, cy: np.ndarray, size: float, bits: np.ndarray,
                   gx: np.ndarray, gy: np.ndarray, h: np.ndarray, sense: float) -> np.ndarray:
    """Whether the accepted leaves (signature bits) at any corner of each cell (centre
    ``cx, cy``, side ``size``, mm) differ from ``bits``.

    Only the corners on one side of the cell's line ``gx dx + gy dy = h`` are probed: the
    centre's side (``sense = 1``, the side ``<= h`` where ``h >= 0``) or the far one
    (``sense = -1``). A straight line that crosses a side's part of the square leaves one of
    the square's corners on that side beyond it, unless it only cuts off a corner of the
    part where it meets the cell's line (a triangle between the two lines, not seen).
    """
    if cx.size == 0:
        return np.zeros(0, bool)
    f = 0.5 * size * (1.0 - PROBE_INSET)
    dx = np.array([-f, f, -f, f])[None, :]
    dy = np.array([f, f, -f, -f])[None, :]
    turn = np.where(h >= 0, 1.0, -1.0)[:, None] * sense
    ok = turn * (gx[:, None] * dx + gy[:, None] * dy - h[:, None]) <= 0
    px, py = (cx[:, None] + dx)[ok], (cy[:, None] + dy)[ok]
    _, b = trace(dr, mi, optics, scene, grid, mi.Float(px), mi.Float(py), size, [])
    differs = np.zeros(ok.shape, bool)
    differs[ok] = np.asarray(b) != np.broadcast_to(bits[:, None], ok.shape)[ok]
    return differs.any(axis=1)


def split_cells(gx: np.ndarray, gy: np.ndarray, h: np.ndarray, xs: np.ndarray,
                ys: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells of side ``s`` centred at (xs, ys) that their boundary line crosses, and where to
    trace their far side.

    The line is ``gx dx + gy dy = h`` (entry-plane offsets from the centre, mm); the centre
    is on the side ``<= h`` if ``h >= 0``. ``gx, gy, h`` are flipped in place, for the cells
    returned, so that the centre's side is ``<= h``. The far-side ray starts halfway between
    the line and the cell's farthest corner on that side.

    Returns ``(indices, x, y)``: the split cells and their far-side entry points.
    """
    l1 = np.abs(gx) + np.abs(gy)
    split = np.nonzero((np.abs(h) < 0.5 * s * l1) & (l1 > 0))[0]
    flip = h[split] < 0
    for a in (gx, gy, h):
        a[split[flip]] *= -1.0
    g2 = gx[split] ** 2 + gy[split] ** 2
    # Distances along the unit normal (gx, gy) / |g|: line h / |g|, far corner s l1 / (2 |g|).
    t = 0.5 * (h[split] + 0.5 * s * l1[split]) / g2
    return split, xs[split] + t * gx[split], ys[split] + t * gy[split]


def flag_cells(sig_w: np.ndarray, sig_bits: np.ndarray) -> np.ndarray:
    """Cells whose signature differs from any of their 8 neighbours, shape of the inputs.

    Only the box of the lit cells (any accepted leaf; a dark cell's signature is zero) and one
    cell around it is compared: beyond it every cell and its neighbours are dark.
    """
    flags = np.zeros(sig_w.shape, bool)
    lit_rows = np.flatnonzero(sig_bits.any(axis=1))
    if lit_rows.size == 0:
        return flags
    lit_cols = np.flatnonzero(sig_bits[lit_rows[0]:lit_rows[-1] + 1].any(axis=0))
    box = (slice(max(lit_rows[0] - 1, 0), lit_rows[-1] + 2),
           slice(max(lit_cols[0] - 1, 0), lit_cols[-1] + 2))
    flags[box] = _flag_box(sig_w[box], sig_bits[box])
    return flags


def _flag_box(sig_w: np.ndarray, sig_bits: np.ndarray) -> np.ndarray:
    """:func:`flag_cells` of a box (cells outside it are not compared)."""
    flags = np.zeros(sig_w.shape, bool)
    rows, cols = sig_w.shape
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, rows - dy), slice(max(0, -dx), cols - max(0, dx)))
        b = (slice(dy, rows), slice(max(0, dx), cols - max(0, -dx)))
        diff = (np.abs(sig_w[a] - sig_w[b]) > SIGNATURE_TOL) | (sig_bits[a] != sig_bits[b])
        flags[a] |= diff
        flags[b] |= diff
    return flags


def centres(mi: Any, grid: dict, j: np.ndarray, i: np.ndarray, j0: int, i0: int,
            sc: float, side: float) -> tuple[Any, Any]:
    """World centres of cells (j, i) of side ``side``, indices local to the level-0 origin."""
    per = round(sc / side)  # cells of this level per level-0 cell
    xs = grid["x0"] + (mi.Float((i + i0 * per).astype(np.float64)) + 0.5) * side
    ys = grid["y_top"] - (mi.Float((j + j0 * per).astype(np.float64)) + 0.5) * side
    return xs, ys


def refine_factors(refine: int) -> list[int]:
    """Split the total refinement (a power of two) into levels of 4, a 2 (if any) first,
    so that the last, sheared level has q = 4 wherever refine >= 4."""
    r = int(refine)
    if r < 1 or r & (r - 1):
        raise ValueError(f"refine must be a power of two, got {refine}")
    factors = []
    while r % 4 == 0:
        factors.append(4)
        r //= 4
    return ([2] if r == 2 else []) + factors


class DenseLevel:
    """Cell signatures of the level-0 lattice (every cell present)."""

    def __init__(self, w: np.ndarray, b: np.ndarray) -> None:
        self.w, self.b = w, b

    def lookup(self, j: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = self.w.shape
        ok = (j >= 0) & (j < rows) & (i >= 0) & (i < cols)
        jc, ic = np.clip(j, 0, rows - 1), np.clip(i, 0, cols - 1)
        return np.where(ok, self.w[jc, ic], 0.0), np.where(ok, self.b[jc, ic], 0)


class BlockLevel:
    """Signatures of one refinement level: q x q children of each flagged parent cell.

    A neighbour that is not in the level lies in an unflagged parent cell, which is uniform,
    so the parent's signature stands for all of it.
    """

    def __init__(self, pj, pi, q: int, w, b, parent) -> None:
        self.q, self.w, self.b, self.parent = q, w, b, parent
        self.pj, self.pi = pj.astype(np.int64), pi.astype(np.int64)
        key = (self.pj << 32) + (self.pi & 0xFFFFFFFF)
        self.order = np.argsort(key, kind="stable")
        self.sorted = key[self.order]

    def _block(self, pj, pi):
        key = (pj.astype(np.int64) << 32) + (pi.astype(np.int64) & 0xFFFFFFFF)
        pos = np.minimum(np.searchsorted(self.sorted, key), self.sorted.size - 1)
        return self.sorted[pos] == key, self.order[pos]

    def lookup(self, j: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pj, pi = np.floor_divide(j, self.q), np.floor_divide(i, self.q)
        found, idx = self._block(pj, pi)
        pw, pb = self.parent.lookup(pj, pi)
        lj, li = j - pj * self.q, i - pi * self.q
        return (np.where(found, self.w[idx, lj, li], pw), np.where(found, self.b[idx, lj, li], pb))

    def flags(self) -> np.ndarray:
        """Children whose signature differs from any of their 8 neighbours, (n, q, q)."""
        q, n = self.q, self.w.shape[0]
        pw = np.zeros((n, q + 2, q + 2), self.w.dtype)
        pb = np.zeros((n, q + 2, q + 2), self.b.dtype)
        pw[:, 1:-1, 1:-1], pb[:, 1:-1, 1:-1] = self.w, self.b
        dst = {-1: slice(0, 1), 0: slice(1, q + 1), 1: slice(q + 1, q + 2)}
        src = {-1: slice(q - 1, q), 0: slice(0, q), 1: slice(0, 1)}
        for dj in (-1, 0, 1):
            for di in (-1, 0, 1):
                if dj == 0 and di == 0:
                    continue
                found, idx = self._block(self.pj + dj, self.pi + di)
                uw, ub = self.parent.lookup(self.pj + dj, self.pi + di)
                nw = self.w[idx][:, src[dj], src[di]]
                nb = self.b[idx][:, src[dj], src[di]]
                f = found[:, None, None]
                pw[:, dst[dj], dst[di]] = np.where(f, nw, uw[:, None, None])
                pb[:, dst[dj], dst[di]] = np.where(f, nb, ub[:, None, None])
        out = np.zeros((n, q, q), bool)
        for dj in (0, 1, 2):
            for di in (0, 1, 2):
                if dj == 1 and di == 1:
                    continue
                nw, nb = pw[:, dj:dj + q, di:di + q], pb[:, dj:dj + q, di:di + q]
                out |= (np.abs(self.w - nw) > SIGNATURE_TOL) | (self.b != nb)
        return out
