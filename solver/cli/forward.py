"""``python -m solver forward``: the exact forward model of one pose, as JSON."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CUTS, DEFAULT_L_MM, DEFAULT_N, CubeCorner
from solver.errors import SolverError
from solver.forward import returned_polygon
from solver.forward_cut import returned_region
from solver.forward_dihedral import sub_beams
from solver.forward_lines import dark_lines

#: The options that describe a real corner (docs/cube_corners.md); any of them given adds
#: the "dark_lines" key (and "boundary_mm" for a curved region) to the JSON object.
CUBE_OPTIONS = ("cut", "diameter", "hollow", "chamfer", "entrance_chamfer", "dihedral_errors",
                "tx", "ty", "wedge", "wedge_azimuth", "mount_diameter", "mount_x", "mount_y",
                "mount_height")


def three_arcsec(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected three numbers A1,A2,A3 in arcsec, got {text!r}")
    return values  # type: ignore[return-value]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``forward`` sub-command."""
    p = subparsers.add_parser(
        "forward",
        help="polygon of returned light for one orientation",
        description="Print the returned-light region of a cube corner at one pose "
                    "(docs/cube_corners.md defines every option).",
    )
    p.add_argument("--phi", type=float, required=True, metavar="DEG", help="tilt azimuth, deg")
    p.add_argument("--theta", type=float, required=True, metavar="DEG",
                   help="tilt of the entrance normal, deg, in [0, 90)")
    p.add_argument("--gamma", type=float, required=True, metavar="DEG", help="roll, deg")
    p.add_argument("--l", type=float, default=DEFAULT_L_MM, metavar="MM",
                   help=f"apex to entrance face, mm (default {DEFAULT_L_MM})")
    p.add_argument("--n", type=float, default=None, metavar="N",
                   help=f"refractive index (default {DEFAULT_N}; 1 for --hollow)")
    p.add_argument("--center-x", type=float, default=0.0, metavar="MM",
                   help="world x of the apex, mm (default 0)")
    p.add_argument("--center-y", type=float, default=0.0, metavar="MM",
                   help="world y of the apex, mm (default 0)")
    p.add_argument("--json", action="store_true",
                   help="accepted for compatibility: the output is always one JSON object")
    add_cube_arguments(p)
    p.set_defaults(func=run)


def add_cube_arguments(p: argparse.ArgumentParser, apex_offset: bool = True) -> None:
    """Add the real-corner options (docs/cube_corners.md) to ``p``; ``cornersim render``
    shares them (without ``--tx/--ty`` when ``apex_offset`` is False: there they are the
    apex's world position)."""
    g = p.add_argument_group("real cube corners (docs/cube_corners.md)")
    g.add_argument("--cut", choices=CUTS, default=None, help="outline of the entrance face "
                   "(default triangle)")
    g.add_argument("--diameter", type=float, metavar="MM", help="round: diameter; hex: across "
                   "flats, mm (default and largest 2 l / sqrt 2 less the apex offset)")
    g.add_argument("--hollow", action="store_true", default=None,
                   help="three mirrors in air (n = 1) behind an aperture of the cut's shape")
    g.add_argument("--chamfer", type=float, metavar="MM", help="chamfer width on the three "
                   "dihedral edges and on the entrance face's edges, mm")
    g.add_argument("--entrance-chamfer", type=float, metavar="MM", help="chamfer border of "
                   "the entrance face when it differs from --chamfer, mm")
    g.add_argument("--dihedral-errors", type=three_arcsec, metavar="A1,A2,A3",
                   help="deviations of the three 90 deg dihedral angles, arcsec")
    if apex_offset:
        g.add_argument("--tx", type=float, metavar="MM", help="apex offset from the cut's "
                       "axis, body x, mm")
        g.add_argument("--ty", type=float, metavar="MM", help="apex offset, body y, mm")
    g.add_argument("--wedge", type=float, metavar="ARCSEC", help="entrance-face wedge, arcsec")
    g.add_argument("--wedge-azimuth", type=float, metavar="DEG", help="azimuth of the wedge's "
                   "tilt in the body frame, deg (default 0)")
    g.add_argument("--mount-diameter", type=float, metavar="MM",
                   help="diameter of a circular clear aperture in front, mm")
    g.add_argument("--mount-x", type=float, metavar="MM", help="mount centre, body x from the "
                   "cut's axis, mm (default 0)")
    g.add_argument("--mount-y", type=float, metavar="MM", help="mount centre, body y, mm")
    g.add_argument("--mount-height", type=float, metavar="MM", help="mount plane above the "
                   "entrance face, mm (default 0)")


def cube_from_args(args: argparse.Namespace,
                   apex_offset: tuple[float, float] | None = None) -> CubeCorner:
    """The :class:`CubeCorner` the ``forward`` options describe (``apex_offset``, mm,
    instead of ``--tx/--ty`` where given)."""
    if apex_offset is None:
        apex_offset = (args.tx or 0.0, args.ty or 0.0)
    chamfer = args.chamfer or 0.0
    entrance = chamfer if args.entrance_chamfer is None else args.entrance_chamfer
    return CubeCorner(
        l=args.l, n=args.n, cut=args.cut or "triangle", diameter_mm=args.diameter,
        hollow=bool(args.hollow), chamfer_mm=chamfer, entrance_chamfer_mm=entrance,
        dihedral_errors_arcsec=args.dihedral_errors or (0.0, 0.0, 0.0),
        apex_offset_mm=apex_offset, wedge_arcsec=args.wedge or 0.0,
        wedge_azimuth_deg=args.wedge_azimuth or 0.0, mount_diameter_mm=args.mount_diameter,
        mount_center_mm=(args.mount_x or 0.0, args.mount_y or 0.0),
        mount_height_mm=args.mount_height or 0.0)


def forward_json(phi_deg: float, theta_deg: float, gamma_deg: float, cube: CubeCorner,
                 apex_xy: tuple[float, float] = (0.0, 0.0), real: bool = False) -> dict:
    """The ``forward`` JSON object of one pose (degrees and mm).

    ``real`` adds what a real corner needs: ``dark_lines`` (each edge's band: normal azimuth
    in [0, 180) deg, ``distance_mm`` the signed distance of its centre line from the world
    origin, ``width_mm`` its full width), for a curved region ``boundary_mm`` (a closed
    polyline) with ``boundary_tolerance_mm`` (its largest distance from the exact boundary),
    and with dihedral errors ``sub_beams``.
    """
    for name, value in (("phi", phi_deg), ("theta", theta_deg), ("gamma", gamma_deg)):
        if not math.isfinite(value):
            raise SolverError(f"--{name} must be a finite angle in degrees, got {value}")
    if not 0.0 <= theta_deg < 90.0:
        raise SolverError(f"--theta must be in [0, 90) degrees, got {theta_deg:g}")
    R = rotation_matrix(*np.deg2rad([phi_deg, theta_deg, gamma_deg]))
    if not real:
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
    region = returned_region(R, cube, apex_xy)
    obj: dict = {
        "vertices_mm": np.roll(region.corners, -1, axis=0).tolist() if region.straight
        else region.corners.tolist(),
        "centroid_mm": region.centroid.tolist(),
        "edges": [{"normal_deg": float(np.rad2deg(a)), "distance_mm": d}
                  for a, d in region.edges],
        "area_mm2": region.area,
        "dark_lines": [
            {"normal_deg": float(np.rad2deg(line.normal_angle)), "distance_mm": line.offset,
             "width_mm": 2.0 * line.half_width}
            for line in dark_lines(R, cube, apex_xy)
        ],
    }
    if not region.straight:
        obj["boundary_mm"] = region.boundary.tolist()
        obj["boundary_tolerance_mm"] = region.tolerance_mm
    if any(cube.dihedral_errors_arcsec):
        obj["sub_beams"] = [
            {"faces": list(b.faces), "direction": b.direction.tolist(),
             "deviation_arcsec": b.deviation_arcsec}
            for b in sub_beams(R, cube)
        ]
    return obj


def run(args: argparse.Namespace) -> int:
    """Print the forward model's JSON object for the parsed arguments."""
    cube = cube_from_args(args)
    real = any(getattr(args, name) is not None for name in CUBE_OPTIONS)
    obj = forward_json(args.phi, args.theta, args.gamma, cube, (args.center_x, args.center_y),
                       real=real)
    print(json.dumps(obj))
    return 0
