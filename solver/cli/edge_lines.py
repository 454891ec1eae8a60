"""``python -m solver edge-lines``: orientations from three edge-line slopes, as JSON.

Prints ``{"solutions": [{"P_deg", "Y_deg", "R_deg", "phi_deg", "theta_deg", "gamma_deg",
"residual"}, ...]}``, best first (:mod:`solver.edge_lines.solve`). Exit 0 with at least one
solution, 1 when none lies in the domain (the list is then empty), 2 for bad input.
"""

from __future__ import annotations

import argparse
import json
import math

from solver.cube_corner import DEFAULT_N
from solver.errors import SolverError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``edge-lines`` sub-command."""
    p = subparsers.add_parser(
        "edge-lines",
        help="orientation from the slopes of the three edge lines (the seed's system (1))",
        description="Every orientation in the domain whose three edge lines have the given "
        "slopes m = dy/dx in the image axes (x right, y up), best first, with the seed's "
        "pitch, yaw, roll and the project's phi, theta, gamma (degrees). m1, m2, m3 are the "
        "edges at the seed's roll offsets 0, 120, 240 deg. Slopes alone leave the half-turn "
        "about the optical axis open: both poses are listed.",
    )
    p.add_argument("--slopes", type=float, nargs=3, required=True, metavar=("M1", "M2", "M3"),
                   help="slopes dy/dx of the lines of edges 1, 2, 3")
    p.add_argument("--n", type=float, default=DEFAULT_N, metavar="N",
                   help=f"refractive index of the solid corner (default {DEFAULT_N})")
    p.add_argument("--refraction-free", action="store_true",
                   help="solve the seed's system (1) exactly as printed (a hollow corner, or "
                   "refraction ignored); --n is then unused")
    p.add_argument("--json", action="store_true",
                   help="accepted for compatibility: the output is always one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Solve and print; the exit status (0 solutions found, 1 none in the domain)."""
    from solver.edge_lines.solve import check_index, solve_slopes

    if not all(math.isfinite(m) for m in args.slopes):
        raise SolverError(f"--slopes must be finite numbers, got {args.slopes}")
    if not args.refraction_free:
        check_index(args.n)
    sols = solve_slopes(args.slopes, args.n, args.refraction_free)
    print(json.dumps({"solutions": [s.record() for s in sols]}))
    return 0 if sols else 1
