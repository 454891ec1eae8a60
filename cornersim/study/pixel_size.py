"""The pixel-size study: orientation error against pixel pitch, beside the Cramér–Rao bound.

For each of ``n`` poses (uniform over the normals with theta <= theta_max, gamma uniform, drawn
from ``(seed, index)`` as in the datasets) and each pixel pitch ``p``, the same physical field
(``field_mm`` square, centred on the ideal polygon's centroid) is rendered with
``W = field_mm / p`` pixels per side, sensed under two exposure rules, solved with the solver's
least-squares method and scored (docs/conventions.md). The bound of every pose and pitch is the
Fisher information of the exact image model (pixel coverage of the forward model's polygon,
:mod:`solver.crb`), with the sensor's noise: shot noise, read noise, DSNU, PRNU, dark current
and quantisation.

Exposure rules
--------------
``electrons_per_pixel``
    A fully lit pixel collects the same charge at every pitch (the sensor preset's photons per
    pixel): the exposure is re-set for each camera so that it fills the same part of its well.
``photons_per_mm2``
    The same illumination and exposure time for every camera: photons per pixel grow as
    ``p^2``. The reference is the largest pitch, where a lit pixel gets the preset's photons, so
    that no pitch saturates; at the largest pitch the two rules coincide.

Optics blur
-----------
The study varies the object-space pitch as a change of magnification in front of one camera.
With the image-side f-number fixed, the object-side PSF then scales with the pitch, i.e. it is
fixed *in pixels*, and every image is the same picture in pixel units; that is what makes the
scaling law below clean. The default is ``psf_sigma_px = 0`` (box pixels only, the pixel itself
being the blur, which is fixed in pixels too): the sensor's Gaussian PSF acts on pixel-averaged
irradiance and is only approximate (docs/sensor.md, "PSF accuracy"); against the solver's
blurred-edge model it gave a noise-free bias of tens to hundreds of arcseconds on polygons of a
few tens of pixels, which would hide the noise. ``psf_sigma_px >= 0.75`` runs a Gaussian
PSF of that many pixels at every pitch. A PSF fixed in mm is not offered: sigma >= 0.75 px at
0.08 mm would be 12 px at 0.005 mm, outside the solver's edge model.

Expected slopes (Fisher information of an edge)
-----------------------------------------------
An edge of length ``L`` (mm) crosses ``N = L / p`` pixel columns. In pixel units the picture is
the same at every pitch, so each column gives the same Fisher information about the edge offset
``s`` (in pixels): ``J_col = k A^2 / sigma_n^2`` with ``A`` the electrons of a lit pixel (the
contrast), ``sigma_n^2`` the noise variance of an edge pixel and ``k`` a number set by the edge
profile. Hence ``var(s_px) = sigma_n^2 / (k A^2 N)`` and in millimetres

    var(s_mm) = p^2 var(s_px) = p^3 sigma_n^2 / (k A^2 L).

The edge's angle has ``var = 12 var(s_px) / N^2``, also ``proportional to p^3 sigma_n^2 / A^2``.
The orientation is a fixed linear function of the lines' offsets (mm) and angles, so every
angle's error has the same exponent:

* constant electrons per pixel: ``A`` and ``sigma_n`` fixed, error ``proportional to p^1.5``;
* constant photons per mm^2, shot-noise limited: ``A = A_ref (p / p_ref)^2`` and
  ``sigma_n^2 ~ A``, so ``var ~ p^3 / A ~ p`` and the error goes as ``p^0.5``. Read noise, DSNU
  and quantisation (fixed per pixel) take over when ``A`` falls towards ``sigma_d^2``; the
  exponent then tends to ``-0.5`` (``var ~ p^3 / A^2``), so the bound's slope falls below 0.5 at
  the smallest pitches. PRNU (variance ``(prnu A)^2``) does the opposite at the largest pitches.

The measured slope follows the bound's, with two departures: the solver leaves out a fixed
number of pixels at every corner (a larger share of the edge at large pitch, so the ratio to the
bound grows with ``p``), and a systematic floor of renderer and edge model that is a fixed
fraction of a pixel (error ``~ p^1``, reported as the noise-free bias) limits the smallest
errors.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cornersim import schema
from cornersim.bounds import lit_level, noise_terms
from cornersim.errors import CornersimError
from cornersim.render import DEFAULT_REFINE
from cornersim.schema import Field, param
from cornersim.scoring import METRICS, rms_arcsec
from solver.cube_corner import DEFAULT_N

#: The two exposure rules, in report order.
RULES = ("electrons_per_pixel", "photons_per_mm2")
#: What each rule means, for the report.
RULE_TEXT = {
    "electrons_per_pixel": "constant electrons per lit pixel",
    "photons_per_mm2": "constant photons per mm^2 (reference: the largest pitch)",
}
#: Expected log-log slope of the error against the pitch, shot-noise limited (see above).
EXPECTED_SLOPE = {"electrons_per_pixel": 1.5, "photons_per_mm2": 0.5}
DEFAULT_SIZES = (0.005, 0.01, 0.02, 0.04, 0.08)
#: Largest image side the study renders (memory: render, bound and solve of one image).
MAX_SIDE_PX = 6144
#: Clearance (pixels of the largest pitch, plus 3 blur sigmas) the polygon must keep from the
#: field's border: the solver's edge bands (4 px + 3 sigma, slanted) must lie inside the image.
BORDER_PX = 8.0
#: Spawn-key branch of the sensor noise (as :data:`cornersim.dataset.poses.NOISE_STREAM`).
NOISE_STREAM = 1

JSON_NAME, MD_NAME, PNG_NAME = "pixel_size.json", "pixel_size.md", "pixel_size.png"


@dataclass(frozen=True)
class StudyConfig:
    """What the study runs. Lengths in mm, angles in degrees.

    ``field_mm=None`` is the smallest multiple of the largest pitch that holds every pose's
    polygon with the solver's border clearance (:func:`layout`). ``psf_sigma_px`` 0 means box
    pixels only, else a Gaussian PSF of that many pixels at every pitch (>= 0.75). ``refine``
    is the renderer's edge refinement (a power of two); its default splits edge cells exactly
    along their edges, so a larger value costs time without improving the edges. Every field's
    type, range and meaning is declared with :func:`cornersim.schema.param`.
    """

    sizes_mm: tuple[float, ...] = param(
        tuple, DEFAULT_SIZES, "pixel pitches in object space", nonempty=True, unique=True,
        item=Field(kind=float, unit="mm", lo=0.0, lo_open=True))
    n: int = param(float, 12, "poses", integer=True, lo=1)
    l: float = param(float, 4.0, "apex-to-entrance-face distance",  # noqa: E741
                     unit="mm", lo=0.0, lo_open=True)
    index: float = param(float, DEFAULT_N, "refractive index", lo=1.0, lo_open=True)
    field_mm: float | None = param(float, None, "side of the square field (None: the smallest "
                                   "that holds every polygon)", unit="mm", lo=0.0, lo_open=True,
                                   optional=True)
    theta_max_deg: float = param(float, 20.0, "largest tilt of the poses", unit="deg", lo=0.0,
                                 lo_open=True, hi=50.0)
    seed: int = param(float, 0, "seed of poses and noise", integer=True, lo=0)
    sensor: str = param(str, "default", "sensor preset or TOML file (its PSF is replaced)")
    psf_sigma_px: float = param(float, 0.0, "Gaussian PSF at every pitch (0: box pixels)",
                                unit="px", lo=0.75, hi=10.0, also=(0.0,))
    refine: int = param(float, DEFAULT_REFINE, "renderer edge refinement", power_of_two=True)

    def validate(self) -> None:
        """Raise a one-line :class:`CornersimError` naming the flag of anything out of range."""
        schema.validate(self, name=schema.flag_names(sizes_mm="--sizes", n="-n",
                                                     theta_max_deg="--theta-max"))


def width_px(field_mm: float, p: float) -> int:
    """Pixels per side at pitch ``p`` (the field rounded to whole pixels)."""
    return max(1, int(round(field_mm / p)))


# -- poses, seeds, sensors ----------------------------------------------------------------------

def study_poses(cfg: StudyConfig) -> list[tuple[float, float, float]]:
    """The ``n`` poses (phi, theta, gamma) in degrees, each from ``(seed, index)``."""
    from cornersim.dataset.poses import sample_pose

    dist = {"distribution": "uniform", "theta_min_deg": 0.0, "theta_max_deg": cfg.theta_max_deg}
    return [sample_pose(dist, int(cfg.seed), i) for i in range(int(cfg.n))]


def frame_seed(seed: int, index: int, pixel_mm: float, rule: int) -> int:
    """Sensor-noise seed of one frame, from SeedSequence(seed; index, stream, pitch, rule).

    The pitch enters in units of 0.1 nm, so a pitch's frames do not depend on which other
    pitches are studied.
    """
    ss = np.random.SeedSequence(entropy=int(seed), spawn_key=(
        int(index), NOISE_STREAM, int(round(pixel_mm * 1e7)), int(rule)))
    state = ss.generate_state(2, np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def base_sensor(cfg: StudyConfig) -> Any:
    """The study's sensor: the named preset with the study's PSF, photons given per pixel."""
    from cornersim.sensor import resolve_sensor

    base = resolve_sensor(cfg.sensor)
    psf = {"psf": "gaussian", "psf_sigma_px": float(cfg.psf_sigma_px)} if cfg.psf_sigma_px \
        else {"psf": "none", "psf_sigma_px": 0.0}
    return dataclasses.replace(base, photons_per_pixel=base.photons_at_unit_irradiance,
                               beam_power_w=None, beam_area_mm2=None, f_number=None, **psf)


def sensor_for(base: Any, rule: str, pixel_mm: float, reference_mm: float,
               noise_free: bool = False) -> Any:
    """The sensor at one pitch under one exposure rule (see the module docstring)."""
    photons = float(base.photons_per_pixel)
    if rule == "photons_per_mm2":
        photons *= (pixel_mm / reference_mm) ** 2
    elif rule != "electrons_per_pixel":
        raise CornersimError(f"unknown exposure rule {rule!r}")
    return dataclasses.replace(base, photons_per_pixel=photons, pixel_pitch_mm=float(pixel_mm),
                               noise_free=noise_free)


def layout(cfg: StudyConfig, poses: list[tuple[float, float, float]]
           ) -> tuple[float, list[tuple[float, float]]]:
    """The field's side (mm) and each pose's image centre (its ideal polygon's centroid).

    Every polygon must keep :data:`BORDER_PX` (+ 3 blur sigmas) pixels of the largest pitch
    from the border, or the solver cannot measure it there: a given ``field_mm`` that is too
    small, or a field that needs more than :data:`MAX_SIDE_PX` pixels per side, is an error.
    """
    from solver.conventions import rotation_matrix
    from solver.forward import returned_polygon_batch

    centres, half = [], 0.0
    for pose in poses:
        b = returned_polygon_batch(rotation_matrix(*np.deg2rad(pose)), cfg.l, cfg.index)
        if not b.valid[0]:
            raise CornersimError(f"pose {pose} returns no light; lower --theta-max")
        c = b.centroid[0]
        centres.append((float(c[0]), float(c[1])))
        poly = returned_polygon_from_batch(b)
        half = max(half, float(np.max(np.abs(poly - c))))
    p_max = max(cfg.sizes_mm)
    need = 2.0 * (half + (BORDER_PX + 3.0 * cfg.psf_sigma_px) * p_max)
    if cfg.field_mm is None:
        field = math.ceil(need / p_max - 1e-9) * p_max
    elif cfg.field_mm < need:
        raise CornersimError(
            f"--field-mm {cfg.field_mm:g} is too small: the polygons need {need:.3g} mm at "
            f"{p_max:g} mm pixels (l = {cfg.l:g} mm)")
    else:
        field = float(cfg.field_mm)
    for p in cfg.sizes_mm:
        side = width_px(field, p)
        if side > MAX_SIDE_PX:
            raise CornersimError(
                f"a {field:.4g} mm field at {p:g} mm is {side} pixels per side, more than "
                f"{MAX_SIDE_PX}: use a smaller --l or larger --sizes")
    return field, centres


def returned_polygon_from_batch(batch: Any) -> np.ndarray:
    """Vertices (k, 2) of the first polygon of a :class:`returned_polygon_batch` result."""
    v = np.asarray(batch.vertices[0], float)
    return v[np.all(np.isfinite(v), axis=1)]


# -- scoring ------------------------------------------------------------------------------------

def log_slope(x: list[float], y: list[float | None]) -> float | None:
    """Least-squares slope of log y against log x over the finite, positive points."""
    pts = [(a, b) for a, b in zip(x, y, strict=True) if b is not None and b > 0 and
           math.isfinite(b)]
    if len(pts) < 2:
        return None
    lx, ly = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
    return float(np.polyfit(lx, ly, 1)[0])


# -- the study ----------------------------------------------------------------------------------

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
    poses = study_poses(cfg)
    field, centres = layout(cfg, poses)
    base = base_sensor(cfg)
    p_ref = max(sizes)
    cube = CubeCorner(cfg.l, cfg.index)
    rotations = [rotation_matrix(*np.deg2rad(pose)) for pose in poses]
    total = len(sizes) * len(poses)
    done, t0 = 0, time.perf_counter()

    def say(text: str) -> None:
        if log is not None:
            log.write(text + "\n")
            log.flush()

    say(f"pixel-size study: {len(poses)} poses x {len(sizes)} pitches over a {field:.4g} mm "
        f"field (l = {cfg.l:g} mm, theta <= {cfg.theta_max_deg:g} deg, seed {cfg.seed})")
    results = []
    for p in sizes:
        W = width_px(field, p)
        sensors = {r: sensor_for(base, r, p, p_ref) for r in RULES}
        clean = sensor_for(base, "electrons_per_pixel", p, p_ref, noise_free=True)
        errs: dict[str, list] = {r: [] for r in RULES}
        fails: dict[str, list] = {r: [] for r in RULES}
        bounds: dict[str, list] = {r: [] for r in RULES}
        bright: dict[str, list] = {r: [] for r in RULES}
        bias_rows, bias_fail = [], []
        for i, (pose, centre, R) in enumerate(zip(poses, centres, rotations, strict=True)):
            opts = SolveOptions(pixel_mm=p, center_x=centre[0], center_y=centre[1], cube=cube,
                                blur_sigma_px=float(cfg.psf_sigma_px))
            exposures = (Exposure(clean, 0, quantization_step=0.0),
                         *(Exposure(sensors[rule], frame_seed(cfg.seed, i, p, k))
                           for k, rule in enumerate(RULES)))
            sample = run_sample(SampleSpec(
                render=RenderParams(
                    phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], l=cfg.l,
                    n=cfg.index, pixel_mm=p, width=W, height=W, center=centre,
                    refine=int(cfg.refine)),
                exposures=exposures, solve=opts))
            img = sample.irradiance
            level = lit_level(img)
            clean_frame, *rule_frames = sample.frames
            if clean_frame.errors is not None:
                bias_rows.append(clean_frame.errors)
            else:
                bias_fail.append({"index": i, "error": clean_frame.record["error"]})
            grid = PixelGrid(W, W, p, centre[0], centre[1])
            jac = image_jacobian(R, grid, cube)
            for rule, frame in zip(RULES, rule_frames, strict=True):
                sensor = sensors[rule]
                if frame.errors is not None:
                    errs[rule].append(frame.errors)
                else:
                    fails[rule].append({"index": i, "error": frame.record["error"]})
                a_e = level * sensor.electrons_at_unit_irradiance
                bright[rule].append(a_e)
                bounds[rule].append(fisher_bound(jac, a_e, **noise_terms(sensor),
                                                 blur=float(cfg.psf_sigma_px)).sigmas())
            del sample, img, jac
            done += 1
            el = time.perf_counter() - t0
            say(f"  [{done}/{total}] p = {p:g} mm ({W} px) pose {i}: "
                f"elapsed {el:.0f} s, eta {el / done * (total - done):.0f} s")
        entry: dict[str, Any] = {
            "pixel_mm": p, "width_px": W, "field_mm": W * p,
            "bias": {"rms_arcsec": rms_arcsec(bias_rows), "n": len(bias_rows),
                     "failures": bias_fail},
            "rules": {},
        }
        for rule in RULES:
            crb = rms_arcsec(bounds[rule], ("phi", "theta", "gamma", "geodesic", "normal"))
            rms = rms_arcsec(errs[rule])
            ratio = (rms["geodesic"] / crb["geodesic"]
                     if rms["geodesic"] is not None and crb["geodesic"] else None)
            entry["rules"][rule] = {
                "photons_per_pixel": float(sensors[rule].photons_per_pixel),
                "bright_electrons": float(np.mean(bright[rule])),
                "n": len(errs[rule]), "failures": fails[rule],
                "rms_arcsec": rms, "crb_arcsec": crb, "ratio_geodesic": ratio,
            }
        results.append(entry)
        r_e, r_p = (entry["rules"][r] for r in RULES)
        say(f"p = {p:g} mm: geodesic RMS {_fmt(r_e['rms_arcsec']['geodesic'])}\" (bound "
            f"{_fmt(r_e['crb_arcsec']['geodesic'])}\") const e-/px; "
            f"{_fmt(r_p['rms_arcsec']['geodesic'])}\" (bound {_fmt(r_p['crb_arcsec']['geodesic'])}"
            f"\") const photons/mm^2; noise-free {_fmt(entry['bias']['rms_arcsec']['geodesic'])}\"")

    slopes = fit_slopes(results)
    out = {
        "config": {**dataclasses.asdict(cfg), "sizes_mm": sizes, "field_mm": field,
                   "sensor_parameters": base.to_dict(), "reference_pitch_mm": p_ref},
        "poses_deg": [list(pose) for pose in poses],
        "sizes": results,
        "slopes": slopes,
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


def _fmt(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def explain(results: dict[str, Any]) -> str:
    """A paragraph comparing the fitted slopes with the bound's and the shot-noise exponents."""
    s = results["slopes"]
    e, ph = s["electrons_per_pixel"], s["photons_per_mm2"]
    return (
        "Edge-position Fisher information: an edge of length L crosses L/p columns, each giving "
        "the same information in pixel units, so var(edge, mm) ~ p^3 sigma_n^2 / (A^2 L) with A "
        "the electrons of a lit pixel and sigma_n^2 the noise of an edge pixel; every angle "
        "inherits the exponent. Constant electrons per pixel (A, sigma_n fixed): error ~ p^1.5; "
        f"measured slope {_fmt(e['measured_geodesic'])}, bound {_fmt(e['crb_geodesic'])}. "
        "Constant photons per mm^2 (A ~ p^2, sigma_n^2 ~ A when shot-limited): error ~ p^0.5; "
        f"measured slope {_fmt(ph['measured_geodesic'])}, bound {_fmt(ph['crb_geodesic'])} "
        "(read noise, DSNU and quantisation lower the bound's slope where A is small, PRNU "
        "raises it where A is large). Measured slopes exceed the bound's where the solver's "
        "fixed corner exclusions (pixels) cost a larger share of each edge at large pitch; the "
        "noise-free systematic floor (renderer and edge model, a fixed fraction of a pixel, "
        f"slope {_fmt(s['noise_free_bias'])}) flattens them where it is not small against the "
        "noise.")


# -- outputs ------------------------------------------------------------------------------------

def markdown(results: dict[str, Any], command: str | None = None) -> str:
    """The report: settings, the table, the slopes and their explanation."""
    cfg = results["config"]
    lines = ["# Pixel-size study", ""]
    if command:
        lines += ["```", command, "```", ""]
    lines += [
        f"{cfg['n']} poses (theta <= {cfg['theta_max_deg']:g} deg, seed {cfg['seed']}), "
        f"cube corner l = {cfg['l']:g} mm, n = {cfg['index']:g}, field {cfg['field_mm']:.4g} mm "
        f"square, sensor `{cfg['sensor']}`, PSF "
        + (f"Gaussian {cfg['psf_sigma_px']:g} px" if cfg["psf_sigma_px"] else "none (box pixels)")
        + f", renderer refine {cfg['refine']}. Errors and bounds in arcsec (RMS over the poses; "
        "the bound is the RMS of the per-pose Cramér–Rao bounds). 'e-' is the mean charge of a "
        "lit pixel; 'bias' is the RMS geodesic error of the noise-free image.", "",
        "| pixel (mm) | px/side | exposure | e- | n | fail | geodesic | normal | theta | phi "
        "| gamma | CRB geod. | CRB normal | CRB theta | CRB phi | CRB gamma | ratio | bias |",
        "| ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
        "| ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for e in results["sizes"]:
        for rule in RULES:
            r = e["rules"][rule]
            rms, crb = r["rms_arcsec"], r["crb_arcsec"]
            lines.append(
                f"| {e['pixel_mm']:g} | {e['width_px']} | {rule} | {r['bright_electrons']:.4g} "
                f"| {r['n']} | {len(r['failures'])} | "
                + " | ".join(_fmt(rms[m]) for m in METRICS) + " | "
                + " | ".join(_fmt(crb[m]) for m in ("geodesic", "normal", "theta", "phi",
                                                     "gamma"))
                + f" | {_fmt(r['ratio_geodesic'])} | {_fmt(e['bias']['rms_arcsec']['geodesic'])} |")
    s = results["slopes"]
    lines += ["", "## Log-log slopes of the geodesic error against the pixel pitch", "",
              "| exposure | pitches fitted (mm) | measured | bound | bound, all pitches "
              "| expected (shot-limited) |",
              "| --- | --- | ---: | ---: | ---: | ---: |"]
    for rule in RULES:
        fitted = ", ".join(f"{p:g}" for p in s[rule]["sizes_fitted_mm"]) or "-"
        lines.append(f"| {RULE_TEXT[rule]} | {fitted} | {_fmt(s[rule]['measured_geodesic'])} | "
                     f"{_fmt(s[rule]['crb_geodesic'])} | "
                     f"{_fmt(s[rule]['crb_geodesic_all_sizes'])} | "
                     f"{s[rule]['expected_shot_limited']:g} |")
    lines += ["", f"Noise-free bias slope: {_fmt(s['noise_free_bias'])}.", "",
              results["explanation"], ""]
    failures = [(e["pixel_mm"], rule, f) for e in results["sizes"] for rule in RULES
                for f in e["rules"][rule]["failures"]]
    if failures:
        lines += ["## Failures", ""]
        lines += [f"- {p:g} mm, {rule}, pose {f['index']}: {f['error']}"
                  for p, rule, f in failures]
        lines.append("")
    return "\n".join(lines)


def plot(results: dict[str, Any], path: str | Path) -> None:
    """Log-log plot: RMS geodesic error and its bound against the pitch, both rules."""
    from cornersim.study.plotting import new_figure, save_figure

    fig = new_figure(7.0, 5.0)
    ax = fig.add_subplot()
    x = np.array([e["pixel_mm"] for e in results["sizes"]])
    colours = {"electrons_per_pixel": "tab:blue", "photons_per_mm2": "tab:red"}

    def arr(vals):
        return np.array([np.nan if v is None else v for v in vals], float)

    for rule in RULES:
        s = results["slopes"][rule]
        rms = arr([e["rules"][rule]["rms_arcsec"]["geodesic"] for e in results["sizes"]])
        crb = arr([e["rules"][rule]["crb_arcsec"]["geodesic"] for e in results["sizes"]])
        ax.plot(x, rms, "o-", color=colours[rule],
                label=f"RMS, {RULE_TEXT[rule].split(' (')[0]} (slope "
                      f"{_fmt(s['measured_geodesic'])})")
        ax.plot(x, crb, "s--", color=colours[rule], mfc="none",
                label=f"CRB (slope {_fmt(s['crb_geodesic'])})")
    bias = arr([e["bias"]["rms_arcsec"]["geodesic"] for e in results["sizes"]])
    if np.any(np.isfinite(bias) & (bias > 0)):
        ax.plot(x, bias, "^:", color="grey",
                label=f"noise-free bias (slope {_fmt(results['slopes']['noise_free_bias'])})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set(xlabel="pixel pitch in object space (mm)", ylabel="geodesic error (arcsec)",
           title=f"cube corner l = {results['config']['l']:g} mm, "
                 f"{results['config']['n']} poses")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, path)


def write_outputs(results: dict[str, Any], out_dir: str | Path,
                  command: str | None = None) -> list[Path]:
    """Write ``pixel_size.json``, ``.md`` and ``.png`` into ``out_dir`` (each atomically)."""
    from cornersim.atomic import write_text_atomic
    from cornersim.io import write_json

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CornersimError(f"cannot create {out}: {exc.strerror or exc}") from None
    paths = [out / JSON_NAME, out / MD_NAME, out / PNG_NAME]
    write_json(paths[0], {**results, "command": command})
    write_text_atomic(paths[1], markdown(results, command))
    plot(results, paths[2])
    return paths


# -- command line -------------------------------------------------------------------------------

def _sizes(text: str) -> tuple[float, ...]:
    try:
        sizes = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated pixel sizes in mm, got {text!r}") from None
    if not sizes:
        raise argparse.ArgumentTypeError("needs at least one pixel size")
    for p in sizes:
        if not (math.isfinite(p) and p > 0):
            raise argparse.ArgumentTypeError(f"pixel sizes must be positive mm, got {p:g}")
    return sizes


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def register(studies: argparse._SubParsersAction) -> None:
    """Add ``cornersim study pixel-size``."""
    s = studies.add_parser(
        "pixel-size", help="orientation error against pixel size, with the Cramér-Rao bound",
        description="Render, sense and solve the same poses over the same field at several "
                    "pixel sizes under two exposure rules (constant electrons per pixel; "
                    "constant photons per mm^2); report RMS errors beside the Cramér-Rao bound "
                    "and their log-log slopes.")
    s.add_argument("--sizes", type=_sizes, default=DEFAULT_SIZES, metavar="MM,MM,...",
                   help="pixel pitches in object space, mm (default 0.005,0.01,0.02,0.04,0.08)")
    s.add_argument("-n", type=_positive_int, default=StudyConfig.n, metavar="N",
                   help=f"poses (default {StudyConfig.n})")
    s.add_argument("--l", type=float, default=StudyConfig.l, metavar="MM",
                   help=f"apex-to-entrance-face distance, mm (default {StudyConfig.l:g}: small "
                        "enough for 0.005 mm pixels on 2 cores)")
    s.add_argument("--index", type=float, default=StudyConfig.index, metavar="N",
                   help=f"refractive index (default {DEFAULT_N:g})")
    s.add_argument("--field-mm", type=float, default=None, metavar="MM",
                   help="side of the square field, mm (default: the smallest that holds every "
                        "pose's polygon at the largest pitch)")
    s.add_argument("--theta-max", type=float, default=StudyConfig.theta_max_deg, metavar="DEG",
                   help=f"largest tilt of the poses, deg (default {StudyConfig.theta_max_deg:g})")
    s.add_argument("--seed", type=int, default=0, help="seed of poses and noise (default 0)")
    s.add_argument("--sensor", default="default", metavar="NAME|FILE.toml",
                   help="sensor preset or file (default 'default'); its PSF is replaced by "
                        "--psf-sigma-px")
    s.add_argument("--psf-sigma-px", type=float, default=0.0, metavar="PX",
                   help="Gaussian PSF in pixels at every pitch, >= 0.75 (default 0: box pixels)")
    s.add_argument("--refine", type=int, default=StudyConfig.refine,
                   help=f"renderer edge refinement, a power of two (default {StudyConfig.refine})")
    s.add_argument("--out", default="pixel_size_study", metavar="DIR",
                   help="output folder (default ./pixel_size_study)")
    s.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    cfg = StudyConfig(sizes_mm=tuple(args.sizes), n=args.n, l=args.l, index=args.index,
                      field_mm=args.field_mm, theta_max_deg=args.theta_max, seed=args.seed,
                      sensor=args.sensor, psf_sigma_px=args.psf_sigma_px, refine=args.refine)
    cfg.validate()
    base_sensor(cfg)  # a bad sensor name fails before any work
    layout(cfg, study_poses(cfg))
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CornersimError(f"--out {out} exists and is not a folder")
    command = "cornersim study pixel-size " + " ".join(sys.argv[sys.argv.index("pixel-size") + 1:]
                                                      if "pixel-size" in sys.argv else [])
    results = pixel_size_study(cfg, log=sys.stderr)
    paths = write_outputs(results, out, command.strip())
    print(markdown(results))
    print(json.dumps({"slopes": results["slopes"], "seconds": round(results["seconds"], 1)},
                     indent=2))
    print("written: " + ", ".join(str(p) for p in paths))
    return 0
