"""The polygon of a diffraction-limited image measured through the optics, from a pose's start.

:func:`measure_with_optics` wraps the whole-polygon fit (:mod:`solver.imagefit.fit`): its
start lines from a rough pose (:func:`_start_pose`), the face's defocus and the first ghost of
that pose, a polygon cut by the image border started from the whole polygon of the pose of
its remaining edges.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.invert import LineFeatures, invert_lines
from solver.measure import PolygonMeasurement
from solver.optics import OpticalSystem, optics_transfer
from solver.pixel_grid import PixelGrid

#: Refit with the ghost of the fitted pose when its shift moved more than this (pixels): a
#: ghost edge off by ``d`` moves the primary's lines by about ``g d`` (``g ~ 0.2 %``).
GHOST_SHIFT_TOL_PX = 0.05


def _start_pose(ang: NDArray, off: NDArray, cube: CubeCorner, apex_max_mm: float = 0.1,
                t_xy: ArrayLike | None = None):
    """A pose ``(R, t_xy)`` from rough lines, or None (``t_xy`` given: the apex there, the
    solve's ``--apex-on-axis``; else free, as below).

    A hexagon whose two opposite edges are spurious (a parallelogram's cut corners) does not
    invert; then each set of four lines (one opposite pair left out) is tried, and of those
    that invert the one whose lines fit best (least offset residual) is taken. The spurious
    pair is usually the shortest, but not always: light beyond an acute corner (a higher
    round trip, docs/optics.md) bends the threshold hull into near-copies of the long edges,
    which then hold most of the boundary, as at (100, 35, -20) deg, l = 12.1 mm.

    The lines are chosen with the apex on the axis first (a free apex lets a wrong set of four
    fit best: a whole frame's fit then did not converge), free where none inverts on the axis
    (a parallelogram 0.095 mm off the axis), then inverted with the apex free where that
    inverts: the face's depth map and the ghost are built from this pose, and an
    apex-on-axis pose of an off-axis corner is biased (it put a floor of 0.21 to 0.26 times
    the bound on noise-free renders with the apex 0.08 mm off; 0.01 or less free).
    """
    modes = ((0.0, 0.0), None) if t_xy is None else (tuple(t_xy),)
    chosen = None
    for t in modes:  # all lines
        r = _invert(ang[None], off[None], cube, t, apex_max_mm)
        if bool(r.ok[0]):
            chosen = (ang, off, r)
            break
    if chosen is None and len(ang) == 6:
        order = np.argsort(np.mod(ang, 2 * np.pi))
        a, o = ang[order], off[order]
        for t in modes:  # four of them, the apex on the axis first
            for pair in range(3):
                keep = np.array([i for i in range(6) if i % 3 != pair])
                r = _invert(a[keep][None], o[keep][None], cube, t, apex_max_mm)
                if bool(r.ok[0]) and (chosen is None
                                      or r.residual_mm[0] < chosen[2].residual_mm[0]):
                    chosen = (a[keep], o[keep], r)
            if chosen is not None:
                break
    if chosen is None:
        return None
    a, o, r = chosen
    if t_xy is None:
        free = _invert(a[None], o[None], cube, None, apex_max_mm)
        r = free if bool(free.ok[0]) else r
    return r.R[0], r.t_xy[0]


#: Largest angle (deg) between an initial line and the nearest edge line of the start pose's
#: forward polygon for the initial lines to stand as the start.
START_LINE_TOL_DEG = 2.0


def _lines_agree(angle: ArrayLike, vertices: NDArray) -> bool:
    """Whether every initial line lies within :data:`START_LINE_TOL_DEG` of an edge line of the
    forward polygon ``vertices``: a hull that missed a short edge of a hexagon (0.18 mm at
    sample 7 of optics_check) puts a spurious line there, 40 deg off, which the pose of the
    other four lines does not see, and the fit started from it does not converge."""
    from solver.imagefit.lines import lines_of_polygon

    fwd, _ = lines_of_polygon(vertices)
    d = np.angle(np.exp(1j * (np.asarray(angle, float)[:, None] - fwd[None, :])))
    return bool(np.all(np.min(np.abs(d), axis=1) < np.deg2rad(START_LINE_TOL_DEG)))


def measure_with_optics(img: NDArray, grid: PixelGrid, system: OpticalSystem,
                        quantization_step: float, dark: ArrayLike | None = None,
                        cube: CubeCorner | None = None, ghost: bool = True,
                        apex_max_mm: float = 0.1) -> PolygonMeasurement:
    """The whole-polygon measurement through ``system``, with the first ghost.

    With ``system.defocus`` the model has the tilted face's depth of the initial pose
    (:mod:`solver.imagefit.defocus`; coherent light: :mod:`solver.imagefit.defocus_coherent`,
    the ghost's amplitude then complex).

    The initial lines (:func:`solver.imagefit.start.initial_lines`) give a pose; where the
    forward model's polygon of that pose has another number of edges than the initial
    measurement (a threshold hull cuts the acute corners of a parallelogram into short
    spurious edges), its lines replace the initial ones. The ghost's shift and level
    (:func:`solver.imagefit.ghost.first_ghost`) come from that pose; the fit is repeated once
    when the fitted lines' pose moves the shift by more than :data:`GHOST_SHIFT_TOL_PX`.

    A polygon cut by the image border: the initial measurement's remaining edges give the pose
    (the apex free; of the pose and its mirror, which the lines alone do not tell apart, the
    one whose apex is within ``apex_max_mm``, mm, as the solve reports it: the first ghost
    lies on the other side at the mirror; one whose forward polygon shows those edges,
    :mod:`solver.cut_pose`), and the start holds every line of that pose's whole polygon; the
    fit measures the lines the frame shows (:mod:`solver.imagefit.frame_cut`) and reports
    them with ``frame_edges``, as the geometric measurement does.
    """
    from solver.forward import returned_polygon
    from solver.imagefit.fit import measure_polygon_optics
    from solver.imagefit.ghost import first_ghost
    from solver.imagefit.lines import lines_of_polygon
    from solver.imagefit.start import CutByFrame, initial_lines

    pixels = np.asarray(img, dtype=np.float64)
    if dark is not None:
        pixels = pixels - np.asarray(dark, dtype=np.float64)
    cube = cube or CubeCorner()

    depth = None

    def fit(start, gh=None):
        return measure_polygon_optics(
            pixels, grid, optics_transfer(system), system.cutoff, coherent=system.coherent,
            fill=system.fill_factor, quantization_step=quantization_step, initial=start,
            ghost_shift=None if gh is None else gh.shift,
            ghost_level=0.0 if gh is None else gh.level, defocus=depth)

    try:
        start = initial_lines(pixels, grid, 2.0 * system.cutoff if system.coherent
                              else system.cutoff)
    except CutByFrame as exc:  # the whole polygon of the cut one's pose
        R0, t0 = _cut_start_pose(exc.candidates, cube, grid, apex_max_mm)
        start = (*lines_of_polygon(returned_polygon(R0, cube, t0).vertices), *exc.levels)
        cut = True
    else:
        cut = False
        if cube.hollow:
            # A hollow corner's polygon is centred on the apex at every tilt: the pose and its
            # mirror fit the lines alike (62.9 deg apart on the README's hollow render), so no
            # pose tells the face's depth, and three mirrors in air have no ghost. Fitted
            # without either (with the mirror's depth map the fit did not converge).
            return fit(start)
        pose = _start_pose(np.asarray(start[0], float), np.asarray(start[1], float), cube,
                           apex_max_mm)
        if pose is None:
            return fit(start)
        R0, t0 = pose
        poly = returned_polygon(R0, cube, t0)
        if poly.n_edges != len(start[0]) or not _lines_agree(start[0], poly.vertices):
            start = (*lines_of_polygon(poly.vertices), *start[2:])
    if system.defocus:
        from solver.imagefit.defocus import face_defocus

        order = np.argsort(np.mod(start[0], 2 * np.pi))
        depth = face_defocus(np.asarray(start[0])[order], np.asarray(start[1])[order], R0,
                             cube, system, (*t0, 0.0))
    gh = first_ghost(R0, cube) if ghost and not cube.hollow else None  # no glass face
    m = fit(start, gh)
    if gh is None:
        return m
    from solver.cut_pose import reproduces
    from solver.lines_inversion import features_of

    pose = invert_lines(features_of([m]), cube, None, scale_mm=grid.pixel_mm, partial=cut,
                        apex_max_mm=apex_max_mm)
    if bool(pose.ok[0]) and (not cut or reproduces(pose.R[0], pose.t_xy[0], m.line_angles,
                                                   m.line_offsets, cube, grid)):
        gh2 = first_ghost(pose.R[0], cube)
        moved = np.max(np.abs(gh2.shift - gh.shift)) > GHOST_SHIFT_TOL_PX * grid.pixel_mm
        if moved and getattr(m, "ghost", None) is not None:
            # A cut polygon's fit holds only the lines the frame shows: the refit starts from
            # the whole polygon of the fitted pose.
            again = m if not cut else (
                *lines_of_polygon(returned_polygon(pose.R[0], cube, pose.t_xy[0]).vertices),
                m.bright - m.dark, m.dark, m.noise_dark, m.noise_bright)
            m = fit(again, gh2)
    return m


def _cut_start_pose(candidates: list, cube: CubeCorner, grid: PixelGrid,
                    apex_max_mm: float) -> tuple[NDArray, NDArray]:
    """The start pose ``(R, t_xy)`` of a frame-cut polygon: of its remaining edges' candidate
    lines (:class:`solver.imagefit.start.CutByFrame`), inverted with the apex free and on the
    axis, the pose whose forward polygon reproduces them in the frame with the least
    chi-square (:func:`solver.cut_pose.cut_pose`)."""
    from solver.cut_pose import cut_pose

    best = None
    for ang, off in candidates:
        r = cut_pose(LineFeatures.from_arrays(ang[None], off[None], None, None), cube, grid,
                     (None, (0.0, 0.0)), apex_max_mm, misfit_check=False)
        if r is not None and (best is None or r.chi2[0] < best.chi2[0]):
            best = r
    if best is None:
        raise SolverError("the polygon is cut by the image border and no pose reproduces the "
                          "edges that remain")
    return best.R[0], best.t_xy[0]


def _invert(ang: NDArray, off: NDArray, cube: CubeCorner, t_xy, apex_max_mm: float | None = None):
    """The inversion of rough lines (N, m), default covariances: the apex at ``t_xy`` (mm) or
    free (None; the pose within ``apex_max_mm`` of the axis, not its mirror)."""
    return invert_lines(LineFeatures.from_arrays(ang, off, None, None), cube, t_xy,
                        apex_max_mm=apex_max_mm)
