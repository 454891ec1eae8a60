"""The tolerance study's outputs: CSV, Markdown table, JSON summary, one plot per imperfection."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from cornersim.atomic import write_text_atomic
from cornersim.study.plotting import new_figure, save_figure
from cornersim.study.tolerance.config import imperfections
from cornersim.study.tolerance.run import COLUMNS

CSV_NAME, MD_NAME, JSON_NAME = "tolerance.csv", "tolerance.md", "tolerance.json"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "" if v is None else str(v)


def markdown(results: dict[str, Any]) -> str:
    """The table: one line per imperfection, magnitude, tilt and method (arcsec)."""
    head = ("imperfection", "magnitude", "unit", "theta (deg)", "source", "method",
            "geodesic (\")",
            "phi (\")", "theta (\")", "gamma (\")", "status")
    keys = ("imperfection", "magnitude", "unit", "theta_deg", "source", "method",
            "geodesic_arcsec",
            "phi_arcsec", "theta_arcsec", "gamma_arcsec", "status")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results["rows"]:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |")
    return "\n".join(lines) + "\n"


def _csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(r.get(k)) for k in COLUMNS})
    return buf.getvalue()


def _plot(results: dict[str, Any], imp, path: Path) -> None:
    fig = new_figure(6.4, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    thetas = sorted({r["theta_deg"] for r in results["rows"]})
    styles = {("lines", "lsq"): "-o", ("lines", "paper"): "--s", ("image", "lsq"): ":^",
              ("image", "paper"): ":v"}
    for (source, method), style in styles.items():
        for th in thetas:
            pts = [(r["magnitude"], r["geodesic_arcsec"]) for r in results["rows"]
                   if r["imperfection"] == imp.name and r["method"] == method
                   and r["source"] == source and r["theta_deg"] == th and r["status"] == "ok"]
            if pts:
                x, y = zip(*sorted(pts), strict=True)
                ax.plot(x, y, style, label=f"{method} ({source}), theta {th:g} deg")
    ax.set_xlabel(f"{imp.label} ({imp.unit})")
    ax.set_ylabel("geodesic bias (arcsec)")
    ax.set_title(f"Bias against {imp.label}")
    ax.grid(True, alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7)
    save_figure(fig, path)


def write_outputs(results: dict[str, Any], out: Path, command: str) -> list[Path]:
    """Write CSV, Markdown, JSON and the plots into ``out`` (each file atomically)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, text in ((CSV_NAME, _csv_text(results["rows"])),
                       (MD_NAME, f"Command: `{command}`\n\n" + markdown(results)),
                       (JSON_NAME, json.dumps(dict(results, command=command), indent=1) + "\n")):
        p = out / name
        write_text_atomic(p, text)
        paths.append(p)
    present = {r["imperfection"] for r in results["rows"]}
    for imp in imperfections():
        if imp.name in present:
            p = out / f"tolerance_{imp.name}.png"
            _plot(results, imp, p)
            paths.append(p)
    return paths
