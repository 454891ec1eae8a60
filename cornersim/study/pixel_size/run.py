"""The pixel-size study's loop: render, sense, solve and bound every pose at every pitch.

:func:`pixel_size_study` builds one :class:`cornersim.pipeline.SampleSpec` per pose and pitch
(a noise-free exposure and one per exposure rule), collects the errors and the Cramér–Rao
bounds, and fits the log-log slopes (:func:`fit_slopes`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np

from cornersim.bounds import lit_level, noise_terms
from cornersim.scoring import rms_arcsec
from cornersim.study.pixel_size.config import (
    EXPECTED_SLOPE,
    RULES,
    StudyConfig,
    base_sensor,
    frame_seed,
    layout,
    sensor_for,
    study_poses,
    width_px,
)
from cornersim.study.pixel_size.report import explain, fmt
from solver.conventions import ARCSEC_PER_RAD


def log_slope(x: list[float], y: list[float | None]) -> float | None:
    """Least-squares slope of log y against log x over the finite, positive points."""
    pts = [(a, b) for a, b in zip(x, y, strict=True) if b is not None and b > 0 and
           math.isfinite(b)]
    if len(pts) < 2:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])



def rms_se_arcsec(rows: list[dict[str, float]], metric: str = "geodesic") -> float | None:
    """Standard error (arcsec) of the RMS of ``metric`` over ``rows`` (radians).

    The delta method on the sample itself: ``se(RMS) = sd(e^2) / (2 RMS sqrt(N))``, with
    ``sd`` the sample standard deviation of the squared errors (``ddof=1``). For Gaussian
    errors of ``k`` degrees of freedom it tends to ``RMS / sqrt(2 N k)``; it also holds for a
    bias that varies from pose to pose. None for fewer than 2 finite values.
    """
    v = np.array([r[metric] for r in rows], float)
    v = v[np.isfinite(v)] ** 2
    if v.size < 2 or not np.any(v > 0):
        return None
    rms = math.sqrt(float(np.mean(v)))
    return float(np.std(v, ddof=1) / (2.0 * rms * math.sqrt(v.size)) * ARCSEC_PER_RAD)


def pixel_size_study(cfg: StudyConfig, log: Any = None) -> dict[str, Any]:
    """Run the study; return its results (JSON-ready dict, errors and bounds in arcsec).

    Parameters
    ----------
    cfg : StudyConfig
    log : file, optional
        Where progress goes (None: silent).

    Returns
    -------
    dict
        ``config``, ``poses_deg``, ``sizes`` (one entry per pitch: pixels per side, the
        noise-free ``bias`` RMS and, per rule in ``rules``, the RMS errors, the bound, their
        ratio, the count and the failures), ``slopes`` per rule and ``explanation``.
    """
    from cornersim.pipeline import Exposure, SampleSpec, run_sample
    from cornersim.render import RenderParams
    from solver.conventions import rotation_matrix
    from solver.crb import fisher_bound, image_jacobian
    from solver.cube_corner import CubeCorner
    from solver.pixel_grid import PixelGrid
    from solver.solve import SolveOptions

    cfg.validate()
    sizes = sorted(float(p) for p in cfg.sizes_mm)
    all_poses = study_poses(dataclasses.replace(cfg, n=max(cfg.n, cfg.bound_n)))
    field, all_centres = layout(cfg, all_poses)
    poses, centres = all_poses[:cfg.n], all_centres[:cfg.n]
    system = cfg.system() if cfg.diffraction else None
    base = base_sensor(cfg)
    p_ref = cfg.reference_pitch()
    cube = CubeCorner(cfg.l, cfg.index)
    rotations = [rotation_matrix(*np.deg2rad(pose)) for pose in poses]
    total = len(sizes) * len(poses) if cfg.measure else 0
    done, t0 = 0, time.perf_counter()

    def say(text: str) -> None:
        if log is not None:
            log.write(text + "\n")
            log.flush()

    say(f"pixel-size study: {len(poses)} poses x {len(sizes)} pitches over a {field:.4g} mm "
        f"field (l = {cfg.l:g} mm, theta <= {cfg.theta_max_deg:g} deg, seed {cfg.seed})")
    results = []
    for p in sizes if cfg.measure else []:
        W = width_px(field, p)
        sensors = {r: sensor_for(base, r, p, p_ref) for r in RULES}
        clean = sensor_for(base, "electrons_per_pixel", p, p_ref, noise_free=True)
        errs: dict[str, list] = {r: [] for r in RULES}
        fails: dict[str, list] = {r: [] for r in RULES}
        bounds: dict[str, list] = {r: [] for r in RULES}
        bounds_known: dict[str, list] = {r: [] for r in RULES}
        bright: dict[str, list] = {r: [] for r in RULES}
        bias_rows, bias_fail = [], []
        for i, (pose, centre, R) in enumerate(zip(poses, centres, rotations, strict=True)):
            opts = SolveOptions(pixel_mm=p, center_x=centre[0], center_y=centre[1], cube=cube,
                                blur_sigma_px=float(cfg.psf_sigma_px), optics=system)
            exposures = (Exposure(clean, 0, quantization_step=0.0),
                         *(Exposure(sensors[rule], frame_seed(cfg.seed, i, p, k))
                           for k, rule in enumerate(RULES)))
            sample = run_sample(SampleSpec(
                render=RenderParams(
                    phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], l=cfg.l,
                    n=cfg.index, pixel_mm=p, width=W, height=W, center=centre,
                    refine=int(cfg.refine), round_trips=int(cfg.round_trips)),
                optics=system, exposures=exposures, solve=opts))
            img = sample.irradiance
            level = lit_level(img)
            clean_frame, *rule_frames = sample.frames
            if clean_frame.errors is not None:
                bias_rows.append(clean_frame.errors)
            else:
                bias_fail.append({"index": i, "error": clean_frame.record["error"]})
            grid = PixelGrid(W, W, p, centre[0], centre[1])
            # The bound of what the solver fits: the apex a nuisance when it is free (its default).
            jac = image_jacobian(R, grid, cube, translation=opts.free_translation, optics=system)
            for rule, frame in zip(RULES, rule_frames, strict=True):
                sensor = sensors[rule]
                if frame.errors is not None:
                    errs[rule].append(frame.errors)
                else:
                    fails[rule].append({"index": i, "error": frame.record["error"]})
                a_e = level * sensor.electrons_at_unit_irradiance
                bright[rule].append(a_e)
                for free, into in ((opts.free_translation, bounds), (False, bounds_known)):
                    into[rule].append(fisher_bound(
                        jac, a_e, **noise_terms(sensor),
                        blur=None if system is not None else float(cfg.psf_sigma_px),
                        free_translation=free).sigmas())
            del sample, img, jac
            done += 1
            el = time.perf_counter() - t0
            say(f"  [{done}/{total}] p = {p:g} mm ({W} px) pose {i}: "
                f"elapsed {el:.0f} s, eta {el / done * (total - done):.0f} s")
        entry: dict[str, Any] = {
            "pixel_mm": p, "width_px": W, "field_mm": W * p,
            "bias": {"rms_arcsec": rms_arcsec(bias_rows), "n": len(bias_rows),
                     "failures": bias_fail,
                     "rms_se_arcsec": {"geodesic": rms_se_arcsec(bias_rows)}},
            "rules": {},
        }
        for rule in RULES:
            crb = rms_arcsec(bounds[rule], ("phi", "theta", "gamma", "geodesic", "normal"))
            # The bound curves' convention (solver.crb's default): the apex known.
            crb_known = rms_arcsec(bounds_known[rule], ("geodesic",))
            rms = rms_arcsec(errs[rule])
            ratio = (rms["geodesic"] / crb["geodesic"]
                     if rms["geodesic"] is not None and crb["geodesic"] else None)
            entry["rules"][rule] = {
                "photons_per_pixel": float(sensors[rule].photons_per_pixel),
                "bright_electrons": float(np.mean(bright[rule])),
                "n": len(errs[rule]), "failures": fails[rule],
                "rms_arcsec": rms, "crb_arcsec": crb, "crb_known_apex_arcsec": crb_known,
                "ratio_geodesic": ratio,
                "rms_se_arcsec": {"geodesic": rms_se_arcsec(errs[rule])},
            }
        results.append(entry)
        r_e, r_p = (entry["rules"][r] for r in RULES)
        say(f"p = {p:g} mm: geodesic RMS {fmt(r_e['rms_arcsec']['geodesic'])}\" (bound "
            f"{fmt(r_e['crb_arcsec']['geodesic'])}\") const e-/px; "
            f"{fmt(r_p['rms_arcsec']['geodesic'])}\" (bound {fmt(r_p['crb_arcsec']['geodesic'])}"
            f"\") const photons/mm^2; noise-free {fmt(entry['bias']['rms_arcsec']['geodesic'])}\"")

    slopes = fit_slopes(results)
    extra: dict[str, Any] = {}
    if cfg.diffraction:
        from cornersim.study.pixel_size.diffraction import bound_curves, camera_sweep, pose_levels

        b_poses, b_centres = all_poses[:cfg.bound_n], all_centres[:cfg.bound_n]
        say(f"bound curves: {len(b_poses)} poses x {len(cfg.bound_sizes_mm)} pitches x "
            f"{len(cfg.nas)} NAs (no rendering beyond one image per pose for its lit level)")
        levels = pose_levels(cfg, b_poses, b_centres, field)
        extra["curves"] = bound_curves(cfg, b_poses, b_centres, field, levels, base, p_ref, say)
        if cfg.cameras:
            extra["cameras"] = camera_sweep(cfg, b_poses, b_centres, field, levels,
                                            float(base.photons_per_pixel), say)
    out = {
        "config": {**dataclasses.asdict(cfg), "sizes_mm": sizes, "field_mm": field,
                   "sensor_parameters": base.to_dict(), "reference_pitch_mm": p_ref},
        "poses_deg": [list(pose) for pose in poses],
        "sizes": results,
        "slopes": slopes,
        **extra,
        "seconds": time.perf_counter() - t0,
    }
    out["explanation"] = explain(out)
    return out


def fit_slopes(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Log-log slopes of the geodesic RMS error and of its bound, per rule, and of the bias."""
    slopes: dict[str, Any] = {}
    for rule in RULES:
        # Measured and bound fitted over the same pitches: those where the solver gave errors.
        fit = [e for e in results if e["rules"][rule]["rms_arcsec"]["geodesic"] is not None]
        x = [e["pixel_mm"] for e in fit]
        slopes[rule] = {
            "sizes_fitted_mm": x,
            "measured_geodesic": log_slope(x, [e["rules"][rule]["rms_arcsec"]["geodesic"]
                                               for e in fit]),
            "crb_geodesic": log_slope(x, [e["rules"][rule]["crb_arcsec"]["geodesic"]
                                          for e in fit]),
            "crb_geodesic_all_sizes": log_slope(
                [e["pixel_mm"] for e in results],
                [e["rules"][rule]["crb_arcsec"]["geodesic"] for e in results]),
            "expected_shot_limited": EXPECTED_SLOPE[rule],
        }
    slopes["noise_free_bias"] = log_slope([e["pixel_mm"] for e in results],
                                          [e["bias"]["rms_arcsec"]["geodesic"] for e in results])
    return slopes
