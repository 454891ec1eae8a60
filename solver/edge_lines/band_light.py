"""A chamfered corner through diffraction optics: the light its dark bands take, put back.

The optical fit of the polygon (:mod:`solver.imagefit`) models a uniform convex polygon (and
its first ghost) through the optics. A chamfered corner's region is that polygon less three
dark bands (:mod:`solver.edge_lines.bands`), and through the optics each band's darkness
spreads past its edges with the pupil's long tails (the incoherent line spread falls only as
``1/x^2``): where a band meets the polygon's outline, at a vertex, it bends the edges' light.

Rather than leave those pixels out (the tails reach every pixel near a vertex), the bands are
measured first (:func:`solver.edge_lines.bands.measure_bands` with the system's pixel edge
spread), and the light they take is computed through the same optics and added back:

    restored = pixels + c * A[ 1_(P & (B1 | B2 | B3)) ],

``A`` the optics' noise-free pixel image of a region (:class:`solver.imagefit.model.OpticalModel`,
incoherent light, with the tilted face's defocus), ``P`` the polygon, ``B_k`` the fitted
strips, ``c`` the bands' fitted depth (image units; ``c = a`` for absorbing chamfers) and the
union by inclusion-exclusion (:func:`solver.edge_lines.band_image.strip_pieces`). The polygon
is first the bands' region hull, then the fitted polygon (with the defocus of the first
fit's pose; after the bands' bias is taken off, up to :data:`MAX_RESTORE_PASSES` passes,
:func:`chamfered_optics`). What is left: the bands' model error (strips, not the exact band
ends within ~``chamfer_mm`` of the outline; docs/cube_corners.md) times the optics' spread;
the first ghost's own bands, left dark (the ghost is ~0.2 % of the level at n = 1.51,
:func:`solver.imagefit.ghost.first_ghost`, against a pixel's shot noise of ~2 %); and the
restored band pixels' noise, which is the dark level's, not the bright level's the fit
assumes there (a weighting, not a bias).

Coherent light is refused: fields add, so darkness cannot be added back as intensity.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import strip_pieces
from solver.edge_lines.bands import BandMeasurement, lines_centroid, measure_bands
from solver.errors import SolverError
from solver.imagefit.polygon_ft import signed_area
from solver.measure.measurement import PolygonMeasurement
from solver.optics.system import OpticalSystem
from solver.pixel_grid import PixelGrid

#: The polygon's vertices (pixels) may move this much in the last pass of putting the bands'
#: light back (docs of :func:`chamfered_optics`): 5e-5 px moves the pose by ~0.02 arcsec at
#: l = 2 mm, well below its noise.
RESTORE_TOL_PX = 5e-5
#: Most passes of putting the light back on the fitted polygon.
MAX_RESTORE_PASSES = 4
#: Pixels past the region's bounding box on which the bands' light is put back: the line
#: spread's tail of a 0.2 mm band is below 1e-4 of the level there at the default optics.
RESTORE_MARGIN_PX = 48


def measure_bands_optics(pixels: NDArray[np.float64], grid: PixelGrid, system: OpticalSystem,
                         quantization_step: float = 0.0) -> BandMeasurement:
    """The three dark bands fitted with the system's pixel-integrated edge spread (in focus)
    as the strip's edges, the fitted pixels' margins widened by its Gaussian-equivalent
    blur."""
    if system.coherent:
        raise SolverError("chamfered corners through coherent optics are not modelled (a "
                          "band's field interferes with the polygon's); image with incoherent "
                          "light or ideal optics")
    from solver.optics import EdgeSpread

    return measure_bands(pixels, grid, blur_sigma_px=system.gaussian_sigma_mm / grid.pixel_mm,
                         esf=EdgeSpread(system), quantization_step=quantization_step)


def _ccw(vertices: ArrayLike) -> NDArray[np.float64]:
    v = np.asarray(vertices, float)
    return v if signed_area(v) > 0 else v[::-1]


def _mean_depth(bands: BandMeasurement) -> float:
    """The bands' mean fitted depth, image units (``a`` for absorbing chamfers)."""
    return float(np.mean([bf.contrast for bf in bands.bands]))


def band_light(bands: BandMeasurement, polygon: ArrayLike, grid: PixelGrid,
               system: OpticalSystem, region: tuple[int, int, int, int],
               defocus=None) -> NDArray[np.float64]:
    """The image (region's shape) of the light the bands take from ``polygon``, per unit of
    the bands' depth: ``A[1_(P & union of bands)]``.

    Parameters
    ----------
    bands : BandMeasurement
    polygon : array_like, shape (k, 2)
        The returned polygon, world mm (either orientation).
    grid : PixelGrid
    system : OpticalSystem
        Incoherent.
    region : (u0, v0, width, height)
        Pixels modelled.
    defocus : solver.imagefit.defocus.FaceDefocus, optional
        The tilted face's depth; in focus when None.
    """
    from solver.imagefit.lines import lines_of_polygon
    from solver.imagefit.model import OpticalModel
    from solver.optics import optics_transfer

    poly = _ccw(polygon)
    model = OpticalModel(grid, region, optics_transfer(system), system.cutoff,
                         fill=system.fill_factor, defocus=defocus)
    strips = [(bf.normal, bf.offset, bf.half_width) for bf in bands.bands]
    out = np.zeros((region[3], region[2]))
    for sign, piece in strip_pieces(poly, strips):
        out -= sign * model.unit_image(*lines_of_polygon(_ccw(piece)))
    return out


def _region_of(polygon: NDArray[np.float64], grid: PixelGrid) -> tuple[int, int, int, int]:
    uv = grid.world_to_pixel(polygon)
    u0 = max(int(np.floor(uv[:, 0].min())) - RESTORE_MARGIN_PX, 0)
    v0 = max(int(np.floor(uv[:, 1].min())) - RESTORE_MARGIN_PX, 0)
    u1 = min(int(np.ceil(uv[:, 0].max())) + RESTORE_MARGIN_PX, grid.width)
    v1 = min(int(np.ceil(uv[:, 1].max())) + RESTORE_MARGIN_PX, grid.height)
    return u0, v0, u1 - u0, v1 - v0


def restored(pixels: NDArray[np.float64], bands: BandMeasurement, polygon: ArrayLike,
             grid: PixelGrid, system: OpticalSystem, defocus=None) -> NDArray[np.float64]:
    """``pixels`` with the bands' light (:func:`band_light`, times their mean fitted depth)
    added back on the polygon's bounding box plus :data:`RESTORE_MARGIN_PX`."""
    poly = _ccw(polygon)
    region = _region_of(poly, grid)
    u0, v0, w, h = region
    depth = _mean_depth(bands)
    out = np.array(pixels, dtype=np.float64, copy=True)
    out[v0:v0 + h, u0:u0 + w] += depth * band_light(bands, poly, grid, system, region,
                                                    defocus)
    return out


def _less_bias(bands: BandMeasurement, seen: BandMeasurement) -> BandMeasurement:
    """``bands`` less the bias ``seen - bands`` (the bands measured on the model image of
    ``bands``): angle, offset and half-width; covariances and levels kept."""
    out = []
    for b in bands.bands:
        # The band of the model image nearest in angle (mod pi: a band near 0 may be seen
        # near pi, its offset then of the other sign).
        d = [float(np.angle(np.exp(2j * (s.angle - b.angle)))) / 2.0 for s in seen.bands]
        j = int(np.argmin(np.abs(d)))
        s, d_ang = seen.bands[j], d[j]
        if abs(d_ang) > np.deg2rad(3.0):
            raise SolverError("the dark bands of the model image do not match the measured "
                              "ones")
        s_off = s.offset if abs(np.angle(np.exp(1j * (s.angle - b.angle)))) < 0.5 * np.pi \
            else -s.offset
        angle, offset = b.angle - d_ang, b.offset - (s_off - b.offset)
        if not 0.0 <= angle < np.pi:  # back into [0, pi), the line's offset flipping with it
            angle, offset = float(np.mod(angle, np.pi)), -offset
        out.append(replace(b, angle=angle, offset=offset,
                           half_width=b.half_width - (s.half_width - b.half_width)))
    out.sort(key=lambda bf: bf.angle)
    return replace(bands, bands=out, centroid=lines_centroid(out))


def _flag_unresolved(m: PolygonMeasurement, system: OpticalSystem, pixel_mm: float,
                     model: NDArray[np.float64] | None = None) -> PolygonMeasurement:
    """``m`` with a short opposite pair of its fitted hexagon marked unresolved (``resolved``
    False: left out of the inversion, completed from the bands for the seed's methods) when
    the optical fit kept it as free lines.

    The fit decides from its start polygon (:func:`solver.imagefit.cuts.unresolved_pair`,
    :data:`solver.imagefit.cuts.UNRESOLVED_FACTOR` times ``max(lambda / NA, p)``); a start
    from a threshold hull that cuts the corners makes a short pair look longer than it is,
    and the pair is then fitted as free lines, whose linearised covariance misdescribes them:
    at bench_edge_lines_rendered --optics diffraction pose 6 (6.2-px edges, threshold 7.3 px)
    the pair came out 16 deg off and 8.0 px long at 0.42 px standard error, a misfit of every
    method. The same criterion is applied here to the converged polygon and to ``model``
    (the vertices of the current pose's polygon, mm, when known): the pair of ``m`` nearest
    in normal angle to the model's short pair.
    """
    from solver.imagefit.cuts import UNRESOLVED_FACTOR, unresolved_pair
    from solver.imagefit.lines import lines_of_polygon

    resolved = getattr(m, "resolved", None)
    if resolved is None or not all(resolved) or m.n_edges != 6:
        return m
    limit = UNRESOLVED_FACTOR * max(2.0 / system.cutoff, pixel_mm)
    pair = unresolved_pair(np.asarray(m.vertices, float), limit)
    if pair is None and model is not None and len(model) == 6:
        k = unresolved_pair(_ccw(model), limit)
        if k is not None:
            a = lines_of_polygon(_ccw(model))[0][k]
            d = np.abs(np.angle(np.exp(1j * (m.line_angles - a))))
            pair = int(np.argmin(d)) % 3
    if pair is None:
        return m
    return replace(m, resolved=tuple(i not in (pair, pair + 3) for i in range(6)))


def chamfered_optics(pixels: NDArray[np.float64], grid: PixelGrid, system: OpticalSystem,
                     quantization_step: float, cube: CubeCorner,
                     t_xy: tuple[float, float] | None = None, apex_max_mm: float = 0.1
                     ) -> tuple[BandMeasurement, PolygonMeasurement]:
    """The dark bands and the polygon of a chamfered corner's image through ``system``.

    1. Bands (:func:`measure_bands_optics`); their light put back on their region's hull;
       the optical fit of the whole polygon (:func:`solver.solve.measure_with_optics`).
    2. The bands' bias: the strip model of a band ignores the polygon's edges, whose light
       falls off as ``1/x`` into the region (about 1 arcsec of band angle at l = 2 mm). The
       model image of what was measured (the polygon with its ghost, less the bands, through
       the optics with the pose's defocus) is measured the same way, and the difference
       from its input taken off the bands (first order in the bias). The pose is the first
       fit's, with the apex free (``t_xy`` None, the mirror pose told by ``apex_max_mm`` as
       in :mod:`solver.invert`) or at ``t_xy``; where the first fit's lines give no pose
       (the hull cut the tip of an acute corner a band crosses), the pose of four of them
       (``solver.solve._start_pose``), and its own polygon stands for the fitted one.
    3. Their light put back again, on the fitted polygon, with the defocus; the polygon fitted
       again, until its vertices move less than :data:`RESTORE_TOL_PX` (the band ends are
       the polygon's edges: a vertex off by ``d`` puts back light off by ``d`` times a band's
       width there, and the next fit takes about a sixth of the error back).

    Each fit's short pair under the optics' resolution (in the fitted polygon or the pose's)
    is marked unresolved (:func:`_flag_unresolved`).

    Raises
    ------
    SolverError
        Coherent light; the bands or the polygon cannot be measured; neither the first
        fit's lines nor four of them give a pose.
    """
    from solver.forward import returned_polygon
    from solver.imagefit.ghost import first_ghost
    from solver.imagefit.lines import lines_of_polygon
    from solver.imagefit.model import OpticalModel
    from solver.invert import STATUS_TEXT, invert_lines
    from solver.optics import optics_transfer
    from solver.solve import _start_pose, features_of, measure_with_optics

    def fit(img: NDArray[np.float64], model=None) -> PolygonMeasurement:
        return _flag_unresolved(measure_with_optics(img, grid, system, quantization_step, None,
                                                    cube, apex_max_mm=apex_max_mm),
                                system, grid.pixel_mm, model)

    bands = measure_bands_optics(pixels, grid, system, quantization_step)
    hull = grid.pixel_to_world(bands.hull_uv)
    m = fit(restored(pixels, bands, hull, grid, system))
    pose = invert_lines(features_of([m]), cube, t_xy, scale_mm=grid.pixel_mm,
                        apex_max_mm=apex_max_mm if t_xy is None else None)
    if bool(pose.ok[0]):
        R, t = pose.R[0], pose.t_xy[0]
        poly = _ccw(m.vertices)
    else:
        # The hull cuts the tip of an acute corner that a band crosses (its light is not put
        # back there), and a short pair of edges at that corner is fitted off: 20 deg at
        # bench_edge_lines_rendered --optics diffraction pose 6, (294.1, 28.5, 34.9) deg,
        # whose 6.2-px short edges a band crosses, a misfit. The pose of four of the lines
        # (an opposite pair left out, solver.solve._start_pose) starts the passes below on
        # its own polygon instead.
        start = _start_pose(m.line_angles, m.line_offsets, cube, apex_max_mm, t_xy)
        if start is None:
            raise SolverError("the chamfered corner's polygon, with the dark bands' light put "
                              "back, gives no pose: " + STATUS_TEXT[int(pose.status[0])])
        R, t = start
        poly = _ccw(returned_polygon(R, cube, t).vertices)
    defocus = None
    if system.defocus:
        from solver.imagefit.defocus import face_defocus

        defocus = face_defocus(*lines_of_polygon(poly), R, cube, system, (*t, 0.0))
    try:  # the pose's own polygon: tells a short pair that the fit lengthened
        model_vertices = returned_polygon(R, cube, t).vertices
    except SolverError:
        model_vertices = None
    gh = first_ghost(R, cube)
    whole = (0, 0, grid.width, grid.height)
    polygon_image = OpticalModel(grid, whole, optics_transfer(system), system.cutoff,
                                 fill=system.fill_factor, ghost_shift=gh.shift,
                                 defocus=defocus).unit_image(*lines_of_polygon(poly),
                                                             ghost=gh.level)
    depth = _mean_depth(bands)
    model = (m.dark + (m.bright - m.dark) * polygon_image  # bright: the lit level, absolute
             - depth * band_light(bands, poly, grid, system, whole, defocus))
    bands = _less_bias(bands, measure_bands_optics(model, grid, system, quantization_step))
    for _ in range(MAX_RESTORE_PASSES):
        again = restored(pixels, bands, poly, grid, system, defocus)
        m = fit(again, model_vertices)
        if len(m.vertices) != len(poly):
            return bands, m
        moved = float(np.max(np.abs(_ccw(m.vertices) - poly))) / grid.pixel_mm
        poly = _ccw(m.vertices)
        if moved < RESTORE_TOL_PX:
            break
    return bands, m


def measure_chamfered_with_optics(pixels: NDArray[np.float64], grid: PixelGrid,
                                  system: OpticalSystem, quantization_step: float,
                                  cube: CubeCorner, t_xy: tuple[float, float] | None = None,
                                  apex_max_mm: float = 0.1) -> PolygonMeasurement:
    """The polygon of :func:`chamfered_optics`, its ``bands`` the fitted bands (which
    complete a short pair the optics do not resolve for the seed's methods,
    :func:`solver.edge_lines.hidden_edges.complete_measurement`)."""
    bands, m = chamfered_optics(pixels, grid, system, quantization_step, cube, t_xy,
                                apex_max_mm)
    return replace(m, bands=bands)
