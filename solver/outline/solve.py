"""The lsq solve of a round- or hex-cut corner's image: the record of ``python -m solver solve``.

Steps (docs/cube_corners.md, "Solving cut corners"):

1. With a chamfer, the dark bands (:func:`solver.edge_lines.bands.measure_bands`); their
   pixels are left out of the outline's.
2. The start: the region's moments give the tilt (:func:`solver.outline.fit.start_tilt`), its
   centroid the apex; the roll from a scan where it is observable (the bands' lines; a hex
   outline's pixels).
3. The fit (:func:`solver.outline.fit.fit_outline`) of the outline pixels and the bands.
4. The mirror pose ``(phi + 180, theta, gamma + 60)`` fits as well with its own apex; as
   :mod:`solver.invert`, the one with the smaller apex offset is reported, and the note says
   the tilt sign is ambiguous unless ``apex_max_mm`` excludes the mirror.

A round cut's outline is the same at every roll; without dark lines the record's
``gamma_deg``, its sigma and ``rotation`` are null and the note says why (the normal is
given). A hex outline is the same at ``gamma`` and ``gamma + 60``: without bands the note
names the other roll.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import angles_from_rotation
from solver.errors import SolverError
from solver.forward_geometry import entrance_geometry
from solver.invert import AMBIGUOUS_TILT, STATUS_TEXT, THETA_ZERO, theta_from_centroid_radius
from solver.outline.fit import (
    ITERATIONS,
    OutlineFit,
    fit_outline,
    outline_image,
    scan_roll,
    start_tilt,
)
from solver.outline.model import pose_rotation, roll_observable
from solver.pixel_grid import PixelGrid

if TYPE_CHECKING:
    from solver.solve import SolveOptions

#: The note of a round cut without dark lines.
ROLL_UNOBSERVABLE = ("roll unobservable: a round cut's outline is the same at every roll and "
                     "the corner has no dark lines (chamfered edges) to fix it; gamma_deg and "
                     "rotation are null, phi, theta and the normal are measured")
_MIRROR = np.diag([1.0, 1.0, -1.0])
#: Pixels beyond a measured band's edges that its fit takes (the strip's partial pixels and
#: clear ones on each side).
BAND_PIXELS_PX = 3.0


def _rz(a: float) -> NDArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def mirror_apex(R: NDArray, cube, t: NDArray) -> tuple[NDArray, NDArray]:
    """The mirror pose ``D R Rz(60) D`` and its apex giving the same region (same centroid)."""
    Rm = _MIRROR @ R @ _rz(np.pi / 3) @ _MIRROR
    c0 = entrance_geometry(R, cube, None).centroid
    cm = entrance_geometry(Rm, cube, None).centroid
    return Rm, t + c0 - cm


def reported_start(p: NDArray, cube) -> NDArray:
    """The parameters ``(x, y, gamma, t_x, t_y)`` of the pose :func:`solve_outline_record`
    reports, from a geometric fit ``p``: ``p`` itself, or its mirror (:func:`mirror_apex`)
    where that has the smaller apex offset.

    Through the optics the two poses' images differ: the first ghost lies on the other side
    (its shift ``s`` reverses with the tilt), so a fit at the mirror pose is no exact image of
    the true one, and mapping its apex by :func:`mirror_apex` carried the compromise over
    (4.7e-5 mm, 2 bounds at 1e4 e-, on a noise-free default render of a round cut; the angles
    0.03 arcsec). The optics' fit therefore starts at the pose that will be reported.
    """
    p = np.asarray(p, float)
    R, t = pose_rotation(*p[:3]), p[3:5]
    Rm, tm = mirror_apex(R, cube, t)
    if not np.linalg.norm(tm) < np.linalg.norm(t):
        return p.copy()
    phi, theta, gamma = angles_from_rotation(Rm)
    return np.array([theta * np.cos(phi), theta * np.sin(phi), gamma, *tm])


def _angle_cov(p: NDArray, cov: NDArray) -> NDArray:
    """Covariance of ``(phi, theta, gamma)`` from that of ``(x, y, gamma)``."""
    x, y = p[0], p[1]
    r = max(np.hypot(x, y), 1e-300)
    K = np.array([[-y / r**2, x / r**2, 0.0], [x / r, y / r, 0.0], [0.0, 0.0, 1.0]])
    return K @ cov[:3, :3] @ K.T


def fit_image(pixels: NDArray, grid: PixelGrid, options: SolveOptions,
              quantization_step: float = 0.0) -> tuple[OutlineFit, list]:
    """The outline fit of one image (dark frame already subtracted) and the bands used.

    The geometric model's fit (the ring of outline pixels) starts; through ``options.optics``
    (incoherent) the whole frame is then fitted with the optics' image
    (:mod:`solver.outline.optics`).
    """
    cube = options.cube
    bands, band_px = [], None
    if cube.chamfer_mm > 0:
        from solver.edge_lines.bands import measure_bands

        bm = measure_bands(pixels, grid, blur_sigma_px=options.blur_sigma_px,
                           quantization_step=quantization_step)
        bands, band_px = bm.bands, bm.exclusion_mask(BAND_PIXELS_PX)
    oi = outline_image(pixels, grid, band_px, quantization_step)
    # The final fit takes the bands' pixels too (the model's strips): the image model is then
    # the whole image near every boundary, as the bound's (solver.crb_cut).
    oi_all = oi if band_px is None else outline_image(pixels, grid, band_px,
                                                      quantization_step, fit_bands=True)
    in_outline = roll_observable(cube)
    fit_roll = in_outline or bool(bands)
    x, y, tx, ty = start_tilt(oi, cube)
    free_t = options.free_translation
    starts = [np.array([x, y, 0.0, tx, ty])]
    first_wins = False  # the later starts are fallbacks only
    if not free_t:  # the apex is known: the tilt of the centroid, else the moments' tilt
        sign = 1.0 if x * oi.centroid[0] + y * oi.centroid[1] >= 0 else -1.0
        starts = [np.array([sign * x, sign * y, 0.0, 0.0, 0.0])]
        r = float(np.hypot(*oi.centroid))
        if cube.n > 1.0 and r > 0.0:  # the centroid is B's image: C(theta) towards phi
            th = float(theta_from_centroid_radius(r, cube.l, cube.n))
            u = oi.centroid / r
            starts.insert(0, np.array([th * u[0], th * u[1], 0.0, 0.0, 0.0]))
            first_wins = True
        else:  # a hollow corner: both signs
            starts.append(-starts[0])
    best, error = None, None
    for s in starts:
        free = np.array([True, True, False, free_t, free_t])
        try:
            if fit_roll:  # a round cut's tilt first, from the outline; then the roll
                if not in_outline:
                    s = fit_outline(oi, cube, s, free, iterations=8,
                                    strict=False).params.copy()
                s[2] = scan_roll(oi, cube, s, bands)
                free[2] = True
            # Through the optics this geometric fit only starts the optics' (strict) one: a
            # chamfered triangle's blurred bands can keep it from converging (its pose was
            # 2 deg off in the roll, the optics' fit then 0.08 arcsec from the truth).
            # 8 iterations then: a start (the optics' fit moves it by the blur's bias).
            f = fit_outline(oi_all, cube, s, free, strict=options.optics is None,
                            iterations=ITERATIONS if options.optics is None else 8)
        except SolverError as exc:
            error = exc
            continue
        if best is None or f.chi2 < best.chi2:
            best = f
        if first_wins:
            break  # the centroid's start converged
    if best is None:
        raise error
    system = options.optics
    if system is not None:  # through the optics: the geometric fit starts the optics' one
        from solver.outline.optics import OpticsFrame

        p = best.params
        if free_t:  # the pose to report (the smaller apex offset) is the one fitted
            p = reported_start(p, cube)
        frame = OpticsFrame(grid, cube, system, pose_rotation(*p[:3]), p[3:5])
        oi_frame = outline_image(pixels, grid, band_px, quantization_step, fit_bands=True,
                                 frame=True)
        best = fit_outline(oi_frame, cube, p, best.free, optics=frame)
    return best, bands


def solve_outline_record(image: ArrayLike, options: SolveOptions, name: str,
                         quantization_step: float | None = None,
                         dark: ArrayLike | None = None) -> dict:
    """The ``"ok"`` record of one image of a round- or hex-cut corner (raises SolverError)."""
    from solver.records import join_notes, ok_record
    from solver.solve import image_grid

    if options.optics is not None and options.optics.coherent:
        # The model is the coverage through the incoherent OTF (solver.outline.optics): a
        # coherent image is not linear in the coverage, so it refuses rather than answer
        # wrongly.
        raise SolverError(f"the {options.cube.cut}-cut outline fit models incoherent light "
                          "only, and this image is through coherent optics: solve with "
                          "--illumination incoherent only if the light is incoherent")
    img, grid, quantization_step = image_grid(image, options, quantization_step)
    pixels = img.astype(np.float64)
    if dark is not None:
        pixels = pixels - np.asarray(dark, dtype=np.float64)
    if not np.all(np.isfinite(pixels)):
        raise SolverError("image has non-finite pixel values (NaN or inf)")
    cube = options.cube
    f, bands = fit_image(pixels, grid, options, quantization_step)
    p, cov = f.params, f.cov
    R = pose_rotation(*p[:3])
    t = p[3:5]
    notes = []
    if options.free_translation:
        Rm, tm = mirror_apex(R, cube, t)
        if np.linalg.norm(tm) < np.linalg.norm(t):
            R, t, Rm, tm = Rm, tm, R, t
        margin = 3.0 * np.sqrt(max(np.trace(cov[3:5, 3:5]), 0.0))
        if not (np.linalg.norm(t) <= options.apex_max_mm + margin
                < np.linalg.norm(tm)):
            notes.append(STATUS_TEXT[AMBIGUOUS_TILT])
    phi, theta, gamma = angles_from_rotation(R)
    acov = _angle_cov(np.array([theta * np.cos(phi), theta * np.sin(phi)]), cov)
    sigma = np.sqrt(np.maximum(np.diag(acov), 0.0))
    if theta < 3.0 * sigma[1]:
        notes.insert(0, STATUS_TEXT[THETA_ZERO])
    roll_known = bool(f.free[2])
    if roll_known and not bands and cube.cut == "hex":
        other = float(np.rad2deg(angles_from_rotation(R @ _rz(np.pi / 3))[2]))
        notes.append(f"roll known modulo 60 deg only: a hex cut's outline is the same at gamma "
                     f"and gamma + 60 deg and the corner has no dark lines; the other roll is "
                     f"{other:.4f} deg")
    if not roll_known:
        notes.append(ROLL_UNOBSERVABLE)
        sigma[2] = np.nan
    rec = ok_record(name, options.method, phi, theta, gamma if roll_known else 0.0, R, sigma,
                     f.residual_px, f.pieces + len(bands), join_notes(*notes), t,
                     np.sqrt(np.maximum(np.diag(cov[3:5, 3:5]), 0.0))
                     if options.free_translation else None)
    if not roll_known:
        rec["gamma_deg"] = None
        rec["rotation"] = None
    return rec
