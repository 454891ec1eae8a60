"""The accepted leaves of a trace: packed per cell by the trace kernel, collected into numpy.

:func:`cornersim.render.chain.trace` appends one lazy entry per slot (hit) to its ``sink`` and
then a :class:`Packed` entry (each cell's first :data:`PACKED_LEAVES` accepted leaves, from
:func:`pack_leaves`); :func:`collect` gathers them, in a fixed order, for
:mod:`cornersim.render.splat`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: Accepted leaves kept per traced cell by the trace kernel itself (:class:`Packed`).
PACKED_LEAVES = 2


@dataclass(frozen=True)
class Packed:
    """The accepted leaves of one trace, packed per cell (the last entry of its ``sink``).

    ``regs[r]`` holds ``(x, y, power[, sign])`` of each cell's ``r``-th accepted leaf (slots
    ascending), ``bits`` the cells' signature bits: the leaf of slot ``k`` is in register
    ``popcount(bits & (2^k - 1))``. The trace kernel writes these few registers instead of
    every slot's leaf (most slots accept nothing), which is most of its memory traffic.
    :func:`collect` falls back to the per-slot entries (evaluated then, by the same kernel
    again) where a cell accepts more than :data:`PACKED_LEAVES` leaves.
    """

    bits: Any
    regs: list


def pack_leaves(dr: Any, mi: Any, sink: list, signs: bool) -> list:
    """The first :data:`PACKED_LEAVES` accepted leaves of every cell, lazily (see Packed)."""
    ncol = 4 if signs else 3
    regs = [[mi.Float(0.0)] * ncol for _ in range(PACKED_LEAVES)]
    count = mi.UInt32(0)
    for acc, *cols in sink:
        for r in range(PACKED_LEAVES):
            here = acc & (count == r)
            regs[r] = [dr.select(here, v, old) for v, old in zip(cols[:ncol], regs[r],
                                                                 strict=True)]
        count += dr.select(acc, mi.UInt32(1), mi.UInt32(0))
    return regs


def collect(dr: Any, mi: Any, sink: list, bits: np.ndarray,
            signs: bool = False) -> tuple[np.ndarray, ...]:
    """Gather the accepted leaves of one trace into numpy, in a fixed order.

    ``bits`` are the traced cells' signature bits (bit ``k`` set where slot ``k`` accepted a
    leaf); slots no cell accepted are skipped without touching the device.

    Returns ``(lane, x, y, power)``: the traced cell (lane) of each leaf, its exit point (mm)
    and its power (in units of one pixel's full power), slot by slot, lanes ascending; with
    ``signs``, also the exit sign of each leaf (see :func:`trace`).
    """
    used = int(np.bitwise_or.reduce(bits.ravel())) if bits.size else 0
    packed = sink[-1] if sink and isinstance(sink[-1], Packed) else None
    if packed is not None:
        sink = sink[:-1]
        lane_bits = np.asarray(packed.bits)
        if not lane_bits.size or int(np.bitwise_count(lane_bits).max()) <= len(packed.regs):
            return _collect_packed(packed, lane_bits, used, signs, len(sink))
        # A cell accepted more leaves than the registers hold: the per-slot leaves, by the
        # same kernel again (the same values).
        dr.eval(*[a for slot, entry in enumerate(sink) if used >> slot & 1 for a in entry])
    parts = []
    for slot, (acc, px, py, value, sgn) in enumerate(sink):
        if not used >> slot & 1:
            continue
        lane = dr.compress(acc)
        cols = [px, py, value] + ([sgn] if signs else [])
        parts.append((np.asarray(lane, dtype=np.int64),
                      *(np.asarray(dr.gather(mi.Float, c, lane), dtype=np.float64)
                        for c in cols)))
    if not parts:
        empty = np.zeros(0)
        return (np.zeros(0, np.int64), empty, empty, empty) + ((empty,) if signs else ())
    return tuple(np.concatenate(c) for c in zip(*parts, strict=True))


def _collect_packed(packed: Packed, lane_bits: np.ndarray, used: int, signs: bool,
                    slots: int) -> tuple[np.ndarray, ...]:
    """:func:`collect` from the packed registers (every cell's leaves fit in them)."""
    ncol = 4 if signs else 3
    regs = [[np.asarray(c) for c in reg] for reg in packed.regs]
    lanes = [(slot, np.flatnonzero(lane_bits & np.uint32(1 << slot)))
             for slot in range(slots) if used >> slot & 1]
    total = sum(lane.size for _, lane in lanes)
    out = [np.empty(total, np.int64)] + [np.empty(total) for _ in range(ncol)]
    pos = 0
    for slot, lane in lanes:
        end = pos + lane.size
        out[0][pos:end] = lane
        which = np.bitwise_count(lane_bits[lane] & np.uint32((1 << slot) - 1))
        later = [(r, np.flatnonzero(which == r)) for r in range(1, len(regs))]
        for c in range(ncol):
            col = out[1 + c][pos:end]
            col[:] = regs[0][c][lane]
            for r, at in later:
                col[at] = regs[r][c][lane[at]]
        pos = end
    return tuple(out)
