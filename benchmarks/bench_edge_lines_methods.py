"""The three solve methods on the same images of the exact forward model, beside the bound.

Run: ``.venv/bin/python benchmarks/bench_edge_lines_methods.py [--poses N] [--repeats K]``.
Prints one JSON object (docs/solver.md, "Edge lines"). ``--refraction`` prints instead how
far the printed system (1) is from the refraction-corrected one (docs/edge_lines.md).

Images: the exact pixel coverage of the forward model's polygon (solver.raster), l = 12.1 mm,
n = 1.51, 0.02 mm pixels, apex on the axis; sensor: Poisson shot noise on 1e4 e- per fully lit
pixel, 5 e- read noise, 3 e-/DN, black level 64 DN, 12 bits (the solver tests' sensor). Poses:
random hexagons with theta in [5, 35] deg. Each image is solved by ``--method lsq``,
``paper`` and ``edge-lines`` (:func:`solver.solve.solve_array`), and scored by the geodesic
error modulo the 120-degree symmetry; the bound is the Cramér-Rao bound of the same image
model (:func:`solver.crb.crb_image`), RMS over the poses.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.crb import crb_image
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.raster import coverage
from solver.solve import SolveOptions, solve_array

PIXEL_MM = 0.02
BRIGHT_E, READ_E, GAIN, BLACK, FULL = 1.0e4, 5.0, 3.0, 64, 4095
METHODS = ("lsq", "paper", "edge-lines")


def image(R: np.ndarray, cube: CubeCorner, margin_px: int = 20):
    """Exact coverage of the pose's polygon on a grid around it, and the grid."""
    poly = returned_polygon(R, cube)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    centre = np.round((lo + hi) / 2.0 / PIXEL_MM) * PIXEL_MM
    W = int(np.ceil((hi[0] - lo[0]) / PIXEL_MM)) + 2 * margin_px
    H = int(np.ceil((hi[1] - lo[1]) / PIXEL_MM)) + 2 * margin_px
    grid = PixelGrid(W, H, PIXEL_MM, float(centre[0]), float(centre[1]))
    return coverage(poly.vertices, W, H, PIXEL_MM, centre), grid


def sensor(cov: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """12-bit DN image of a coverage map."""
    e = rng.poisson(BRIGHT_E * cov) + rng.normal(0.0, READ_E, cov.shape)
    return np.clip(np.rint(e / GAIN + BLACK), 0, FULL).astype(np.uint16)


def refraction_table(n: float = 1.51, thetas_deg=(0.5, 1, 2, 5, 10, 20, 30, 40, 50)) -> dict:
    """How far the printed system (1) is from the refraction-corrected one, against tilt.

    For each tilt, over azimuths and rolls every 10 deg: the largest difference of the line
    angles (arcsec), and the largest orientation error (arcsec, geodesic) of the printed
    system's closed form fed with a solid corner's lines (refraction ignored), taking the root
    nearest the truth; "no_root" counts poses whose lines have no refraction-free root.
    """
    from solver.conventions import rotation_matrix_batch
    from solver.edge_lines.closed_form import geodesic
    from solver.edge_lines.model import model_line_angles, wrap_line_angle
    from solver.edge_lines.solve import roots_batch

    rows = []
    for t in thetas_deg:
        phi, gam = np.meshgrid(np.arange(0, 360, 10.0), np.arange(-60, 60, 10.0))
        R = rotation_matrix_batch(np.deg2rad(phi.ravel()), np.full(phi.size, np.deg2rad(t)),
                                  np.deg2rad(gam.ravel()))
        a_solid = model_line_angles(R, n)
        diff = np.abs(wrap_line_angle(a_solid - model_line_angles(R, None)))
        roots = roots_batch(a_solid, refraction_free=True)
        err = [geodesic(r.R, Rt).min() if r.exact and len(r.R) else np.nan
               for r, Rt in zip(roots, R, strict=True)]
        rows.append({"theta_deg": t,
                     "max_line_angle_difference_arcsec": float(diff.max() * ARCSEC_PER_RAD),
                     "max_orientation_error_arcsec": float(np.nanmax(err) * ARCSEC_PER_RAD)
                     if np.any(np.isfinite(err)) else None,
                     "no_root": int(np.sum(np.isnan(err)))})
    return {"n": n, "rows": rows}


def main() -> None:
    """Run and print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=4, help="noise realisations per pose")
    ap.add_argument("--refraction", action="store_true",
                    help="print instead the printed-against-corrected table (docs/edge_lines.md)")
    args = ap.parse_args()
    if args.refraction:
        print(json.dumps(refraction_table(), indent=1))
        return
    rng = np.random.default_rng(np.random.SeedSequence([12, 4]))
    cube = CubeCorner()
    errors = {m: [] for m in METHODS}
    noiseless = {m: [] for m in METHODS}
    bounds, poses = [], []
    while len(poses) < args.poses:
        angles = np.array([rng.uniform(0, 360), rng.uniform(5, 35), rng.uniform(-60, 60)])
        R = rotation_matrix(*np.deg2rad(angles))
        if returned_polygon(R, cube).n_edges != 6:
            continue
        poses.append(angles.tolist())
        cov, grid = image(R, cube)
        bounds.append(crb_image(R, grid, BRIGHT_E, cube, read_noise_e=READ_E,
                                quant_step_e=GAIN).geodesic_rms)
        opts = {m: SolveOptions(pixel_mm=PIXEL_MM, center_x=grid.center_x,
                                center_y=grid.center_y, cube=cube, method=m) for m in METHODS}
        for m in METHODS:
            rec = solve_array(cov, opts[m], quantization_step=0.0)
            noiseless[m].append(geodesic_error(R, np.array(rec["rotation"])) if rec["status"]
                                == "ok" else np.nan)
        for _ in range(args.repeats):
            img = sensor(cov, rng)
            for m in METHODS:
                rec = solve_array(img, opts[m], quantization_step=1.0)
                errors[m].append(geodesic_error(R, np.array(rec["rotation"]))
                                 if rec["status"] == "ok" else np.nan)
    rms = {m: float(np.sqrt(np.nanmean(np.square(errors[m]))) * ARCSEC_PER_RAD)
           for m in METHODS}
    out = {
        "images": "exact forward-model coverage + 12-bit sensor noise (not rendered)",
        "poses_deg": poses,
        "repeats": args.repeats,
        "rms_geodesic_arcsec": rms,
        "max_geodesic_arcsec": {m: float(np.nanmax(errors[m]) * ARCSEC_PER_RAD)
                                for m in METHODS},
        "failed": {m: int(np.sum(np.isnan(errors[m]))) for m in METHODS},
        "noise_free_max_arcsec": {m: float(np.nanmax(noiseless[m]) * ARCSEC_PER_RAD)
                                  for m in METHODS},
        "crb_geodesic_rms_arcsec": float(np.sqrt(np.mean(np.square(bounds))) * ARCSEC_PER_RAD),
        "rms_over_bound": {m: rms[m] / (np.sqrt(np.mean(np.square(bounds))) * ARCSEC_PER_RAD)
                           for m in METHODS},
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
