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

from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.image_io import read_dark_frame, read_image
from solver.line_check import _line_residuals, _paper, check_line_fit  # noqa: F401
from solver.lines_inversion import (  # noqa: F401  (importable from here as before)
    _check_cut_rows,
    _dihedral_corrected,
    features_of,
    invert_measurements,
    solve_features,
)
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
