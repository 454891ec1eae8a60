"""The least-squares solver (free apex, the default) on RENDERED images with the apex off the
axis and polygons cut by the frame, beside the free-apex Cramér–Rao bound.

Run: ``.venv/bin/python benchmarks/bench_lsq_rendered_offaxis.py [--poses N] [--out DIR]
[--optics ideal|diffraction] [--frames whole|cut|both]``.
Prints one JSON object (docs/solver.md, "Free apex and cut polygons on renders"); about 10 s
per pose on the shared 2 cores (ideal optics; about 20 s through the optics).

Images: ``cornersim render --tx --ty --sensor default`` (Mitsuba, ``--optics ideal`` by
default, else ``--optics diffraction``: the render's default optics, incoherent, NA = sin 0.5
deg, 632.8 nm, defocus across the face; the default 12-bit sensor, seed = pose index), l = 3 mm,
n = 1.51, 0.03 mm pixels, 256 x 256 (the
polygon 140-200 px); apex offsets uniform in a disc of radius ``--apex-max`` (0.1 mm);
theta in [3, 40] deg. Every other pose is framed whole, the others with the frame shifted so
that the border cuts off a fifth to a third of the polygon's width (``solve`` then measures
the edges that remain). ``--frames whole`` (or ``cut``) renders and solves only those poses of
the same sequence (``--poses`` counts the poses drawn, so ``--poses 16 --frames whole`` is the 8
whole frames of the full run).
Solved by the real CLI (``python -m solver solve``, label values from the sidecar). Bound:
:func:`solver.crb.image_jacobian` at the label's apex with ``translation=True`` and
:func:`solver.crb.fisher_bound` with ``free_translation=True`` on the same (cut) frame, the
sample's sensor noise (:func:`cornersim.bounds.noise_terms`). With ``--optics diffraction``
the bound is :func:`cornersim.bounds.label_bound` with ``apex=FREE_APEX``: the same free-apex
bound of the label's (cut) frame at the label's apex, through the label's optics (with the
face's defocus, :func:`solver.crb_optics.optics_image_jacobian`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from cornersim.bounds import FREE_APEX, label_bound, lit_level, noise_terms
from cornersim.sensor import SensorParams
from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.crb import fisher_bound, image_jacobian
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.image_io import read_exr
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid

L_MM, PIXEL_MM, SIZE = 3.0, 0.03, 256


def main() -> None:
    """Render, solve, bound; print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=16)
    ap.add_argument("--apex-max", type=float, default=0.1, help="mm")
    ap.add_argument("--out", type=Path, help="keep the renders here (default: a temp dir)")
    ap.add_argument("--optics", choices=("ideal", "diffraction"), default="ideal",
                    help="the render's optics (default ideal, the documented figures)")
    ap.add_argument("--frames", choices=("whole", "cut", "both"), default="both",
                    help="solve only the whole frames, only the cut ones, or both (default)")
    args = ap.parse_args()
    if args.poses < 1:
        ap.error("--poses must be at least 1")
    rng = np.random.default_rng(np.random.SeedSequence([12, 3, 9]))
    tmp = None if args.out else tempfile.TemporaryDirectory()
    out = args.out or Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    cube = CubeCorner(L_MM)
    rows = []
    for k in range(args.poses):
        ang = np.array([rng.uniform(0, 360), rng.uniform(3, 40), rng.uniform(-60, 60)])
        r, a = args.apex_max * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        t = np.array([r * np.cos(a), r * np.sin(a)])
        R = rotation_matrix(*np.deg2rad(ang))
        V = returned_polygon(R, cube, t).vertices
        lo, hi = V.min(0), V.max(0)
        c = (lo + hi) / 2.0
        cut = k % 2 == 1
        if cut:  # shift the frame so its border cuts 20-33 % of the polygon's width off
            axis = int(rng.integers(2))
            sign = rng.choice([-1.0, 1.0])
            frac = rng.uniform(0.2, 1.0 / 3.0)
            c[axis] += sign * (SIZE * PIXEL_MM / 2 - (0.5 - frac) * (hi[axis] - lo[axis]))
        c = np.round(c / PIXEL_MM) * PIXEL_MM
        if args.frames != "both" and cut != (args.frames == "cut"):
            continue  # drawn all the same: the poses of a partial run are the full run's
        exr = out / f"{k:03d}.exr"
        num = [repr(float(v)) for v in (*ang, *t, *c)]
        subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", num[0],
                        "--theta", num[1], "--gamma", num[2], "--l", repr(L_MM), "--tx", num[3],
                        "--ty", num[4], "--pixel-size", repr(PIXEL_MM), "--width", str(SIZE),
                        "--height", str(SIZE), "--center-x", num[5], "--center-y", num[6],
                        "--optics", args.optics, "--sensor", "default", "--seed", str(k), "--out",
                        str(exr)],
                       check=True, capture_output=True)
        label = json.loads(exr.with_suffix(".json").read_text())
        level = lit_level(read_exr(exr))
        if args.optics == "diffraction":  # the label's frame, apex and optics
            crb_rad = label_bound(label, level, apex=FREE_APEX)["sigma"]["geodesic"]
        else:
            grid = PixelGrid(SIZE, SIZE, PIXEL_MM, float(c[0]), float(c[1]))
            jac = image_jacobian(R, grid, cube, t_xy=t, translation=True)
            bright = level * float(label["sensor"]["electrons_at_unit_irradiance"])
            noise = noise_terms(SensorParams(**label["sensor"]["parameters"]))
            crb_rad = fisher_bound(jac, bright, **noise, free_translation=True).geodesic_rms
        rows.append({"pose": k, "angles_deg": ang.tolist(), "apex_mm": t.tolist(), "cut": cut,
                     "center_mm": c.tolist(), "png": str(exr.with_suffix(".png")), "R": R,
                     "crb_arcsec": crb_rad * ARCSEC_PER_RAD})
    p = subprocess.run([sys.executable, "-m", "solver", "solve", *[r["png"] for r in rows]],
                       capture_output=True, text=True)
    recs = [json.loads(line) for line in p.stdout.splitlines() if line.strip()]
    for row, rec in zip(rows, recs, strict=True):
        row["status"], row["note"] = rec["status"], rec["note"] or rec["error"]
        if rec["status"] == "ok":
            row["err_arcsec"] = geodesic_error(row["R"], np.array(rec["rotation"])) * ARCSEC_PER_RAD
            row["apex_err_mm"] = float(np.hypot(*(np.array(rec["apex_mm"]) - row["apex_mm"])))
            row["apex_z"] = ((np.array(rec["apex_mm"]) - row["apex_mm"])
                             / np.array(rec["apex_sigma_mm"])).tolist()
            row["edges_used"] = rec["edges_used"]
            row["err_over_bound"] = row["err_arcsec"] / row["crb_arcsec"]
        else:
            row["err_arcsec"] = np.nan

    def group(cut: bool) -> dict | None:
        g = [r for r in rows if r["cut"] == cut]
        if not g:
            return None  # not run (--frames)
        e = np.array([r["err_arcsec"] for r in g])
        b = np.array([r["crb_arcsec"] for r in g])
        ok = np.isfinite(e)
        z = np.array([r["apex_z"] for r in g if "apex_z" in r]).ravel()
        solved = bool(ok.any())
        return {"samples": len(g), "failed": int((~ok).sum()),
                "rms_error_arcsec": float(np.sqrt(np.mean(e[ok] ** 2))) if solved else None,
                "rms_bound_arcsec": float(np.sqrt(np.mean(b[ok] ** 2))) if solved else None,
                "rms_over_bound": (float(np.sqrt(np.mean(e[ok] ** 2) / np.mean(b[ok] ** 2)))
                                   if solved else None),
                "max_error_over_bound": float(np.max(e[ok] / b[ok])) if solved else None,
                "apex_z_rms": float(np.sqrt(np.mean(z ** 2))) if z.size else None,
                "max_apex_error_mm": max(r.get("apex_err_mm", 0.0) for r in g),
                "notes": sorted({r["note"] for r in g if r["note"]})}

    result = {"images": f"cornersim render --tx --ty (Mitsuba, {args.optics} optics) + default "
                        "12-bit sensor", "l_mm": L_MM, "pixel_mm": PIXEL_MM, "frame_px": SIZE,
              "apex_max_mm": args.apex_max, "optics": args.optics, "frames": args.frames,
              "whole": group(False), "cut": group(True),
              "per_pose": [{k: v for k, v in r.items() if k not in ("R", "png")} for r in rows]}
    print(json.dumps(result, indent=1))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
