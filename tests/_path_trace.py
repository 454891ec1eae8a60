"""The optical path of the ``trips``-th arrival at the entrance face from inside, from the
independent multi-trip trace (:func:`solver.raytrace_trips.trace_trips`; the judge of
:mod:`cornersim.render.paths`).

The trace reflects the ray back into the glass at every arrival at the entrance face and
records the refracted leaf there with its optical path accumulated segment by segment; nothing
there uses the point-reflection argument or the closed forms it checks.
"""

from __future__ import annotations

import numpy as np

from solver.cube_corner import CubeCorner
from solver.raytrace_trips import ENTRANCE, trace_trips


def trace_opl(R, cube: CubeCorner, xy, t=(0.0, 0.0, 0.0), trips: int = 1):
    """Trace beam rays (travelling along world -z, starting at world xy) to their ``trips``-th
    arrival at the entrance face from inside, and out.

    Returns ``(opl, exit_point, exit_direction, back_hits)``: the optical path (mm) from the
    world plane z = 0 to the glass and back to z = 0 (signed: path above the plane counts
    negative), the world exit point and direction, and the number of back-face reflections
    before that arrival; NaN / -1 for rays that miss the entrance face, and NaN where that
    arrival is a total reflection or does not come within ``8 trips + 8`` hits.
    """
    xy = np.atleast_2d(np.asarray(xy, float))
    N = xy.shape[0]
    tr = trace_trips(R, cube, xy, t, hits=8 * trips + 8)
    arrivals = np.cumsum(tr.history == ENTRANCE, axis=1)
    reached = arrivals[:, -1] >= trips
    at = np.where(reached, np.argmax(arrivals >= trips, axis=1), -1)  # hit index - 1
    back = np.where(reached, np.sum((tr.history >= 0) & (tr.history < ENTRANCE)
                                    & (np.arange(tr.history.shape[1]) < at[:, None]), axis=1),
                    np.sum((tr.history >= 0) & (tr.history < ENTRANCE), axis=1))
    leaf = np.flatnonzero((tr.surface == ENTRANCE) & (tr.hit >= 1))
    leaf = leaf[tr.hit[leaf] == at[tr.ray[leaf]] + 1]
    opl = np.full(N, np.nan)
    out_p = np.full((N, 3), np.nan)
    out_d = np.full((N, 3), np.nan)
    opl[tr.ray[leaf]] = tr.opl[leaf]
    out_p[tr.ray[leaf]] = tr.point[leaf]
    out_d[tr.ray[leaf]] = tr.direction[leaf]
    entered = tr.history[:, 0] >= 0
    return opl, out_p, out_d, np.where(entered, back, -1)
