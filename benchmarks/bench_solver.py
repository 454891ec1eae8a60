"""Benchmark of the solver: measurement per 1024x1024 image, batch inversion, seed baseline.

Run: ``.venv/bin/python benchmarks/bench_solver.py [--repeats N] [--batch N]``. Prints one JSON
object with the medians. Targets (issue 5): measurement <= 30 ms per 1024^2 image; batch
inversion >= 1e5 solves/s and >= 100x the seed's double bisection, in the same run.

The inversion (``invert_lines``, default known apex t = 0) solves noisy lines (0.4 arcsec,
1e-3 px) of random poses, theta in [0.5, 50] deg, hexagons and parallelograms, with
independent line covariances. The baseline (``seed_solves_per_s``) is
:func:`solver.seed_method.solve_paper`: the seed's double bisection (two nested bisections to
1 arcsec over the seed's bracket, on the corrected model), vectorised over the batch with
numpy, run for the 6 labellings of an unlabelled hexagon, with the centroid disambiguation of
the tilt sign; it is the method as the CLI's ``--method paper`` uses it, on exact hexagons.
For transparency the single-labelling solve (:func:`solver.seed_method.solve_seed_features`
on given x_p, y_p, gamma_p: the seed's bisections alone) is timed too; it is about 7 times
faster and is not the baseline of the ratio.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon, returned_polygon_batch
from solver.invert import LineFeatures, invert_lines
from solver.measure import measure_polygon
from solver.pixel_grid import PixelGrid
from solver.raster import coverage
from solver.seed_method import seed_features, solve_paper, solve_seed_features


def _image(rng: np.random.Generator) -> tuple[np.ndarray, PixelGrid]:
    R = rotation_matrix(*np.deg2rad([10.0, 5.0, 7.0]))
    poly = returned_polygon(R)
    centre = np.round(poly.centroid / 0.02) * 0.02
    cov = coverage(poly.vertices, 1024, 1024, 0.02, centre)
    e = rng.poisson(1e4 * cov) + rng.normal(0.0, 5.0, cov.shape)
    img = np.clip(np.rint(e / 3.0 + 64), 0, 4095).astype(np.uint16)
    return img, PixelGrid(1024, 1024, 0.02, float(centre[0]), float(centre[1]))


def _features(rng: np.random.Generator, n: int):
    R = rotation_matrix(rng.uniform(0, 2 * np.pi, n), np.deg2rad(rng.uniform(0.5, 50, n)),
                        rng.uniform(-np.pi, np.pi, n))
    b = returned_polygon_batch(R, 12.1, 1.51)
    sa, so = 2e-6, 2e-5  # about 0.4 arcsec and 1e-3 pixel: a measured polygon's noise
    ang = np.where(b.active, b.line_angle + rng.normal(0, sa, (n, 6)), np.nan)
    off = np.where(b.active, b.line_offset + rng.normal(0, so, (n, 6)), np.nan)
    return LineFeatures.from_arrays(ang, off, sigma_angle=sa, sigma_offset=so), b, R


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--batch", type=int, default=100_000)
    ap.add_argument("--seed-batch", type=int, default=2_000)
    args = ap.parse_args()
    rng = np.random.default_rng(np.random.SeedSequence(20240501))

    img, grid = _image(rng)
    measure_polygon(img, grid, quantization_step=1.0)  # warm-up
    t_meas = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        measure_polygon(img, grid, quantization_step=1.0)
        t_meas.append(time.perf_counter() - t0)

    feats, b, _ = _features(rng, args.batch)
    invert_lines(LineFeatures(feats.angle[:1000], feats.offset[:1000], feats.cov[:1000],
                              feats.valid[:1000]))
    t_inv = []
    for _ in range(max(3, args.repeats // 5)):
        t0 = time.perf_counter()
        res = invert_lines(feats)
        t_inv.append(time.perf_counter() - t0)

    # The seed's method on the hexagons of a smaller batch (it needs six edges).
    hexa = np.flatnonzero(b.active.sum(1) == 6)[: args.seed_batch]
    dist = b.line_distance[hexa]
    ang = b.line_angle[hexa]
    order = np.argsort(ang, axis=1)
    t_seed = []
    for _ in range(max(3, args.repeats // 5)):
        t0 = time.perf_counter()
        solve_paper(np.take_along_axis(ang, order, 1), np.take_along_axis(dist, order, 1),
                    CubeCorner(), b.centroid[hexa])
        t_seed.append(time.perf_counter() - t0)
    # The seed's bisections alone, edges labelled (one of solve_paper's six labellings).
    sf = {k: v[hexa] for k, v in seed_features(b).items()}
    t_single = []
    for _ in range(max(3, args.repeats // 5)):
        t0 = time.perf_counter()
        solve_seed_features(sf["x_p"], sf["y_p"], sf["gamma_p"], CubeCorner())
        t_single.append(time.perf_counter() - t0)

    inv_rate = args.batch / float(np.median(t_inv))
    seed_rate = hexa.size / float(np.median(t_seed))
    print(json.dumps({
        "measure_ms_per_1024x1024_median": 1e3 * float(np.median(t_meas)),
        "invert_solves_per_s_median": inv_rate,
        "invert_ok_fraction": float(np.mean(res.ok)),
        "seed_solves_per_s_median": seed_rate,
        "invert_over_seed": inv_rate / seed_rate,
        "seed_single_labelling_solves_per_s_median": hexa.size / float(np.median(t_single)),
        "baseline": "solver.seed_method.solve_paper: the seed's double bisection (1 arcsec, "
                    "corrected model), numpy-vectorised, 6 labellings + centroid "
                    "disambiguation",
        "batch": args.batch, "seed_batch": int(hexa.size), "repeats": args.repeats,
    }, indent=1))


if __name__ == "__main__":
    main()
