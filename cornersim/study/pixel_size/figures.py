"""The diffraction outputs of the pixel-size study: the bound-curve and camera plots and their
Markdown section (:mod:`cornersim.study.pixel_size.diffraction` computes them)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

#: File names of the two diffraction figures.
NA_PNG_NAME, CAMERAS_PNG_NAME = "pixel_size_na.png", "pixel_size_cameras.png"
#: What each curve is, for legends and tables.
CURVE_TEXT = {
    "photons_per_mm2_shot": "constant photons per mm^2, shot noise only",
    "photons_per_mm2": "constant photons per mm^2, sensor noise",
    "electrons_per_pixel": "constant electrons per pixel, sensor noise",
}


def _g(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def measured_key(curves: dict[str, Any], na: float) -> dict[str, Any]:
    """The curve entry of ``na`` (the measured NA is always among them)."""
    return min(curves["na"], key=lambda e: abs(e["na"] - na))


def floors_of(curves: dict[str, Any], na: float) -> dict[str, Any]:
    """The floors of the NA nearest ``na``."""
    return curves["floors"][f"{measured_key(curves, na)['na']:.6g}"]


def diffraction_markdown(results: dict[str, Any]) -> list[str]:
    """Markdown lines: the bound curves, their floors and the camera sweep."""
    cfg, curves = results["config"], results["curves"]
    sizes = curves["pixel_mm"]
    lines = [
        "## Bound curves through the optics", "",
        f"Cramér–Rao bound (RMS over {cfg['bound_n']} poses, geodesic, arcsec) of the image "
        f"through a diffraction-limited telecentric lens ({cfg['illumination']}, "
        f"{cfg['wavelength_nm']:g} nm, in focus) beside the box-pixel bound of the ideal "
        f"instrument. Constant photons per mm^2: the reference is "
        f"{curves['reference_pitch_mm']:g} mm, where a lit pixel gets the sensor preset's "
        "photons.", ""]
    for curve, text in CURVE_TEXT.items():
        lines += [f"### {text}", "",
                  "| pixel (mm) | box pixels | " + " | ".join(
                      f"NA {e['na']:.3g} (λ/NA {e['lambda_over_na_mm']:.3g} mm)"
                      for e in curves["na"]) + " |",
                  "| ---: | ---: | " + " | ".join("---:" for _ in curves["na"]) + " |"]
        for i, p in enumerate(sizes):
            lines.append(f"| {p:g} | {_g(curves['box'][curve][i])} | "
                         + " | ".join(_g(e[curve][i]) for e in curves["na"]) + " |")
        lines.append("")
    lines += ["### Floors (constant photons per mm^2)", "",
              "| NA | curve | floor (arcsec) | at pitch (mm) | pitch within 10 % (mm) "
              "| that pitch x NA / λ |", "| ---: | --- | ---: | ---: | ---: | ---: |"]
    for e in curves["na"]:
        for curve, f in curves["floors"][f"{e['na']:.6g}"].items():
            within = f["pitch_within_mm"]
            lines.append(
                f"| {e['na']:.4g} | {CURVE_TEXT[curve]} | {_g(f['floor_arcsec'])} | "
                f"{f['floor_pitch_mm']:g}{' (smallest computed)' if f['floor_at_smallest'] else ''}"
                f" | {'beyond the range' if within is None else _g(within)} | "
                f"{'-' if within is None else _g(within / e['lambda_over_na_mm'])} |")
    lines.append("")
    if results.get("cameras"):
        lines += ["## Datasheet cameras", "",
                  f"Representative values of each sensor class, not vendor claims; object-side "
                  f"NA {cfg['measure_na']:.4g}. 'well': a lit pixel filled to 70 % of the full "
                  "well; 'scene': the default preset's photons per mm^2 (its photons at 0.02 mm) "
                  "with the camera's QE, capped there. Bounds in arcsec (geodesic, RMS over the "
                  "poses), through the optics and with box pixels.", "",
                  "| # | camera | pitch (um) | full well (e-) | read (e-) | bits | m | pixel (mm) "
                  "| well: optics | well: box | scene e- | scene: optics | scene: box |",
                  "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
                  "| ---: | ---: |"]
        for r in results["cameras"]:
            c = r["camera"]
            lines.append(
                f"| {r['number']} | {c['name']} | {c['pitch_um']:g} | {c['full_well_e']:g} | "
                f"{c['read_e']:g} | {c['bits']} | {r['magnification']:g} | {r['pixel_mm']:.4g} "
                f"| {_g(r['well']['optics_arcsec'])} | {_g(r['well']['box_arcsec'])} | "
                f"{r['scene']['lit_e']:.4g} | {_g(r['scene']['optics_arcsec'])} | "
                f"{_g(r['scene']['box_arcsec'])} |")
        lines.append("")
    return lines


def log_axes(ax: Any, x: Any = None) -> None:
    """Log-log axes; the pitch axis labelled at 1-2-4 values within ``x`` (the minor
    labels matplotlib draws overlap)."""
    from matplotlib.ticker import NullFormatter

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_minor_formatter(NullFormatter())
    if x is not None and len(x):
        lo, hi = float(np.min(x)), float(np.max(x))
        ticks = [k * 10.0 ** e for e in range(-5, 2) for k in (1, 2, 4)
                 if lo * 0.999 <= k * 10.0 ** e <= hi * 1.001]
        if ticks:
            ax.set_xticks(ticks)
            ax.set_xticklabels([f"{t:g}" for t in ticks])


def _mark_within(ax: Any, curves: dict[str, Any], na: float, curve: str, colour: str) -> None:
    f = floors_of(curves, na)[curve]
    ax.axhline(f["floor_arcsec"] * 1.1, color=colour, lw=0.6, ls=":")
    if f["pitch_within_mm"] is not None:
        ax.axvline(f["pitch_within_mm"], color=colour, lw=0.8, ls=":",
                   label=f"within 10 % of the floor: p <= {f['pitch_within_mm']:.3g} mm")


def plot_curves(results: dict[str, Any], path: str | Path) -> None:
    """Two panels of bound against pitch, one line per NA and the box-pixel bound: constant
    photons per mm^2 (with and without the sensor's noise) and constant electrons per pixel."""
    from cornersim.study.plotting import new_figure, save_figure

    curves, cfg = results["curves"], results["config"]
    x = np.array(curves["pixel_mm"])
    fig = new_figure(12.0, 5.0)
    axes = fig.subplots(1, 2)
    colours = [f"C{k}" for k in range(len(curves["na"]))]
    for ax, rule in zip(axes, ("photons_per_mm2", "electrons_per_pixel"), strict=True):
        ax.plot(x, curves["box"][rule], "k-", lw=2, label="box pixels (ideal instrument)")
        # (The box pixels' shot-noise-only bound is left out: with no read noise a barely lit
        # pixel next to a sharp edge carries unbounded information, so that curve jumps with
        # the pixel phase; it is in the tables.)
        for e, col in zip(curves["na"], colours, strict=True):
            ax.plot(x, e[rule], "o-", color=col, ms=3,
                    label=f"NA {e['na']:.3g} (λ/NA = {e['lambda_over_na_mm']:.3g} mm)")
            if rule == "photons_per_mm2":
                ax.plot(x, e["photons_per_mm2_shot"], "--", color=col, lw=1)
        if rule == "photons_per_mm2":
            k = [e["na"] for e in curves["na"]].index(measured_key(curves,
                                                                   cfg["measure_na"])["na"])
            _mark_within(ax, curves, cfg["measure_na"], "photons_per_mm2_shot", colours[k])
        log_axes(ax, x)
        ax.set(xlabel="pixel pitch in object space (mm)", ylabel="CRB, geodesic (arcsec)",
               title=CURVE_TEXT[rule].split(",")[0]
               + (" (dashed: shot noise only)" if rule == "photons_per_mm2" else ""))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Cramér-Rao bound through diffraction-limited optics: l = {cfg['l']:g} mm, "
                 f"{cfg['bound_n']} poses, {cfg['illumination']} {cfg['wavelength_nm']:g} nm",
                 fontsize=10)
    save_figure(fig, path)


def plot_cameras(results: dict[str, Any], path: str | Path) -> None:
    """Bound of each datasheet camera against its object pitch (one line across the
    magnifications), both exposures, beside the measured-NA bound curve."""
    from cornersim.study.plotting import new_figure, save_figure

    cfg, curves = results["config"], results["curves"]
    fig = new_figure(7.5, 5.0)
    ax = fig.add_subplot()
    ref = measured_key(curves, cfg["measure_na"])
    ax.plot(curves["pixel_mm"], ref["photons_per_mm2"], "k-", lw=1, alpha=0.5,
            label=f"study sensor, constant photons per mm^2, NA {ref['na']:.3g}")
    numbers = sorted({r["number"] for r in results["cameras"]})
    for k, number in enumerate(numbers):
        rows = [r for r in results["cameras"] if r["number"] == number]
        x = [r["pixel_mm"] for r in rows]
        ax.plot(x, [r["well"]["optics_arcsec"] for r in rows], "o-", color=f"C{k}", ms=4,
                label=f"{number}: {rows[0]['camera']['name']} (well)")
        ax.plot(x, [r["scene"]["optics_arcsec"] for r in rows], "s--", color=f"C{k}", ms=3,
                mfc="none")
        for r in rows:
            ax.annotate(f"{r['magnification']:g}x", (r["pixel_mm"], r["well"]["optics_arcsec"]),
                        fontsize=6, textcoords="offset points", xytext=(3, 3))
    log_axes(ax, [r["pixel_mm"] for r in results["cameras"]])
    ax.set(xlabel="object pitch = sensor pitch / magnification (mm)",
           ylabel="CRB through the optics, geodesic (arcsec)",
           title=f"datasheet cameras (representative), NA {cfg['measure_na']:.3g}, "
                 f"l = {cfg['l']:g} mm (dashed: scene light)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    save_figure(fig, path)
