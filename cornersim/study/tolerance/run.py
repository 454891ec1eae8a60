"""The tolerance study's loop: every imperfection, magnitude, pose and solver."""

from __future__ import annotations

import time
from typing import Any, TextIO

import numpy as np

from cornersim.study.tolerance.bias import errors_arcsec, measure, solve_lsq, solve_seed
from cornersim.study.tolerance.config import ToleranceConfig
from cornersim.study.tolerance.image import solve_image
from solver.conventions import rotation_matrix
from solver.errors import SolverError

#: The solvers compared, by their ``--method`` names.
METHODS = {"lsq": solve_lsq, "paper": solve_seed}
#: Columns of the table, in order.
COLUMNS = ("imperfection", "unit", "magnitude", "theta_deg", "source", "method", "lines", "status",
           "geodesic_arcsec", "phi_arcsec", "theta_arcsec", "gamma_arcsec")


def _row(cfg: ToleranceConfig, imp, m: float, pose: tuple[float, float, float]) -> list[dict]:
    R = rotation_matrix(*np.deg2rad(pose))
    true, assumed = imp.true(m, cfg.l, cfg.n), imp.assumed(m, cfg.l, cfg.n)
    base = {"imperfection": imp.name, "unit": imp.unit, "magnitude": m, "theta_deg": pose[1],
            "source": "lines"}
    try:
        lines = measure(R, true, cfg.defocus_mm, cfg.acceptance_deg)
        ref_lines = None if imp.reference is None else measure(
            R, imp.reference(m, cfg.l, cfg.n), cfg.defocus_mm, cfg.acceptance_deg)
    except SolverError as exc:
        return [dict(base, method=k, lines=0, status=f"no image: {exc}") for k in METHODS]
    out = []
    for name, solve in METHODS.items():
        row = dict(base, method=name, lines=len(lines.angle))
        R_est = solve(lines, assumed)
        R_ref = R if ref_lines is None else solve(ref_lines, assumed)
        if R_est is None or R_ref is None:
            row["status"] = ("fails: needs a hexagon" if name == "paper" and len(lines.angle) != 6
                             else f"fails ({len(lines.angle)} lines)")
        else:
            row["status"] = "ok"
            for k, v in errors_arcsec(R_ref, R_est).items():
                row[f"{k}_arcsec"] = v
        out.append(row)
    if cfg.images:
        out.extend(_image_rows(cfg, imp, m, R, base, lines.angle.size))
    return out


def _image_rows(cfg: ToleranceConfig, imp, m: float, R, base: dict, n_lines: int) -> list[dict]:
    """Rows of the rasterised exact image solved by the full solver (:mod:`.image`)."""
    true, assumed = imp.true(m, cfg.l, cfg.n), imp.assumed(m, cfg.l, cfg.n)
    rows = []
    for name in METHODS:
        row = dict(base, source="image", method=name, lines=n_lines)
        if any(v != 0.0 for v in true.dihedral_errors_arcsec):
            row["status"] = "n/a: sub-beam images need the renderer"
            rows.append(row)
            continue
        R_est, why = solve_image(R, true, assumed, name)
        R_ref = R
        if imp.reference is not None and R_est is not None:
            R_ref, why = solve_image(R, imp.reference(m, cfg.l, cfg.n), assumed, name)
        if R_est is None or R_ref is None:
            row["status"] = f"fails: {why}"
        else:
            row["status"] = "ok"
            for k, v in errors_arcsec(R_ref, R_est).items():
                row[f"{k}_arcsec"] = v
        rows.append(row)
    return rows


def tolerance_study(cfg: ToleranceConfig, log: TextIO | None = None) -> dict[str, Any]:
    """Run the study; returns ``{"rows": [...], "config": {...}, "seconds": s}``."""
    cfg.validate()
    t0 = time.perf_counter()
    rows: list[dict] = []
    poses = cfg.poses_deg[len(cfg.poses_deg) // 2:][:1] if cfg.quick else cfg.poses_deg
    for imp in cfg.selected():
        for m in (imp.quick if cfg.quick else imp.magnitudes):
            for pose in poses:
                rows.extend(_row(cfg, imp, m, pose))
        if log is not None:
            print(f"tolerance: {imp.name} done ({time.perf_counter() - t0:.1f} s)", file=log)
    return {"rows": rows, "seconds": time.perf_counter() - t0,
            "config": {"l_mm": cfg.l, "n": cfg.n, "poses_deg": [list(p) for p in poses],
                       "defocus_mm": cfg.defocus_mm, "acceptance_deg": cfg.acceptance_deg,
                       "quick": cfg.quick, "images": cfg.images}}


def slopes(rows: list[dict]) -> dict[tuple[str, str, float], float]:
    """Geodesic bias per unit magnitude at the smallest non-zero magnitude, per
    (imperfection, method, theta) (arcsec per unit)."""
    out: dict[tuple[str, str, float], float] = {}
    for r in rows:
        if (r["status"] != "ok" or r["magnitude"] == 0 or r["imperfection"] == "mount"
                or r["source"] != "lines"):
            continue
        key = (r["imperfection"], r["method"], r["theta_deg"])
        if key not in out:
            out[key] = r["geodesic_arcsec"] / r["magnitude"]
    return out
