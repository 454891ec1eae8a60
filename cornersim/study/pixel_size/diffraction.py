"""The pixel-size study through diffraction-limited optics: bound curves, floors, cameras.

Nothing here renders the measured images or solves: the curves are Cramér–Rao bounds
(:func:`solver.crb.fisher_bound`) of the analytic polygon image through each
:class:`solver.optics.OpticalSystem` (:func:`solver.crb.image_jacobian` with ``optics=``),
beside the box-pixel bound of the ideal instrument, so they can be recomputed in minutes
whatever the solver's optical measurement costs. Only the lit level of each pose comes from a
render (one geometric image per pose at the largest pitch).

Three exposures per curve (:data:`CURVES`):

``electrons_per_pixel`` and ``photons_per_mm2``
    The study's two rules (:mod:`cornersim.study.pixel_size`) with the study sensor's noise.
``photons_per_mm2_shot``
    Constant photons per mm^2 with shot noise only: the **diffraction floor**. Through the
    optics the information per mm^2 of image saturates once the pixels sample the PSF finely
    (``p << lambda / NA``), so the bound levels off; the box-pixel bound of the same light
    keeps falling as ``p^0.5``. With the sensor's read noise, DSNU and quantisation, small
    pixels cost again (each adds its noise to a smaller charge): the curve has a minimum.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cornersim.bounds import lit_level, noise_terms
from cornersim.study.pixel_size.cameras import chosen, lit_electrons, object_pitch_mm
from cornersim.study.pixel_size.config import StudyConfig, sensor_for, width_px
from solver.conventions import ARCSEC_PER_RAD

#: The curves of every optics, in report order.
CURVES = ("electrons_per_pixel", "photons_per_mm2", "photons_per_mm2_shot")
#: "Within 10 % of its floor".
WITHIN = 0.10


def pose_levels(cfg: StudyConfig, poses: list[tuple[float, float, float]],
                centres: list[tuple[float, float]], field: float) -> list[float]:
    """Lit irradiance of each pose: :func:`cornersim.bounds.lit_level` of one geometric render
    at the largest measured pitch (the return's Fresnel losses; the pitch hardly matters)."""
    from cornersim.render import RenderParams, render

    p = max(cfg.sizes_mm)
    W = width_px(field, p)
    out = []
    for pose, centre in zip(poses, centres, strict=True):
        img, _ = render(RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2],
                                     l=cfg.l, n=cfg.index, pixel_mm=p, width=W, height=W,
                                     center=centre, refine=int(cfg.refine),
                                     round_trips=int(cfg.round_trips)))
        out.append(lit_level(img))
    return out


def _rms_arcsec(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values))) * ARCSEC_PER_RAD)


def _bounds(jac: Any, level: float, sensors: dict[str, Any]) -> dict[str, float]:
    """Geodesic bound (rad) of one pose's Jacobian under each curve's exposure and noise."""
    from solver.crb import fisher_bound

    out = {}
    for curve in CURVES:
        rule = curve.removesuffix("_shot")
        a_e = level * sensors[rule].electrons_at_unit_irradiance
        noise = {} if curve.endswith("_shot") else noise_terms(sensors[rule])
        out[curve] = fisher_bound(jac, a_e, **noise).geodesic_rms
    return out


def curve_nas(cfg: StudyConfig) -> list[float]:
    """The NAs of the curves: ``--na`` and the measured NA, ascending."""
    nas = {float(a) for a in cfg.nas}
    if not any(math.isclose(a, cfg.measure_na, rel_tol=1e-9) for a in nas):
        nas.add(float(cfg.measure_na))
    return sorted(nas)


def bound_curves(cfg: StudyConfig, poses: list[tuple[float, float, float]],
                 centres: list[tuple[float, float]], field: float, levels: list[float],
                 base: Any, p_ref: float, say: Any = None) -> dict[str, Any]:
    """RMS over the poses of the geodesic bound against the pitch: box pixels and each NA.

    Returns
    -------
    dict
        ``pixel_mm`` (the pitches), ``box`` and ``na`` (a list, one per NA: ``na``,
        ``lambda_over_na_mm``, ``seconds``) each holding one list of arcsec per curve of
        :data:`CURVES`; ``floors`` (:func:`floor_pitch` of every curve).
    """
    import time

    from solver.conventions import rotation_matrix
    from solver.crb import image_jacobian
    from solver.cube_corner import CubeCorner
    from solver.pixel_grid import PixelGrid

    cube = CubeCorner(cfg.l, cfg.index)
    sizes = sorted(float(p) for p in cfg.bound_sizes_mm)
    rotations = [rotation_matrix(*np.deg2rad(pose)) for pose in poses]
    box: dict[str, list] = {c: [] for c in CURVES}
    per_na = [{"na": na, "lambda_over_na_mm": cfg.wavelength_nm * 1e-6 / na, "seconds": 0.0,
               **{c: [] for c in CURVES}} for na in curve_nas(cfg)]
    for p in sizes:
        W = width_px(field, p)
        sensors = {r: sensor_for(base, r, p, p_ref) for r in ("electrons_per_pixel",
                                                              "photons_per_mm2")}
        rows: dict[Any, dict[str, list]] = {}
        for R, centre, level in zip(rotations, centres, levels, strict=True):
            grid = PixelGrid(W, W, p, centre[0], centre[1])
            for key, system in [(None, None), *((e["na"], cfg.system(e["na"])) for e in per_na)]:
                t0 = time.perf_counter()
                b = _bounds(image_jacobian(R, grid, cube, optics=system), level, sensors)
                if key is not None:
                    next(e for e in per_na if e["na"] == key)["seconds"] += \
                        time.perf_counter() - t0
                for c in CURVES:
                    rows.setdefault(key, {k: [] for k in CURVES})[c].append(b[c])
        for c in CURVES:
            box[c].append(_rms_arcsec(rows[None][c]))
            for e in per_na:
                e[c].append(_rms_arcsec(rows[e["na"]][c]))
        if say is not None:
            say(f"  bound curves: p = {p:g} mm ({W} px) box {box['photons_per_mm2'][-1]:.3g}\", "
                + ", ".join(f"NA {e['na']:.3g} {e['photons_per_mm2'][-1]:.3g}\""
                            for e in per_na) + " (constant photons per mm^2)")
    floors = {f"{e['na']:.6g}": {c: floor_pitch(sizes, e[c]) for c in CURVES[1:]}
              for e in per_na}
    return {"pixel_mm": sizes, "box": box, "na": per_na, "floors": floors,
            "reference_pitch_mm": p_ref}


def floor_pitch(pitches: list[float], values: list[float], within: float = WITHIN
                ) -> dict[str, Any]:
    """The floor of a bound curve and the largest pitch within ``within`` of it.

    The floor is the curve's minimum over the pitches computed. The pitch is where the curve,
    going up in pitch from the minimum, first crosses ``(1 + within) * floor``, interpolated
    linearly in log-log between the grid points (None if it never does: the whole range is
    within). ``floor_at_smallest`` says the minimum is the smallest pitch computed, so the true
    floor may lie lower still.
    """
    x, y = np.log(np.asarray(pitches, float)), np.asarray(values, float)
    k = int(np.argmin(y))
    floor = float(y[k])
    level = (1.0 + within) * floor
    pitch = None
    for i in range(k, len(y) - 1):
        if y[i + 1] > level:
            f = (math.log(level) - math.log(y[i])) / (math.log(y[i + 1]) - math.log(y[i]))
            pitch = float(np.exp(x[i] + f * (x[i + 1] - x[i])))
            break
    return {"floor_arcsec": floor, "floor_pitch_mm": float(pitches[k]),
            "floor_at_smallest": k == 0, "within": within, "pitch_within_mm": pitch}


def camera_sweep(cfg: StudyConfig, poses: list[tuple[float, float, float]],
                 centres: list[tuple[float, float]], field: float, levels: list[float],
                 scene_photons: float, say: Any = None) -> list[dict[str, Any]]:
    """The bound of every datasheet camera behind every magnification, at the measured NA.

    Returns
    -------
    list of dict
        One row per camera and magnification: the camera, ``magnification``, ``pixel_mm``,
        ``lit_e`` and, per exposure (``well``, ``scene``), the geodesic bound through the
        optics and with box pixels (RMS over the poses, arcsec).
    """
    from solver.conventions import rotation_matrix
    from solver.crb import fisher_bound, image_jacobian
    from solver.cube_corner import CubeCorner
    from solver.pixel_grid import PixelGrid

    cube = CubeCorner(cfg.l, cfg.index)
    system = cfg.system()
    rotations = [rotation_matrix(*np.deg2rad(pose)) for pose in poses]
    rows = []
    for number, cam in zip(sorted(cfg.cameras), chosen(cfg.cameras), strict=True):
        for m in sorted(cfg.magnifications):
            p = object_pitch_mm(cam, m)
            W = width_px(field, p)
            noise = {"read_e": cam.read_e, "quant_e": cam.quant_e()}
            got: dict[str, dict[str, list]] = {}
            lit: dict[str, list] = {"well": [], "scene": []}
            for R, centre, level in zip(rotations, centres, levels, strict=True):
                grid = PixelGrid(W, W, p, centre[0], centre[1])
                a_e = lit_electrons(cam, p, level, scene_photons)
                for key, system_k in (("optics", system), ("box", None)):
                    jac = image_jacobian(R, grid, cube, optics=system_k)
                    for exp, a in a_e.items():
                        got.setdefault(exp, {"optics": [], "box": []})[key].append(
                            fisher_bound(jac, a, **noise).geodesic_rms)
                for exp, a in a_e.items():
                    lit[exp].append(a)
            row = {"number": number, "camera": cam.to_dict(), "magnification": m, "pixel_mm": p,
                   "width_px": W}
            for exp in ("well", "scene"):
                row[exp] = {"lit_e": float(np.mean(lit[exp])),
                            "optics_arcsec": _rms_arcsec(got[exp]["optics"]),
                            "box_arcsec": _rms_arcsec(got[exp]["box"])}
            rows.append(row)
            if say is not None:
                say(f"  camera {cam.name} x {m:g}: p = {p:.4g} mm, bound "
                    f"{row['well']['optics_arcsec']:.3g}\" (well), "
                    f"{row['scene']['optics_arcsec']:.3g}\" (scene light)")
    return rows
