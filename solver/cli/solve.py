"""``python -m solver solve``: orientation of the cube corner in each image, as JSON lines.

Exit status 0 when every image was solved, 1 when any failed (its line says why), 2 on usage
errors. Never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math

from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N, CubeCorner


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return v


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return v


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``solve`` sub-command."""
    p = subparsers.add_parser(
        "solve",
        help="orientation from images of the returned light",
        description="Measure the returned-light polygon in each image and invert it to the "
        "orientation (phi, theta, gamma). One JSON object per image on stdout; its "
        "\"note\" carries non-fatal messages (tilt ~0: phi undefined; mirror-pose ambiguity "
        "with --free-translation).",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="PNG, TIFF or EXR files")
    p.add_argument("--pixel-size", type=_positive, required=True, metavar="MM",
                   help="pixel pitch in object space, mm")
    p.add_argument("--center-x", type=_finite, default=0.0, metavar="MM",
                   help="world x at the image centre, mm (default 0: the apex)")
    p.add_argument("--center-y", type=_finite, default=0.0, metavar="MM",
                   help="world y at the image centre, mm (default 0)")
    p.add_argument("--l", type=_positive, default=DEFAULT_L_MM, metavar="MM",
                   help=f"apex to entrance face, mm (default {DEFAULT_L_MM})")
    p.add_argument("--n", type=_positive, default=DEFAULT_N, metavar="N",
                   help=f"refractive index (default {DEFAULT_N})")
    p.add_argument("--method", choices=("lsq", "paper"), default="lsq",
                   help="lsq: weighted least squares over all edges (default); paper: the "
                   "seed's double bisection")
    p.add_argument("--dark", metavar="FILE", default=None, help="dark frame to subtract")
    p.add_argument("--blur", type=float, default=0.0, metavar="PX",
                   help="Gaussian blur sigma of the optics in the edge model, pixels")
    p.add_argument("--free-translation", action="store_true",
                   help="fit the apex position too (then the tilt sign is ambiguous: the "
                   "solution with the smaller apex offset is reported)")
    p.add_argument("--json", action="store_true",
                   help="accepted for compatibility: the output is always JSON lines")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Solve every image; print one JSON line each; 0 if all ok, 1 if any failed."""
    from solver.solve import SolveOptions, solve_files

    # A SolverError here (bad l, n, ...) is printed by solver.cli.main, which exits 2.
    cube = CubeCorner(l=args.l, n=args.n)
    options = SolveOptions(args.pixel_size, args.center_x, args.center_y, cube, args.method,
                           args.free_translation, args.blur, args.dark)
    all_ok = True
    for rec in solve_files(args.images, options):
        all_ok &= rec["status"] == "ok"
        print(json.dumps(rec), flush=True)
    return 0 if all_ok else 1
