"""``cornersim validate``: solve every sample of a dataset and score it against its label.

Scoring follows docs/conventions.md: geodesic error modulo the 120-degree roll, normal error,
and per-angle errors (phi only where the true tilt is at least 1 degree, gamma modulo 120
degrees), all in arcseconds.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from cornersim.atomic import write_text_atomic
from cornersim.dataset import layout
from cornersim.errors import CornersimError
from cornersim.io import read_json
from cornersim.scoring import METRICS, error_stats, record_errors
from solver.conventions import angles_from_rotation
from solver.cube_corner import CubeCorner
from solver.solve import ARCSEC, METHODS, SolveOptions, solve_files

REPORT = "report.md"
ERRORS_CSV = "errors.csv"
PLOTS = ("error_vs_theta.png", "error_map.png", "sigma_vs_error.png")


def load_labels(root: Path) -> list[dict[str, Any]]:
    """Every sample's label, in index order (the dataset must be complete)."""
    info_path = root / layout.DATASET_JSON
    if not info_path.is_file():
        raise CornersimError(f"{root} is not a cornersim dataset (no {layout.DATASET_JSON})")
    n = _sample_count(info_path)
    labels = []
    for i in range(n):
        path = layout.label_path(root, i)
        if not path.is_file():
            raise CornersimError(f"{root} is incomplete: sample {i} has no label "
                                 "(finish it with cornersim generate --resume)")
        labels.append(read_json(path, "label"))
    return labels


def _sample_count(info_path: Path) -> int:
    """``samples`` of a ``dataset.json``; a one-line CornersimError if it is corrupt."""
    samples = read_json(info_path, layout.DATASET_JSON).get("samples")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise CornersimError(f"{layout.DATASET_JSON} {info_path} is corrupt: 'samples' is "
                             f"{samples!r}, not a sample count")
    return samples


#: Standard deviation of the Gaussian closest to the Airy core, in units of lambda N.
AIRY_GAUSSIAN_SIGMA = 0.42


def blur_sigma_px(sensor: dict[str, Any] | None) -> float:
    """The optics blur the solver's edge model should assume for a sensor block, pixels.

    A Gaussian PSF is passed as it is; an Airy PSF as its closest Gaussian,
    ``sigma = 0.42 lambda N`` (converted to pixels with the sensor's pixel pitch).
    """
    params = (sensor or {}).get("parameters", {})
    if params.get("psf") == "gaussian":
        return float(params.get("psf_sigma_px", 0.0))
    if params.get("psf") == "airy":
        sigma_mm = AIRY_GAUSSIAN_SIGMA * params["wavelength_nm"] * 1e-6 * params["f_number"]
        return sigma_mm / params["pixel_pitch_mm"]
    return 0.0


def _options(label: dict[str, Any], method: str) -> SolveOptions:
    cx, cy = label["image_center_mm"]
    return SolveOptions(pixel_mm=label["pixel_mm"], center_x=cx, center_y=cy,
                        cube=CubeCorner(label["l_mm"], label["n"]), method=method,
                        blur_sigma_px=blur_sigma_px(label.get("sensor")))


def score(labels: list[dict[str, Any]], records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per-sample error rows (arcsec; None where the solve failed)."""
    rows = []
    for label, rec in zip(labels, records, strict=True):
        R_true = np.asarray(label["R"], float)
        phi_t, theta_t, gamma_t = angles_from_rotation(R_true)
        row: dict[str, Any] = {
            "index": label["sample"]["index"], "image": label["sample"]["image"],
            "status": rec["status"], "error": rec["error"] or "",
            "phi_true_deg": float(np.rad2deg(phi_t)), "theta_true_deg": float(np.rad2deg(theta_t)),
            "gamma_true_deg": float(np.rad2deg(gamma_t)),
        }
        for m in METRICS:
            row[f"{m}_arcsec"] = None
        for k in ("phi", "theta", "gamma"):
            row[f"sigma_{k}_arcsec"] = rec["sigma_arcsec"][k] if rec["status"] == "ok" else None
        row["residual_px"] = rec["residual_px"]
        if rec["status"] == "ok":
            for m, err in record_errors(R_true, rec).items():
                v = err * ARCSEC
                row[f"{m}_arcsec"] = None if np.isnan(v) else v
        rows.append(row)
    return rows


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """RMS, 95th percentile and maximum of each |error| (arcsec), and the failures."""
    out: dict[str, Any] = {"samples": len(rows)}
    for m in METRICS:
        out[m] = error_stats([r[f"{m}_arcsec"] for r in rows if r[f"{m}_arcsec"] is not None])
    failed = [r for r in rows if r["status"] != "ok"]
    out["failures"] = [{"index": r["index"], "image": r["image"], "error": r["error"]}
                       for r in failed]
    return out


def table(summary: dict[str, Any]) -> str:
    """The summary as a fixed-width text table (Markdown-compatible)."""
    lines = ["| error (arcsec) | RMS | p95 | max | n |", "| --- | ---: | ---: | ---: | ---: |"]
    for m in METRICS:
        s = summary[m]
        if s is None:
            lines.append(f"| {m} | - | - | - | 0 |")
        else:
            lines.append(f"| {m} | {s['rms']:.4f} | {s['p95']:.4f} | {s['max']:.4f} | "
                         f"{s['count']} |")
    fails = summary["failures"]
    lines.append("")
    lines.append(f"failures: {len(fails)} of {summary['samples']}")
    lines += [f"- sample {f['index']} ({f['image']}): {f['error']}" for f in fails]
    return "\n".join(lines)


def _plots(root: Path, rows: list[dict[str, Any]]) -> None:
    from cornersim.study.plotting import new_figure, save_figure

    ok = [r for r in rows if r["status"] == "ok"]
    theta = np.array([r["theta_true_deg"] for r in ok])
    phi = np.array([r["phi_true_deg"] for r in ok])
    geo = np.array([r["geodesic_arcsec"] for r in ok])

    fig = new_figure()
    ax = fig.add_subplot()
    ax.plot(theta, geo, "o", ms=4)
    ax.set(xlabel="true theta (deg)", ylabel="geodesic error (arcsec)", title="error vs tilt")
    save_figure(fig, root / PLOTS[0])

    fig = new_figure()
    ax = fig.add_subplot()
    sc = ax.scatter(phi, theta, c=geo, s=30, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="geodesic error (arcsec)")
    ax.set(xlabel="true phi (deg)", ylabel="true theta (deg)", title="error over (phi, theta)")
    save_figure(fig, root / PLOTS[1])

    fig = new_figure()
    ax = fig.add_subplot()
    for k, marker in (("theta", "o"), ("phi", "s"), ("gamma", "^")):
        pairs = [(r[f"sigma_{k}_arcsec"], abs(r[f"{k}_arcsec"])) for r in ok
                 if r[f"sigma_{k}_arcsec"] is not None and r[f"{k}_arcsec"] is not None]
        if pairs:
            s, e = np.array(pairs).T
            ax.loglog(s, np.maximum(e, 1e-6), marker, ms=4, label=k, linestyle="none")
    lim = ax.get_xlim()
    ax.loglog(lim, lim, "k--", lw=1, label="|error| = sigma")
    ax.set(xlabel="estimated sigma (arcsec)", ylabel="|actual error| (arcsec)",
           title="estimated sigma vs actual error")
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())  # decade labels only: minor ones overlap
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.legend()
    save_figure(fig, root / PLOTS[2])


def validate(root: str | Path, method: str = "lsq") -> dict[str, Any]:
    """Solve and score every sample of the dataset in ``root``; write the report files.

    Returns
    -------
    dict
        The summary (RMS, p95, max per metric; failures), as also written to ``report.md``.
    """
    if method not in METHODS:
        raise CornersimError(f"--method must be one of {', '.join(METHODS)}, got {method!r}")
    root = Path(root)
    labels = load_labels(root)
    records: list[dict[str, Any] | None] = [None] * len(labels)
    groups: dict[str, list[int]] = {}
    for i, label in enumerate(labels):
        key = json.dumps([label["pixel_mm"], label["image_center_mm"], label["l_mm"],
                          label["n"], blur_sigma_px(label.get("sensor"))])
        groups.setdefault(key, []).append(i)
    for members in groups.values():
        opts = _options(labels[members[0]], method)
        paths = [root / labels[i]["sample"]["image"] for i in members]
        for i, rec in zip(members, solve_files(paths, opts), strict=True):
            records[i] = rec
    rows = score(labels, records)
    summary = summarize(rows)
    summary["method"] = method
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(root / ERRORS_CSV, buf.getvalue())
    _plots(root, rows)
    report = [f"# Validation of {root.name} ({method})", "",
              f"{len(rows)} samples solved with `--method {method}` and scored against their "
              "labels (docs/conventions.md).", "", table(summary), "",
              f"Per-sample errors: `{ERRORS_CSV}`. Plots: "
              + ", ".join(f"`{p}`" for p in PLOTS) + "."]
    write_text_atomic(root / REPORT, "\n".join(report) + "\n")
    return summary
