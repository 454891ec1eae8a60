"""The solve methods on the same images of a chamfered corner, each beside the bound.

Run: ``.venv/bin/python benchmarks/bench_edge_lines_bands.py [--poses N] [--repeats K]
[--chamfer MM]``. Prints one JSON object (docs/solver.md, "Edge lines").

Images: the exact pixel coverage of the polygon less the three dark bands as strips
(:func:`solver.edge_lines.band_image.chamfered_coverage`; not rendered: the renderer does not
draw chamfers yet), l = 12.1 mm, n = 1.51, chamfer 0.1 mm, 0.02 mm pixels, apex on the axis;
the sensor of bench_edge_lines_methods.py (1e4 e-, 5 e- read noise, 3 e-/DN, 12 bits).
Random hexagons, theta in [5, 35] deg. Methods (:func:`solver.solve.solve_array`): ``lsq``
(all six edges, the bands left out of the edge fits), ``paper`` (the seed's double bisection
on the same polygon), ``edge-lines`` from the bands (``--lines bands``, the default with a
chamfer) and from the polygon (``--lines polygon``). Bounds: the Cramér-Rao bound of the
whole image (the same strip model, :func:`solver.crb.jacobian_of`, box pixels) and, for the
bands, the bound of the pose from the three band angles alone (their fitted Fisher
covariance, mean over the noise draws, through the refraction-corrected lines' Jacobian).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.crb import fisher_bound, jacobian_of
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import chamfered_coverage
from solver.edge_lines.band_solve import measure_bands_array
from solver.edge_lines.model import line_angle_bound
from solver.forward import returned_polygon
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.solve import SolveOptions, solve_array

PIXEL_MM = 0.02
BRIGHT_E, READ_E, GAIN, BLACK, FULL = 1.0e4, 5.0, 3.0, 64, 4095
RUNS = (("lsq", None), ("paper", None), ("edge-lines", "bands"), ("edge-lines", "polygon"))


def name(run: tuple[str, str | None]) -> str:
    """Key of one method in the output."""
    return run[0] if run[1] is None else f"{run[0]} ({run[1]})"


def scene(R: np.ndarray, cube: CubeCorner, margin_px: int = 20):
    """Grid around the pose's polygon and the chamfered coverage on it."""
    poly = returned_polygon(R, cube)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    c = np.round((lo + hi) / 2.0 / PIXEL_MM) * PIXEL_MM
    W = int(np.ceil((hi[0] - lo[0]) / PIXEL_MM)) + 2 * margin_px
    H = int(np.ceil((hi[1] - lo[1]) / PIXEL_MM)) + 2 * margin_px
    grid = PixelGrid(W, H, PIXEL_MM, float(c[0]), float(c[1]))
    return grid, chamfered_coverage(R, cube, grid)


def sensor(cov: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """12-bit DN image of a coverage map."""
    e = rng.poisson(BRIGHT_E * cov) + rng.normal(0.0, READ_E, cov.shape)
    return np.clip(np.rint(e / GAIN + BLACK), 0, FULL).astype(np.uint16)


def main() -> None:
    """Run and print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=4, help="noise realisations per pose")
    ap.add_argument("--chamfer", type=float, default=0.1, help="chamfer width, mm")
    args = ap.parse_args()
    rng = np.random.default_rng(np.random.SeedSequence([12, 4, 1]))
    cube = CubeCorner(chamfer_mm=args.chamfer)
    errors = {name(r): [] for r in RUNS}
    noiseless = {name(r): [] for r in RUNS}
    bounds, band_bounds, poses = [], [], []
    while len(poses) < args.poses:
        angles = np.array([rng.uniform(0, 360), rng.uniform(5, 35), rng.uniform(-60, 60)])
        R = rotation_matrix(*np.deg2rad(angles))
        if returned_polygon(R, cube).n_edges != 6:
            continue
        poses.append(angles.tolist())
        grid, cov = scene(R, cube)
        jac = jacobian_of(lambda Rk, t, g=grid: chamfered_coverage(Rk, cube, g, t), R, cube.l)
        bounds.append(fisher_bound(jac, BRIGHT_E, read_e=READ_E, quant_e=GAIN).geodesic_rms)
        opts = {name(r): SolveOptions(pixel_mm=PIXEL_MM, center_x=grid.center_x,
                                      center_y=grid.center_y, cube=cube, method=r[0],
                                      lines=r[1]) for r in RUNS}
        for key, o in opts.items():
            rec = solve_array(cov, o, quantization_step=0.0)
            noiseless[key].append(geodesic_error(R, np.array(rec["rotation"]))
                                  if rec["status"] == "ok" else np.nan)
        covs = []
        for _ in range(args.repeats):
            img = sensor(cov, rng)
            bm = measure_bands_array(img, opts["lsq"], 1.0)
            covs.append(np.diag([b.cov[0, 0] for b in bm.bands]))
            for key, o in opts.items():
                rec = solve_array(img, o, quantization_step=1.0)
                errors[key].append(geodesic_error(R, np.array(rec["rotation"]))
                                   if rec["status"] == "ok" else np.nan)
        band_bounds.append(line_angle_bound(R, cube.n, np.mean(covs, axis=0)))

    def rms(x):
        return float(np.sqrt(np.nanmean(np.square(x))) * ARCSEC_PER_RAD)

    bound = rms(bounds)
    out = {
        "images": "exact coverage of the polygon less the three dark bands (strips) + 12-bit "
                  "sensor noise (not rendered)",
        "chamfer_mm": args.chamfer,
        "poses_deg": poses,
        "repeats": args.repeats,
        "rms_geodesic_arcsec": {k: rms(v) for k, v in errors.items()},
        "max_geodesic_arcsec": {k: float(np.nanmax(v) * ARCSEC_PER_RAD)
                                for k, v in errors.items()},
        "failed": {k: int(np.sum(np.isnan(v))) for k, v in errors.items()},
        "noise_free_max_arcsec": {k: float(np.nanmax(v) * ARCSEC_PER_RAD)
                                  for k, v in noiseless.items()},
        "crb_image_geodesic_rms_arcsec": bound,
        "crb_band_angles_geodesic_rms_arcsec": rms(band_bounds),
        "rms_over_image_bound": {k: rms(v) / bound for k, v in errors.items()},
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
