"""Python batch API: images (files or arrays) or measured line features -> orientation.

Each image gives one record (a dict, the JSON object of ``python -m solver solve``)::

    {"image", "status": "ok" | "error", "error", "method", "phi_deg", "theta_deg",
     "gamma_deg", "rotation", "normal", "sigma_arcsec": {"phi", "theta", "gamma"},
     "residual_px", "edges_used", "note", "apex_mm", "apex_sigma_mm"}

Angles in degrees (``gamma`` canonical in [-60, 60)), ``sigma_arcsec`` the propagated
standard deviations (``null`` for the seed's method), ``residual_px`` the RMS distance in
pixels between the measured lines and the fitted model's. ``note`` is ``null`` or the
message of a non-fatal status of a good solve: tilt consistent with zero (phi undefined), the
mirror-pose ambiguity of a free apex, line residuals beyond their noise, a polygon cut by the
image border. ``apex_mm`` is the apex's world (x, y) (fitted, the default; ``[0, 0]`` given
with ``apex_on_axis``), ``apex_sigma_mm`` its standard deviations (``null`` where given).
Nothing raises for a bad image: it gets ``status: "error"`` and a one-line message.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.forward import returned_polygon_batch
from solver.image_io import read_dark_frame, read_image
from solver.invert import (
    MISFIT,
    STATUS_TEXT,
    InversionResult,
    LineFeatures,
    invert_lines,
)
from solver.invert.features import curvature_inflated
from solver.measure import PolygonMeasurement, measure_polygon
from solver.optical_measurement import (  # noqa: F401  (importable from here as before)
    GHOST_SHIFT_TOL_PX,
    START_LINE_TOL_DEG,
    _lines_agree,
    _start_pose,
    measure_with_optics,
)
from solver.optics import OpticalSystem
from solver.pixel_grid import PixelGrid
from solver.records import (  # the names solver.solve has always had: kept importable here
    BLURRED_EDGE_CHI2,  # noqa: F401
    NOTE_STATUSES,  # noqa: F401
    blur_hint,  # noqa: F401
    clipped_note,  # noqa: F401
    error_record,  # noqa: F401
    failure_text,
    guarded_record,
    inversion_record,
    join_notes,
    negative_hint,
    ok_record,
    status_note,  # noqa: F401
)

METHODS = ("lsq", "paper", "edge-lines")
#: Sources of the edge-line method's three lines: the dark bands of a chamfered corner, or the
#: seed's construction CC', DD', EE' on the polygon.
LINE_SOURCES = ("bands", "polygon")
#: The refusal of a known apex for a hollow corner: with n = 1 the exit point is the entry
#: point reflected about the apex, so the polygon's centroid is the apex at every tilt and
#: gives the known-apex start no tilt (the free-apex start searches the polygon's shape).
HOLLOW_ON_AXIS = ("--apex-on-axis cannot solve a hollow corner: its returned polygon is centred "
                  "on the apex at every tilt, so a known apex gives no start for the tilt; drop "
                  "--apex-on-axis (the free-apex fit solves it)")


@dataclass(frozen=True)
class SolveOptions:
    """How to solve images.

    Attributes
    ----------
    pixel_mm : float
        Pixel pitch in object space, mm.
    center_x, center_y : float
        World point at the image centre, mm.
    cube : CubeCorner
    method : str
        ``"lsq"`` (weighted least squares over all edges, default), ``"paper"`` (the seed's
        double bisection on the measured hexagon) or ``"edge-lines"`` (the seed's lines CC',
        DD', EE' of the hexagon and the edge-line solver, :mod:`solver.edge_lines.polygon`).
    free_translation : bool
        Fit the apex position too (default: real corners are never exactly on the axis);
        False: the apex is on the optical axis (t = 0, ``--apex-on-axis``). With a free apex
        the tilt sign is told by ``apex_max_mm`` (:mod:`solver.invert`).
    apex_max_mm : float
        With a free apex, the largest apex offset expected, mm: the mirror pose is excluded
        where its apex would lie beyond it (status ok, no note), else the note says the tilt
        sign is ambiguous.
    optics : solver.optics.OpticalSystem or None
        The imaging optics of the camera: the polygon is then measured by the whole-polygon
        fit through the system's transfer function (:mod:`solver.imagefit`), with the tilted
        face's defocus where ``optics.defocus`` (docs/optics.md); for ``paper`` and
        ``edge-lines`` a chamfered corner's dark bands are fitted first and their light put
        back (:mod:`solver.edge_lines.band_light`; ``lsq`` fits its outline,
        :func:`outline_path`). None: the geometric edge model (box pixels, optionally
        ``blur_sigma_px``).
    blur_sigma_px : float
        Gaussian blur of the optics in the edge model, pixels.
    dark_frame : str or None
        Path of a dark frame to subtract.
    lines : {"bands", "polygon"} or None
        Lines of ``edge-lines``: the fitted dark bands (:mod:`solver.edge_lines.bands`) or the
        polygon's construction; None: bands when ``cube.chamfer_mm > 0``, else polygon. With
        a chamfer every method finds the bands first and leaves them out of the polygon's
        edge fits (box-pixel model only).
    sector_levels : bool
        Edge model with one bright level per sector (:mod:`solver.measure.sectors`), for
        sector levels that differ (analyzers, TIR loss); geometric edge model only.
    spectrum_nodes : tuple (indices, weights) or None
        With ``sector_levels``: the glass index at each wavelength node of a broad source and
        the nodes' weights (a label's ``spectrum.n_at_nodes`` and ``spectrum.weights``); each
        edge's profile is then the weighted mean of its steps at those indices.
    """

    pixel_mm: float
    center_x: float = 0.0
    center_y: float = 0.0
    cube: CubeCorner = CubeCorner()
    method: str = "lsq"
    free_translation: bool = True
    blur_sigma_px: float = 0.0
    dark_frame: str | None = None
    optics: OpticalSystem | None = None
    apex_max_mm: float = 0.1
    lines: str | None = None

    @property
    def band_lines(self) -> bool:
        """Whether ``edge-lines`` takes its lines from the dark bands."""
        return self.lines == "bands" or (self.lines is None and self.cube.chamfer_mm > 0)
    sector_levels: bool = False
    spectrum_nodes: tuple | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.pixel_mm) and self.pixel_mm > 0):
            raise SolverError(f"pixel size must be a positive length in mm, got {self.pixel_mm}")
        if not (np.isfinite(self.center_x) and np.isfinite(self.center_y)):
            raise SolverError("image centre must be finite")
        if self.method not in METHODS:
            raise SolverError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.lines is not None and self.lines not in LINE_SOURCES:
            raise SolverError(f"lines must be one of {', '.join(LINE_SOURCES)}, got "
                              f"{self.lines!r}")
        if not (np.isfinite(self.blur_sigma_px) and 0 <= self.blur_sigma_px <= 10):
            raise SolverError(f"blur must be in [0, 10] pixels, got {self.blur_sigma_px}")
        if self.cube.hollow and not self.free_translation:
            raise SolverError(HOLLOW_ON_AXIS)
        if not (np.isfinite(self.apex_max_mm) and self.apex_max_mm >= 0):
            raise SolverError(f"apex offset bound must be a length >= 0 mm, got "
                              f"{self.apex_max_mm}")
        if self.spectrum_nodes is not None and not self.sector_levels:
            raise SolverError("spectrum nodes need the sector-level edge model (sector_levels)")
        if self.sector_levels and self.optics is not None:
            raise SolverError("sector levels work with the geometric edge model only, not with "
                              "the optics' whole-polygon fit")


def invert_measurements(measurements: list[PolygonMeasurement],
                        options: SolveOptions) -> InversionResult:
    """The lsq inversion of measured polygons under ``options`` (one vectorised call)."""
    from solver.forward_dihedral_region import supported

    t = None if options.free_translation else (0.0, 0.0)
    partial = any(m.frame_edges for m in measurements)
    feats = features_of(measurements)
    known = supported(options.cube)  # known dihedral errors: corrected, then the check
    r = invert_lines(feats, options.cube, t, scale_mm=options.pixel_mm, partial=partial,
                     apex_max_mm=options.apex_max_mm, misfit_check=not known)
    if known:
        r, feats = _dihedral_corrected(r, feats, options, t, partial)
    if partial:
        _check_cut_rows(r, feats, measurements, options, t)
    return r


def _dihedral_corrected(r: InversionResult, feats: LineFeatures, options: SolveOptions, t,
                        partial: bool) -> tuple[InversionResult, LineFeatures]:
    """The inversion of the lines with the known dihedral errors' shift at the first solution
    removed (:func:`solver.dihedral_lines.corrected_lines`; docs/solver.md, "Dihedral-angle
    errors on rendered images"), and those lines. Rows the first inversion did not solve keep
    their lines."""
    from solver.dihedral_lines import corrected_lines

    ang, off = feats.angle.copy(), feats.offset.copy()
    for k in np.flatnonzero(r.ok):
        ang[k], off[k] = corrected_lines(ang[k], off[k], r.R[k], options.cube, r.t_xy[k])
    fixed = LineFeatures(ang, off, feats.cov, feats.valid)
    return invert_lines(fixed, options.cube, t, scale_mm=options.pixel_mm, partial=partial,
                        apex_max_mm=options.apex_max_mm), fixed


def _check_cut_rows(r: InversionResult, feats: LineFeatures,
                    measurements: list[PolygonMeasurement], options: SolveOptions, t) -> None:
    """Each cut polygon's pose must reproduce its edges in the frame
    (:func:`solver.cut_pose.reproduces`): otherwise it is solved again from a grid of starts
    (:func:`solver.cut_pose.cut_pose`), or fails as :data:`NO_APERTURE` (no pose returns
    light with these edges) where none does. In place."""
    from solver.cut_pose import cut_pose, reproduces
    from solver.invert.result import NO_APERTURE, RESULT_FIELDS

    for k, m in enumerate(measurements):
        if not (m.frame_edges and m.frame is not None and bool(r.ok[k])):
            continue
        if reproduces(r.R[k], r.t_xy[k], m.line_angles, m.line_offsets, options.cube,
                      m.frame):
            continue
        again = cut_pose(feats.rows([k]), options.cube, m.frame, (t,), options.apex_max_mm)
        if again is None:
            r.status[k] = NO_APERTURE
            continue
        for f in RESULT_FIELDS:
            getattr(r, f)[k] = getattr(again, f)[0]


def features_of(measurements: list[PolygonMeasurement]) -> LineFeatures:
    """Stack measured polygons into :class:`LineFeatures` (rows padded to 6 lines), their
    covariances with the second-order offset of a poorly oriented line
    (:func:`solver.invert.features.curvature_inflated`).

    The lines an optical fit marks unresolved (``resolved`` False: a short pair fitted as
    cuts of the corners, :mod:`solver.imagefit.cuts`) are left out: their linearised
    covariance does not describe their error, and they hold under 1 % of the pose's
    information (docs/imagefit.md).
    """
    N = len(measurements)
    ang = np.full((N, 6), np.nan)
    off = np.full((N, 6), np.nan)
    cov = np.tile(np.eye(2), (N, 6, 1, 1))
    valid = np.zeros((N, 6), bool)
    for i, m in enumerate(measurements):
        k = m.n_edges
        ang[i, :k], off[i, :k], cov[i, :k] = m.line_angles, m.line_offsets, m.line_covs
        resolved = getattr(m, "resolved", None)
        valid[i, :k] = True if resolved is None else resolved
    return LineFeatures.from_arrays(ang, off, curvature_inflated(off, cov), valid)


def solve_features(
    angle: ArrayLike,
    offset: ArrayLike,
    cov: ArrayLike | None = None,
    cube: CubeCorner | None = None,
    t_xy: ArrayLike | None = (0.0, 0.0),
    valid: ArrayLike | None = None,
    **kwargs,
) -> InversionResult:
    """Arrays of measured lines -> orientations (vectorised; see :func:`invert_lines`).

    Parameters
    ----------
    angle, offset : array_like, shape (N, m)
        Normal azimuths (radians) and offsets (mm) of the measured lines, m <= 6 (NaN pads).
    cov : array_like, shape (N, m, 2, 2), optional
        Their covariances (default independent, 1e-5 rad and 1e-4 mm).
    cube : CubeCorner, optional
    t_xy : array_like or None
        Apex position (mm) or None to fit it.
    """
    feats = LineFeatures.from_arrays(angle, offset, cov, valid)
    return invert_lines(feats, cube, t_xy, **kwargs)


def _paper(m: PolygonMeasurement, cube: CubeCorner):
    from solver.seed_method import solve_paper

    if m.frame_edges:
        raise SolverError("the seed's method needs the whole hexagon; this polygon is cut by "
                          "the image border (use --method lsq)")
    if m.n_edges != 6:
        raise SolverError("the seed's method needs a hexagon; this polygon is a parallelogram "
                          "(use --method lsq)")
    sol = solve_paper(m.line_angles[None], m.line_distances[None], cube, m.centroid[None])
    if not bool(sol.ok[0]):
        raise SolverError("the seed's double bisection found no solution in its bracket")
    phi, theta, gamma = float(sol.phi[0]), float(sol.theta[0]), float(sol.gamma[0])
    R = rotation_matrix(phi, theta, gamma)
    return phi, theta, gamma, R


def _line_residuals(m: PolygonMeasurement, R: NDArray, cube: CubeCorner
                    ) -> NDArray[np.float64] | None:
    """``(k, 2)``: angle (rad) and offset (mm) of each measured line less the nearest model
    line's at ``R`` (None where the pose has no polygon)."""
    border = cube if cube.entrance_chamfer_mm > 0 else None  # the slabs narrowed by it
    b = returned_polygon_batch(R, cube.l, cube.n, cube=border)
    if not b.valid[0]:
        return None
    d = np.angle(np.exp(1j * (m.line_angles[:, None] - b.line_angle[0][None])))
    j = np.argmin(np.abs(d), axis=1)
    return np.stack([d[np.arange(len(j)), j], m.line_offsets - b.line_offset[0][j]], -1)


def check_line_fit(m: PolygonMeasurement, R: NDArray, cube: CubeCorner, pixel_mm: float,
                   pose_cov: NDArray | None = None) -> float:
    """The RMS line residual (px) of a pose from ``paper`` or the polygon's edge lines, which
    are not least-squares fits of the lines; raises the misfit of the lsq inversion's test
    (:data:`solver.invert.result.MISFIT_CHI2` per degree of freedom of the lines'
    ``(angle, offset)`` residuals against their covariances, ``2 k - 3`` of them, and an RMS
    offset residual above :data:`solver.invert.result.MISFIT_MIN_MM_FRACTION` of a pixel):
    a pose whose model polygon is not the measured one is not an answer.

    ``pose_cov`` (radians^2, 3 x 3, the world rotation vector of ``exp([w]x) R``) is the
    method's own error covariance, when it is far above the lines' (the edge lines' near a
    fold of the lines-to-pose map: 2171 arcsec RMS at bench_edge_lines_rendered's pose 19,
    against 0.19 for all the pixels): the residuals' covariance is then the lines' plus
    ``F pose_cov F^T`` (``F`` the model lines' derivative along the rotation vector), so the
    method's own noise is not read as a misfit, while a wrong root (tens of degrees off) still
    is. Without it the residuals' covariance is the lines' alone.
    """
    from solver.invert.result import MISFIT_CHI2, MISFIT_MIN_MM_FRACTION

    r = _line_residuals(m, R, cube)
    if r is None:
        raise SolverError(STATUS_TEXT[MISFIT])
    # The lines and covariances the lsq inversion takes (features_of): unresolved short
    # pairs left out, poorly oriented lines' covariances with their curvature term.
    feats = features_of([m])
    keep = feats.valid[0, :len(r)]
    covs = feats.cov[0, :len(r)][keep]
    if not np.any(keep):
        raise SolverError(STATUS_TEXT[MISFIT])
    C = np.zeros((2 * len(covs), 2 * len(covs)))
    for i, cov in enumerate(covs):
        C[2 * i:2 * i + 2, 2 * i:2 * i + 2] = cov
    if pose_cov is not None:
        from scipy.spatial.transform import Rotation

        h = 1e-6  # radians: central differences of the residuals along the rotation vector
        side = [[_line_residuals(m, Rotation.from_rotvec(sg * h * e).as_matrix() @ R, cube)
                 for sg in (1.0, -1.0)] for e in np.eye(3)]
        if all(r_ is not None for pair in side for r_ in pair):
            F = np.stack([(p[0] - p[1])[keep].ravel() / (2 * h) for p in side], -1)
            # Symmetric, its rounding's negative eigenvalues clipped.
            e, V = np.linalg.eigh(0.5 * (pose_cov + np.transpose(pose_cov)))
            C = C + F @ (V * np.maximum(e, 0.0)) @ V.T @ F.T
    r = r[keep]
    rms_px = float(np.sqrt(np.mean(r[:, 1] ** 2))) / pixel_mm
    try:
        chi2 = float(r.ravel() @ np.linalg.solve(C, r.ravel()))
    except np.linalg.LinAlgError:
        chi2 = np.inf
    dof = max(2 * len(r) - 3, 1)
    if chi2 / dof > MISFIT_CHI2 and rms_px > MISFIT_MIN_MM_FRACTION:
        raise SolverError(STATUS_TEXT[MISFIT])
    return rms_px


def image_grid(image: ArrayLike, options: SolveOptions, quantization_step: float | None
               ) -> tuple[NDArray, PixelGrid, float]:
    """An image as a 2-D array, its pixel grid and its quantisation step (DN).

    ``quantization_step`` None means 1 DN for integer images, 0 for float images.

    Raises
    ------
    SolverError
        When the image is not a non-empty 2-D array.
    """
    img = np.asarray(image)
    if img.ndim != 2 or img.size == 0:
        raise SolverError(f"image must be a non-empty 2-D array, got shape {img.shape}")
    if quantization_step is None:
        quantization_step = 1.0 if np.issubdtype(img.dtype, np.integer) else 0.0
    grid = PixelGrid(img.shape[1], img.shape[0], options.pixel_mm, options.center_x,
                     options.center_y)
    return img, grid, quantization_step


def measure_array(image: ArrayLike, options: SolveOptions,
                  quantization_step: float | None = None,
                  dark: ArrayLike | None = None) -> PolygonMeasurement:
    """Measure the polygon of one image given as an array (H, W).

    Raises
    ------
    SolverError
        When the image cannot be measured.
    """
    img, grid, quantization_step = image_grid(image, options, quantization_step)
    if options.optics is not None:
        if options.cube.chamfer_mm > 0:  # the dark bands' light put back through the optics
            from solver.edge_lines.band_light import measure_chamfered_with_optics

            pixels = np.asarray(img, dtype=np.float64)
            if dark is not None:
                pixels = pixels - np.asarray(dark, dtype=np.float64)
            return measure_chamfered_with_optics(
                pixels, grid, options.optics, quantization_step, options.cube,
                None if options.free_translation else (0.0, 0.0), options.apex_max_mm)
        return measure_with_optics(img, grid, options.optics, quantization_step, dark,
                                   options.cube, apex_max_mm=options.apex_max_mm)
    if options.sector_levels:
        from solver.measure.sectors import measure_polygon_sectors

        t = None if options.free_translation else (0.0, 0.0)
        return measure_polygon_sectors(img, grid, options.cube, dark, options.blur_sigma_px,
                                       quantization_step, t, spectrum=options.spectrum_nodes)
    if options.cube.chamfer_mm > 0:  # the dark bands cut the region: found, left out
        from solver.edge_lines.band_solve import measure_bands_array

        bands = measure_bands_array(img, options, quantization_step, dark)
        # Filled only a pixel inside the hull: the hull's raster reaches a pixel past the lit
        # region, which bent the outline where a band meets a short edge (4.5 deg on a
        # rendered l = 3 mm corner at 0.03 mm, past the 4-degree merge of nearly collinear
        # edges: 7 edges found).
        m = measure_polygon(img, grid, dark, options.blur_sigma_px, quantization_step,
                            fill=bands.exclusion_mask(inset_px=1),
                            exclude=bands.exclusion_mask())
        return replace(m, bands=bands)
    return measure_polygon(img, grid, dark, options.blur_sigma_px, quantization_step)


def outline_path(options: SolveOptions) -> bool:
    """Whether ``lsq`` fits the outline's pixels (:mod:`solver.outline`): round and hex cuts,
    whose outline is not the ideal corner's hexagon (a round cut's is two elliptical arcs),
    and a chamfered corner through incoherent optics (the outline's optics model has the
    bands and their ghost's in the region; ``paper`` and ``edge-lines`` take the polygon of
    :mod:`solver.edge_lines.band_light`, the bands' light put back)."""
    if options.method != "lsq":
        return False
    if options.cube.cut in ("round", "hex"):
        return True
    system = options.optics
    return options.cube.chamfer_mm > 0 and system is not None and not system.coherent


def solve_array(image: ArrayLike, options: SolveOptions, name: str = "<array>",
                quantization_step: float | None = None,
                dark: ArrayLike | None = None) -> dict:
    """Solve one image given as an array (H, W); returns its record (never raises)."""
    return guarded_record(lambda: _solve_pixels(image, options, name, quantization_step, dark),
                          name, options.method)


def _solve_pixels(image: ArrayLike, options: SolveOptions, name: str,
                  quantization_step: float | None, dark: ArrayLike | None) -> dict:
    """The ``"ok"`` record of one image by the path ``options`` choose: the outline fit (round
    and hex cuts), the dark bands (edge lines from bands), else the polygon's measurement and
    its inversion (raises SolverError)."""
    if outline_path(options):
        from solver.outline.solve import solve_outline_record

        if options.cube.cut in ("round", "hex"):
            return solve_outline_record(image, options, name, quantization_step, dark)
        # A chamfered triangle through the optics: the outline fit (the exact region, the
        # ghost's bands) where it starts; where its start leaves the frame (4 of 10 renders
        # of benchmarks/bench_edge_lines_rendered.py --optics diffraction --l 4), the polygon
        # with the bands' light put back (solver.edge_lines.band_light), which solved them.
        try:
            return solve_outline_record(image, options, name, quantization_step, dark)
        except SolverError as exc:
            rec = solve_measurement(measure_array(image, options, quantization_step, dark),
                                    options, name)
            rec["note"] = join_notes(f"the outline fit did not start ({exc}): solved from "
                                     "the polygon with the dark bands' light put back",
                                     rec["note"])
            return rec
    if options.method == "edge-lines" and options.band_lines:
        from solver.edge_lines.band_solve import solve_bands_record

        return solve_bands_record(image, options, name, quantization_step, dark)
    return solve_measurement(measure_array(image, options, quantization_step, dark), options,
                             name)


def solve_measurement(m: PolygonMeasurement, options: SolveOptions, name: str) -> dict:
    """Invert one measurement to its ``"ok"`` record.

    Raises
    ------
    SolverError
        When the lines do not give a pose.
    """
    cube = options.cube
    if options.method in ("paper", "edge-lines"):
        # The seed's methods need six edges: those the dark bands hid are completed.
        from solver.edge_lines.hidden_edges import complete_measurement
        from solver.edge_lines.polygon import (
            polygon_pose_covariance,
            solve_measurement_edge_lines,
        )

        m6, note = complete_measurement(m, cube, options.pixel_mm)
        solver = _paper if options.method == "paper" else solve_measurement_edge_lines
        phi, theta, gamma, R = solver(m6, cube)
        # The edge lines' own error (the construction's) beside the lines' noise.
        pose_cov = (polygon_pose_covariance(m6, R, cube) if options.method == "edge-lines"
                    else None)
        res = check_line_fit(m, R, cube, options.pixel_mm, pose_cov)  # the measured edges only
        return ok_record(name, options.method, phi, theta, gamma, R, None, res, m.n_edges,
                          note)
    r = invert_measurements([m], options)
    if not bool(r.ok[0]):
        raise SolverError(failure_text(int(r.status[0]), m, options))
    return inversion_record(name, r, 0, m, options)


def _read_file(name: str, options: SolveOptions):
    """The image of ``name`` and the dark frame of ``options`` (None without one)."""
    img = read_image(name)
    dark = None
    if options.dark_frame is not None:
        dark = read_dark_frame(options.dark_frame, img.pixels.shape)
    return img, dark


def solve_file(path: str | os.PathLike, options: SolveOptions) -> dict:
    """Solve one image file; returns its record (never raises)."""
    name = os.fspath(path)

    def work() -> dict:
        img, dark = _read_file(name, options)
        try:
            return _solve_pixels(img.pixels, options, name, img.quantization_step, dark)
        except SolverError as exc:
            raise negative_hint(exc, img.pixels) from None

    return guarded_record(work, name, options.method)


def solve_files(paths: Iterable[str | os.PathLike], options: SolveOptions) -> list[dict]:
    """Solve many image files (one record each, in order).

    The measurement runs per image (:func:`measure_array`, the same as :func:`solve_file`'s);
    all lsq inversions of the batch run in one vectorised call when many images are given.
    """
    paths = list(paths)
    if options.method != "lsq" or len(paths) < 8 or outline_path(options):
        return [solve_file(p, options) for p in paths]
    records: list[dict | None] = [None] * len(paths)
    meas: list[tuple[int, PolygonMeasurement]] = []
    for i, p in enumerate(paths):
        name = os.fspath(p)

        def measure(name: str = name) -> dict:
            img, dark = _read_file(name, options)
            try:
                m = measure_array(img.pixels, options, img.quantization_step, dark)
            except SolverError as exc:
                raise negative_hint(exc, img.pixels) from None
            return {"measurement": m}

        rec = guarded_record(measure, name, options.method)
        if "measurement" in rec:
            meas.append((i, rec["measurement"]))
        else:
            records[i] = rec
    if meas:
        r = invert_measurements([m for _, m in meas], options)
        for k, (i, m) in enumerate(meas):
            records[i] = inversion_record(os.fspath(paths[i]), r, k, m, options)
    return [rec for rec in records if rec is not None]
