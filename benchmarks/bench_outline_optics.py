"""Benchmark: round- and hex-cut corners rendered through the default optics, solved by the
outline fit through the same optics, against its Cramér-Rao bound (solver.crb_cut).

Run: ``PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_outline_optics.py [--round 8]
[--hex 4] [--seed 2026] [--apex-max 0] [--keep DIR] [--json]``.

Each pose draws (numpy Generator from ``SeedSequence(seed)``) ``theta`` uniform in 2-30 deg,
``phi`` uniform in [0, 360) deg, ``gamma`` in [-60, 60), of a solid corner ``l = 4 mm``,
``n = 1.51``,
cut round or hex (``--diameter 5``), apex on the axis by default; with ``--apex-max MM`` the
apex ``(tx, ty)`` is uniform in a disc of that radius (a second stream,
``SeedSequence([seed, 1])``, so that the poses are those of the on-axis run). It is rendered
by the real CLI with the default optics (incoherent, NA = sin 0.5 deg, 632.8 nm, defocus
across the face):

    cornersim render --phi P --theta T --gamma G --l 4 --cut CUT --diameter 5
        --tx TX --ty TY --width 256 --height 256 --pixel-size 0.03 --out IMG.exr

Camera (as benchmarks/bench_independent_otf.py): ``3000 e-`` per unit of irradiance, a bias
of 100 e-, Poisson shot noise on both, 5 e- RMS read noise, 1 DN/e-, rounded and clipped to 12
bits, written as a 16-bit PNG beside the render (its label is the PNG's sidecar too); solved by

    python -m solver solve IMG.png

(``lsq``, free apex; the label gives the pixel size, the corner and the optics). The bound is
:func:`solver.crb_cut.crb_cut` through the label's optics with the same light (the bright
level ``A`` of the noise-free render, by least squares against the model's unit image), the
bias's shot noise, read noise, the quantisation step and the free apex, at the true apex.
Reported per pose: the errors of phi, theta (and gamma for hex) against the truth, in arcsec,
beside the bound's sigmas, and the fitted apex's error (mm) and z-scores; then per angle the
RMS over poses of error / bound.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import cv2
import numpy as np

from solver.conventions import rotation_matrix
from solver.crb_cut import crb_cut
from solver.image_io import read_image
from solver.optics import OpticalSystem
from solver.outline.optics import OpticsFrame
from solver.pixel_grid import PixelGrid
from solver.sidecar import cube_of, label_values

ARCSEC = 180.0 / np.pi * 3600.0
E_PER_UNIT = 3000.0
BIAS_E = 100.0
READ_E = 5.0
FULL_SCALE_DN = 4095


def draw_poses(n_round: int, n_hex: int, seed: int, apex_max_mm: float = 0.0) -> list[dict]:
    """The poses: ``n_round`` round cuts, then ``n_hex`` hex cuts; apex ``tx``, ``ty`` (mm)
    uniform in a disc of radius ``apex_max_mm`` (its own stream: the angles do not depend on
    it)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    rng_t = np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, 1])))
    out = []
    for i in range(n_round + n_hex):
        r, a = apex_max_mm * np.sqrt(rng_t.uniform()), rng_t.uniform(0, 2 * np.pi)
        out.append({"cut": "round" if i < n_round else "hex",
                    "theta": float(rng.uniform(2.0, 30.0)), "phi": float(rng.uniform(0, 360)),
                    "gamma": float(rng.uniform(-60, 60)), "noise_seed": int(rng.integers(2**31)),
                    "tx": float(r * np.cos(a)), "ty": float(r * np.sin(a))})
    return out


def render(pose: dict, path: str) -> None:
    cmd = [sys.executable, "-m", "cornersim", "render", "--phi", str(pose["phi"]), "--theta",
           str(pose["theta"]), "--gamma", str(pose["gamma"]), "--l", "4", "--cut", pose["cut"],
           "--diameter", "5", "--tx", repr(pose.get("tx", 0.0)), "--ty", repr(pose.get("ty", 0.0)),
           "--width", "256", "--height", "256", "--pixel-size", "0.03",
           "--out", path]
    subprocess.run(cmd, check=True, capture_output=True)


def wrap_deg(a: float, period: float = 360.0) -> float:
    return float((a + period / 2) % period - period / 2)


def one(pose: dict, work: str) -> dict:
    exr = os.path.join(work, f"{pose['cut']}_{pose['noise_seed']}.exr")
    render(pose, exr)
    label_path = exr[:-4] + ".json"
    label = json.load(open(label_path))
    clean = read_image(exr).pixels.astype(float)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(pose["noise_seed"])))
    e = rng.poisson(E_PER_UNIT * np.maximum(clean, 0.0) + BIAS_E) + rng.normal(0, READ_E,
                                                                                clean.shape)
    dn = np.clip(np.round(e), 0, FULL_SCALE_DN).astype(np.uint16)
    png = exr[:-4] + ".png"
    cv2.imwrite(png, dn)
    out = subprocess.run([sys.executable, "-m", "solver", "solve", png], capture_output=True,
                         text=True, check=False)
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    vals = label_values(label)
    cube = cube_of(vals)
    system = OpticalSystem(**vals["optics"])
    grid = PixelGrid(label["width"], label["height"], label["pixel_mm"],
                     *label["image_center_mm"])
    R = rotation_matrix(*np.deg2rad([pose["phi"], pose["theta"], pose["gamma"]]))
    t = np.array([pose.get("tx", 0.0), pose.get("ty", 0.0)])
    u = OpticsFrame(grid, cube, system, R, t).unit_image(R, t)
    A = float(np.linalg.lstsq(np.stack([u.ravel(), np.ones(u.size)], -1), clean.ravel(),
                              rcond=None)[0][0])
    b = crb_cut(R, grid, E_PER_UNIT * A, cube, dark_e=BIAS_E, read_noise_e=READ_E,
                quant_step_e=1.0, t_xy=t, free_translation=True, system=system)
    names = ("phi", "theta", "gamma")
    row = {**pose, "status": rec["status"], "error": rec.get("error"), "note": rec.get("note"),
           "bound_arcsec": {k: float(v * ARCSEC) for k, v in zip(names, b.sigma, strict=True)
                            if np.isfinite(v)}}
    if rec["status"] == "ok":
        err = {"phi": wrap_deg(rec["phi_deg"] - pose["phi"]) * 3600.0,
               "theta": (rec["theta_deg"] - pose["theta"]) * 3600.0}
        if rec["gamma_deg"] is not None:  # hex: modulo 60 without bands
            err["gamma"] = wrap_deg(rec["gamma_deg"] - pose["gamma"], 60.0) * 3600.0
        row["error_arcsec"] = err
        row["sigma_arcsec"] = rec["sigma_arcsec"]
        if rec.get("apex_mm") is not None:
            d = np.array(rec["apex_mm"][:2]) - t
            row["apex_err_mm"] = float(np.hypot(*d))
            row["apex_z"] = (d / np.array(rec["apex_sigma_mm"][:2])).tolist()
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--round", type=int, default=8)
    ap.add_argument("--hex", type=int, default=4)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--apex-max", type=float, default=0.0,
                    help="apex offsets uniform in a disc of this radius, mm (default 0)")
    ap.add_argument("--keep", default=None, help="keep the images in this folder")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    if not 0.0 <= a.apex_max <= 0.3:
        ap.error("--apex-max must be in [0, 0.3] mm (the 5 mm cut in the l = 4 mm face)")
    work = a.keep or tempfile.mkdtemp(prefix="bench_outline_optics_")
    os.makedirs(work, exist_ok=True)
    rows = []
    for pose in draw_poses(a.round, a.hex, a.seed, a.apex_max):
        r = one(pose, work)
        rows.append(r)
        if not a.json:
            err = r.get("error_arcsec", {})
            print(f"{r['cut']:5s} theta {r['theta']:5.2f} phi {r['phi']:6.1f} "
                  f"gamma {r['gamma']:6.1f}  {r['status']}  " + "  ".join(
                      f"{k} {err.get(k, float('nan')):+.3f}/{v:.3f}"
                      for k, v in r["bound_arcsec"].items())
                  + (f"  apex {r['tx']:+.3f},{r['ty']:+.3f} mm err {r['apex_err_mm']:.1e}"
                     if "apex_err_mm" in r else ""), flush=True)
    summary = {}
    for cut in ("round", "hex"):
        ok = [r for r in rows if r["cut"] == cut and r["status"] == "ok"]
        summary[cut] = {"solved": len(ok), "of": sum(r["cut"] == cut for r in rows)}
        for k in ("phi", "theta", "gamma"):
            z = [r["error_arcsec"][k] / r["bound_arcsec"][k] for r in ok
                 if k in r["error_arcsec"] and k in r["bound_arcsec"]]
            if z:
                summary[cut][f"rms_error_over_bound_{k}"] = float(np.sqrt(np.mean(np.square(z))))
                summary[cut][f"max_abs_error_over_bound_{k}"] = float(np.max(np.abs(z)))
        z = np.array([r["apex_z"] for r in ok if "apex_z" in r]).ravel()
        if z.size:
            summary[cut]["apex_z_rms"] = float(np.sqrt(np.mean(z**2)))
            summary[cut]["max_apex_error_mm"] = max(r["apex_err_mm"] for r in ok
                                                    if "apex_err_mm" in r)
        summary[cut]["errors"] = sorted({r["error"] for r in rows
                                         if r["cut"] == cut and r["error"]})
        summary[cut]["notes"] = sorted({r["note"] for r in rows if r["cut"] == cut and r["note"]})
    if a.json:
        print(json.dumps({"rows": rows, "summary": summary}))
    else:
        print(json.dumps(summary))
    if a.keep is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
