"""``python -m solver forward``: the exact forward model of one pose, as JSON."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N, CubeCorner
from solver.errors import SolverError
from solver.forward import returned_polygon


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``forward`` sub-command."""
    p = subparsers.add_parser(
        "forward",
        help="polygon of returned light for one orientation",
        description="Print the returned-light polygon of an ideal cube corner at one pose.",
    )
    p.add_argument("--phi", type=float, required=True, metavar="DEG", help="tilt azimuth, deg")
    p.add_argument("--theta", type=float, required=True, metavar="DEG",
                   help="tilt of the entrance normal, deg, in [0, 90)")
    p.add_argument("--gamma", type=float, required=True, metavar="DEG", help="roll, deg")
    p.add_argument("--l", type=float, default=DEFAULT_L_MM, metavar="MM",
                   help=f"apex to entrance face, mm (default {DEFAULT_L_MM})")
    p.add_argument("--n", type=float, default=DEFAULT_N, metavar="N",
                   help=f"refractive index (default {DEFAULT_N})")
    p.add_argument("--center-x", type=float, default=0.0, metavar="MM",
                   help="world x of the apex, mm (default 0)")
    p.add_argument("--center-y", type=float, default=0.0, metavar="MM",
                   help="world y of the apex, mm (default 0)")
    p.add_argument("--json", action="store_true",
                   help="accepted for compatibility: the output is always one JSON object")
    p.set_defaults(func=run)


def forward_json(phi_deg: float, theta_deg: float, gamma_deg: float, cube: CubeCorner,
                 apex_xy: tuple[float, float] = (0.0, 0.0)) -> dict:
    """The ``forward`` JSON object of one pose (degrees and mm)."""
    for name, value in (("phi", phi_deg), ("theta", theta_deg), ("gamma", gamma_deg)):
        if not math.isfinite(value):
            raise SolverError(f"--{name} must be a finite angle in degrees, got {value}")
    if not 0.0 <= theta_deg < 90.0:
        raise SolverError(f"--theta must be in [0, 90) degrees, got {theta_deg:g}")
    R = rotation_matrix(*np.deg2rad([phi_deg, theta_deg, gamma_deg]))
    poly = returned_polygon(R, cube, apex_xy)
    return {
        "vertices_mm": poly.vertices.tolist(),
        "centroid_mm": poly.centroid.tolist(),
        "edges": [
            {"normal_deg": float(np.rad2deg(a)), "distance_mm": float(d)}
            for a, d in zip(poly.edge_normal_angles, poly.edge_distances, strict=True)
        ],
        "area_mm2": poly.area,
    }


def run(args: argparse.Namespace) -> int:
    """Print the forward model's JSON object for the parsed arguments."""
    cube = CubeCorner(l=args.l, n=args.n)
    obj = forward_json(args.phi, args.theta, args.gamma, cube, (args.center_x, args.center_y))
    print(json.dumps(obj))
    return 0
