"""The pose of a polygon cut by the image border: the one whose whole polygon shows its edges.

Three or four lines of a cut polygon (six or eight numbers for five unknowns with the apex
free) can be fitted exactly, or nearly, by a wrong pose: on a 3-line cut at (120.1, 34.0,
-5.2) deg the inversion from the known-apex start reached a pose 80 deg off with a residual
of 4e-13 mm, whose forward polygon shows two edges in the frame where the image shows three.
A pose stands only where its forward polygon, clipped to the frame, shows the measured lines
and no other long edge (:func:`reproduces`); where the first inversion's does not,
:func:`cut_pose` inverts again from a grid of starts (:data:`CUT_START_GRID`) and keeps the
best pose that does.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.invert import LineFeatures, invert_lines
from solver.invert.result import RESULT_FIELDS, InversionResult
from solver.pixel_grid import PixelGrid

#: A measured line is shown by the pose when it lies within this angle (deg) and offset
#: (pixels) of an edge line the pose's forward polygon shows in the frame (the rough start
#: lines of a hull are a degree or two and a pixel or two off); every shown edge longer than
#: :data:`CUT_SHOWN_PX` must be matched (shorter ones the measurements may miss: the
#: geometric one drops a 21.8 px edge beside the border, its ends' clearance leaving too few
#: pixels).
CUT_TOL_DEG, CUT_TOL_PX = 3.0, 3.0
CUT_SHOWN_PX = 32.0
#: Starts ``(theta, phi, gamma)`` (deg) of the inversion from a grid: 216 poses, 8 deg in
#: tilt, 30 deg in azimuth, 40 deg in roll (on the 3-line cut above, 111 of them reach the
#: one pose that reproduces the lines, 1.9 deg from the truth for a hull's rough lines).
CUT_START_GRID = ([8.0, 16.0, 24.0, 32.0, 40.0, 48.0], np.arange(0.0, 360.0, 30.0),
                  [-40.0, 0.0, 40.0])


def reproduces(R: NDArray, t: ArrayLike, angle: NDArray, offset: NDArray, cube: CubeCorner,
               grid: PixelGrid) -> bool:
    """Whether the forward polygon of ``(R, t)`` shows the lines ``angle``, ``offset`` (rad,
    mm) in the frame of ``grid``, and no other edge longer than :data:`CUT_SHOWN_PX`."""
    from solver.forward import returned_polygon
    from solver.imagefit.frame_cut import frame_cut
    from solver.imagefit.lines import lines_of_polygon

    f_ang, f_off = lines_of_polygon(returned_polygon(R, cube, t).vertices)
    cut = frame_cut(f_ang, f_off, grid, CUT_SHOWN_PX * grid.pixel_mm)
    k = len(f_ang)
    shown = np.ones(k, bool) if cut is None else cut.visible
    in_frame = np.ones(k, bool) if cut is None else cut.lengths_mm > 0
    matched = np.zeros(k, bool)
    for a, o in zip(angle, offset, strict=True):
        d = np.where(in_frame, np.abs(np.angle(np.exp(1j * (f_ang - a)))), np.inf)
        j = int(np.argmin(d))
        if d[j] > np.deg2rad(CUT_TOL_DEG) or abs(f_off[j] - o) > CUT_TOL_PX * grid.pixel_mm:
            return False
        matched[j] = True
    return bool(np.all(matched[shown]))


def take_row(r: InversionResult, i: int) -> InversionResult:
    """Row ``i`` of an inversion result, as a one-row result."""
    return InversionResult(**{f: getattr(r, f)[i:i + 1] for f in RESULT_FIELDS})


def cut_pose(features: LineFeatures, cube: CubeCorner, grid: PixelGrid,
             t_modes: tuple = (None,), apex_max_mm: float | None = None,
             misfit_check: bool = True) -> InversionResult | None:
    """The one-row inversion of a cut polygon's lines (one row of ``features``) whose pose
    reproduces them (:func:`reproduces`), the least chi-square of those; None if none does.

    ``t_modes``: the apex settings tried (None free, or a known ``(x, y)`` mm), first each
    by :func:`solver.invert.invert_lines`, then from :data:`CUT_START_GRID` with the first.
    """
    from solver.invert.general import invert_general

    valid = features.valid[0]
    ang, off = features.angle[0][valid], features.offset[0][valid]
    best: tuple[float, InversionResult] | None = None

    def keep(r: InversionResult) -> None:
        nonlocal best
        for i in np.flatnonzero(r.ok):
            if ((best is None or r.chi2[i] < best[0])
                    and reproduces(r.R[i], r.t_xy[i], ang, off, cube, grid)):
                best = (float(r.chi2[i]), take_row(r, i))

    for t in t_modes:
        keep(invert_lines(features, cube, t, scale_mm=grid.pixel_mm, partial=True,
                          misfit_check=misfit_check, apex_max_mm=apex_max_mm))
    if best is None:
        th, ph, ga = (np.deg2rad(g).ravel() for g in np.meshgrid(*CUT_START_GRID, indexing="ij"))
        n = th.size
        t0 = t_modes[0]
        P = np.stack([th * np.cos(ph), th * np.sin(ph), ga, np.zeros(n), np.zeros(n)], -1)
        rows = features.rows(np.zeros(n, int))
        keep(invert_general(rows, cube, None if t0 is None else np.asarray(t0, float), 50,
                            1e-12, misfit_check, grid.pixel_mm, True, apex_max_mm,
                            (P if t0 is None else P[:, :3], np.ones(n, bool))))
    return None if best is None else best[1]
