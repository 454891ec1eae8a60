"""``cornersim demo``: the main job on embedded defaults.

Until the dataset pipeline lands this runs the stages that exist end to end on a few poses:
pose -> exact forward model -> ideal (exact-coverage) image -> seed baseline inversion ->
score, and prints a table of the errors in arcseconds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon_batch
from solver.metrics import geodesic_error, normal_error
from solver.raster import coverage
from solver.seed_method import solve_paper

ARCSEC_PER_RAD = 180.0 * 3600.0 / np.pi


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``demo`` sub-command."""
    p = subparsers.add_parser("demo", help="run the pipeline on embedded defaults",
                              description=__doc__.splitlines()[0])
    p.add_argument("-n", type=int, default=12, help="number of random poses (default 12)")
    p.add_argument("--seed", type=int, default=0, help="seed of the pose draw (default 0)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Draw poses, image them ideally, invert with the seed baseline and print the errors."""
    from cornersim.errors import CornersimError

    if args.n < 1:
        raise CornersimError(f"-n must be at least 1, got {args.n}")
    rng = np.random.default_rng(np.random.SeedSequence(args.seed))
    cube = CubeCorner()
    phi = rng.uniform(0.0, 2 * np.pi, args.n)
    theta = np.deg2rad(rng.uniform(1.0, 40.0, args.n))
    gamma = rng.uniform(-np.pi / 3, np.pi / 3, args.n)
    R = rotation_matrix(phi, theta, gamma)
    batch = returned_polygon_batch(R, cube.l, cube.n)
    print(f"cornersim demo: {args.n} poses, l = {cube.l} mm, n = {cube.n}, ideal 0.02 mm images")
    header = ("phi", "theta", "gamma", "edges", "flux px", "geodesic\"", "normal\"")
    print("{:>8} {:>7} {:>7} {:>5} {:>10} {:>10} {:>9}".format(*header))
    errors = []
    t0 = time.perf_counter()
    for i in range(args.n):
        lines = np.flatnonzero(batch.active[i])
        image = coverage(batch.vertices[i, lines], 1400, 1400, 0.02)
        if lines.size != 6:
            print(f"{np.rad2deg(phi[i]):8.2f} {np.rad2deg(theta[i]):7.2f} "
                  f"{np.rad2deg(gamma[i]):7.2f} {lines.size:5d} {image.sum():10.1f} "
                  "  (the seed method needs a hexagon)")
            continue
        sol = solve_paper(batch.line_angle[i:i + 1], batch.line_distance[i:i + 1], cube,
                          centroid=batch.centroid[i:i + 1])
        if sol.ok[0]:
            R_est = rotation_matrix(sol.phi, sol.theta, sol.gamma)[0]
            geo = float(geodesic_error(R[i], R_est)) * ARCSEC_PER_RAD
            nrm = float(normal_error(R[i], R_est)) * ARCSEC_PER_RAD
            errors.append(geo)
            result = f"{geo:10.3f} {nrm:9.3f}"
        else:
            result = f"{'failed':>10} {'':>9}"
        print(f"{np.rad2deg(phi[i]):8.2f} {np.rad2deg(theta[i]):7.2f} {np.rad2deg(gamma[i]):7.2f}"
              f" {lines.size:5d} {image.sum():10.1f} {result}")
    elapsed = time.perf_counter() - t0
    if errors:
        rms = float(np.sqrt(np.mean(np.square(errors))))
        print(f"seed baseline on exact edges: RMS geodesic {rms:.3f} arcsec, "
              f"max {max(errors):.3f} arcsec over {len(errors)} hexagons, {elapsed:.2f} s")
    return 0
