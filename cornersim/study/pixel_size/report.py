"""The pixel-size study's outputs: the explanation, the Markdown report, the plot, the files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cornersim.errors import CornersimError
from cornersim.scoring import METRICS
from cornersim.study.pixel_size.config import RULE_TEXT, RULES

JSON_NAME, MD_NAME, PNG_NAME = "pixel_size.json", "pixel_size.md", "pixel_size.png"


def fmt(v: float | None, digits: int = 3) -> str:
    """``v`` to ``digits`` significant figures, or ``-`` for a missing value."""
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
        f"measured slope {fmt(e['measured_geodesic'])}, bound {fmt(e['crb_geodesic'])}. "
        "Constant photons per mm^2 (A ~ p^2, sigma_n^2 ~ A when shot-limited): error ~ p^0.5; "
        f"measured slope {fmt(ph['measured_geodesic'])}, bound {fmt(ph['crb_geodesic'])} "
        "(read noise, DSNU and quantisation lower the bound's slope where A is small, PRNU "
        "raises it where A is large). Measured slopes exceed the bound's where the solver's "
        "fixed corner exclusions (pixels) cost a larger share of each edge at large pitch; the "
        "noise-free systematic floor (renderer and edge model, a fixed fraction of a pixel, "
        f"slope {fmt(s['noise_free_bias'])}) flattens them where it is not small against the "
        "noise.")


def markdown(results: dict[str, Any], command: str | None = None) -> str:
    """The report: settings, the table, the slopes and their explanation."""
    cfg = results["config"]
    lines = ["# Pixel-size study", ""]
    if command:
        lines += ["```", command, "```", ""]
    if cfg.get("optics") == "diffraction":
        lines += [f"Optics: diffraction-limited telecentric lens, NA {cfg['measure_na']:.4g}, "
                  f"{cfg['illumination']}, {cfg['wavelength_nm']:g} nm, in focus; the bound "
                  "columns are the Cramér–Rao bound through those optics; renderer round trips "
                  f"{cfg['round_trips']}. '±' is the standard error of the RMS "
                  "(sd(e^2) / (2 RMS sqrt N)).", ""]
    lines += [
        f"{cfg['n']} poses (theta <= {cfg['theta_max_deg']:g} deg, seed {cfg['seed']}), "
        f"cube corner l = {cfg['l']:g} mm, n = {cfg['index']:g}, field {cfg['field_mm']:.4g} mm "
        f"square, sensor `{cfg['sensor']}`, PSF "
        + (f"Gaussian {cfg['psf_sigma_px']:g} px" if cfg["psf_sigma_px"] else
           "none (the lens above)" if cfg.get("optics") == "diffraction" else "none (box pixels)")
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
            se = (r.get("rms_se_arcsec") or {}).get("geodesic")
            cells = [fmt(rms[m]) + (f" ± {fmt(se, 2)}" if m == "geodesic" and se else "")
                     for m in METRICS]
            lines.append(
                f"| {e['pixel_mm']:g} | {e['width_px']} | {rule} | {r['bright_electrons']:.4g} "
                f"| {r['n']} | {len(r['failures'])} | "
                + " | ".join(cells) + " | "
                + " | ".join(fmt(crb[m]) for m in ("geodesic", "normal", "theta", "phi",
                                                     "gamma"))
                + f" | {fmt(r['ratio_geodesic'])} | {fmt(e['bias']['rms_arcsec']['geodesic'])} |")
    s = results["slopes"]
    if not results["sizes"]:
        lines += ["", "No measured points (--no-measure): the bounds below only.", ""]
    else:
        lines += ["", "## Log-log slopes of the geodesic error against the pixel pitch", "",
                  "| exposure | pitches fitted (mm) | measured | bound | bound, all pitches "
                  "| expected (shot-limited) |",
                  "| --- | --- | ---: | ---: | ---: | ---: |"]
        for rule in RULES:
            fitted = ", ".join(f"{p:g}" for p in s[rule]["sizes_fitted_mm"]) or "-"
            lines.append(f"| {RULE_TEXT[rule]} | {fitted} | {fmt(s[rule]['measured_geodesic'])} | "
                         f"{fmt(s[rule]['crb_geodesic'])} | "
                         f"{fmt(s[rule]['crb_geodesic_all_sizes'])} | "
                         f"{s[rule]['expected_shot_limited']:g} |")
        lines += ["", f"Noise-free bias slope: {fmt(s['noise_free_bias'])}.", "",
                  results["explanation"], ""]
    if "curves" in results:
        from cornersim.study.pixel_size.figures import diffraction_markdown

        lines += diffraction_markdown(results)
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

    def se(block):
        return (block.get("rms_se_arcsec") or {}).get("geodesic")

    for rule in RULES:
        s = results["slopes"][rule]
        rms = arr([e["rules"][rule]["rms_arcsec"]["geodesic"] for e in results["sizes"]])
        crb = arr([e["rules"][rule]["crb_arcsec"]["geodesic"] for e in results["sizes"]])
        ax.errorbar(x, rms, yerr=arr([se(e["rules"][rule]) for e in results["sizes"]]),
                    fmt="o-", color=colours[rule], capsize=3,
                    label=f"RMS ± s.e., {RULE_TEXT[rule].split(' (')[0]} (slope "
                          f"{fmt(s['measured_geodesic'])})")
        ax.plot(x, crb, "s--", color=colours[rule], mfc="none",
                label=f"CRB (slope {fmt(s['crb_geodesic'])})")
    bias = arr([e["bias"]["rms_arcsec"]["geodesic"] for e in results["sizes"]])
    if np.any(np.isfinite(bias) & (bias > 0)):
        ax.plot(x, bias, "^:", color="grey",
                label=f"noise-free bias (slope {fmt(results['slopes']['noise_free_bias'])})")
    cfg = results["config"]
    if "curves" in results:
        from cornersim.study.pixel_size.figures import measured_key

        c = results["curves"]
        ref = measured_key(c, cfg["measure_na"])
        for rule in RULES:
            ax.plot(c["pixel_mm"], ref[rule], "-", color=colours[rule], lw=0.8, alpha=0.6,
                    label=f"CRB through the optics (NA {ref['na']:.3g}), {c['pixel_mm'][0]:g}-"
                          f"{c['pixel_mm'][-1]:g} mm")
            ax.plot(c["pixel_mm"], c["box"][rule], ":", color=colours[rule], lw=0.8,
                    label="box-pixel CRB (ideal instrument)")
    from cornersim.study.pixel_size.figures import log_axes

    log_axes(ax, np.concatenate([x, results["curves"]["pixel_mm"]]) if "curves" in results
             else x)
    optics = (f", NA {cfg['measure_na']:.3g} {cfg['illumination']}"
              if cfg.get("optics") == "diffraction" else ", ideal optics (box pixels)")
    ax.set(xlabel="pixel pitch in object space (mm)", ylabel="geodesic error (arcsec)",
           title=f"cube corner l = {cfg['l']:g} mm, {cfg['n']} poses{optics}")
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
    if "curves" in results:
        from cornersim.study.pixel_size.figures import (
            CAMERAS_PNG_NAME,
            NA_PNG_NAME,
            plot_cameras,
            plot_curves,
        )

        paths.append(out / NA_PNG_NAME)
        plot_curves(results, paths[-1])
        if results.get("cameras"):
            paths.append(out / CAMERAS_PNG_NAME)
            plot_cameras(results, paths[-1])
    return paths
