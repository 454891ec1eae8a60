"""``python -m solver solve``: orientation of the cube corner in each image, as JSON lines.

Exit status 0 when every image was solved, 1 when any failed (its line says why), 2 on usage
errors. Never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math

from solver.cli.forward import three_arcsec
from solver.cube_corner import CUTS, DEFAULT_L_MM, DEFAULT_N
from solver.errors import SolverError


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return v


def _nonnegative(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return v


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from exc
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return v


def _nonnegative(text: str) -> float:
    v = _finite(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return v


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``solve`` sub-command."""
    p = subparsers.add_parser(
        "solve",
        help="orientation from images of the returned light",
        description="Measure the returned-light polygon in each image and invert it to the "
        "orientation (phi, theta, gamma). One JSON object per image on stdout; its "
        "\"note\" carries non-fatal messages (tilt ~0: phi undefined; mirror-pose ambiguity "
        "of the free apex; residuals beyond the noise; polygon cut by the border). The apex "
        "position is fitted (\"apex_mm\", \"apex_sigma_mm\") unless --apex-on-axis.",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="PNG, TIFF or EXR files")
    p.add_argument("--pixel-size", type=_positive, default=None, metavar="MM",
                   help="pixel pitch in object space, mm (required unless a label gives it)")
    p.add_argument("--center-x", type=_finite, default=None, metavar="MM",
                   help="world x at the image centre, mm (default: the label's, else 0)")
    p.add_argument("--center-y", type=_finite, default=None, metavar="MM",
                   help="world y at the image centre, mm (default: the label's, else 0)")
    p.add_argument("--l", type=_positive, default=None, metavar="MM",
                   help=f"apex to entrance face, mm (default: the label's, else {DEFAULT_L_MM})")
    p.add_argument("--n", type=_positive, default=None, metavar="N",
                   help=f"refractive index (default: the label's, else {DEFAULT_N})")
    p.add_argument("--method", choices=("lsq", "paper", "edge-lines"), default="lsq",
                   help="lsq: weighted least squares over all edges (default); paper: the "
                   "seed's double bisection; edge-lines: the seed's lines CC', DD', EE' of "
                   "the hexagon and the edge-line solver")
    p.add_argument("--lines", choices=("bands", "polygon"), default=None,
                   help="edge-lines: the fitted dark bands of the chamfered edges, or the "
                   "polygon's lines CC', DD', EE' (default: bands when the corner has a "
                   "chamfer, else polygon)")
    p.add_argument("--chamfer", type=_nonnegative, default=None, metavar="MM",
                   help="width of the dihedral edges' chamfers, mm (default: the label's "
                   "cube.chamfer_mm, else 0): their dark bands are fitted and left out of "
                   "the polygon's edge fits")
    p.add_argument("--cut", choices=CUTS, default=None,
                   help="outline of the entrance face, as `python -m solver forward --cut` "
                   "(default: the label's cube.cut, else triangle); round and hex cuts are "
                   "solved by fitting the outline's pixels (a round cut without chamfer gives "
                   "no roll: gamma_deg null, the note says why)")
    p.add_argument("--diameter", type=_positive, default=None, metavar="MM",
                   help="round: diameter; hex: across flats, mm (default: the label's, else "
                   "the largest, 2 l / sqrt 2)")
    p.add_argument("--dihedral-errors", type=three_arcsec, default=None, metavar="A1,A2,A3",
                   help="the corner's known dihedral-angle errors, arcsec (default: the "
                   "label's cube.dihedral_errors_arcsec, else none): lsq corrects the edge "
                   "lines for them before its last inversion (docs/solver.md)")
    p.add_argument("--dark", metavar="FILE", default=None, help="dark frame to subtract")
    p.add_argument("--blur", type=float, default=0.0, metavar="PX",
                   help="Gaussian blur sigma of the optics in the edge model, pixels")
    p.add_argument("--sector-levels", action="store_true",
                   help="edge model with one bright level per sector (polarised images behind "
                   "an analyzer, TIR loss at large tilt)")
    apex = p.add_mutually_exclusive_group()
    apex.add_argument("--free-translation", action="store_true",
                      help="fit the apex position too (the default; kept for compatibility)")
    apex.add_argument("--apex-on-axis", action="store_true",
                      help="the apex is on the optical axis (t = 0, the behaviour before the "
                      "free apex became the default)")
    p.add_argument("--apex-max", type=_nonnegative, default=0.1, metavar="MM",
                   help="largest apex offset expected, mm (default 0.1): the mirror pose "
                   "(phi + 180, theta, gamma + 60) is excluded where its apex would lie beyond "
                   "it, else the note says the tilt sign is ambiguous")
    optics = p.add_argument_group(
        "optics", "the camera's diffraction-limited optics (a label's 'optics' block gives them "
        "too): the polygon is then fitted whole through the system's transfer function")
    optics.add_argument("--optics", choices=("ideal", "diffraction"), default=None,
                        help="force the geometric edge model (ideal) or the optics model "
                        "(default: diffraction when --na or a label's optics say so)")
    optics.add_argument("--na", type=_positive, default=None, metavar="NA",
                        help="object-side numerical aperture of the telecentric stop")
    optics.add_argument("--wavelength", type=_positive, default=None, metavar="NM",
                        help="wavelength, nm (default: the label's, else 632.8)")
    optics.add_argument("--coherent", action="store_true", default=None,
                        help="coherent (laser) illumination (default: the label's, else "
                        "incoherent)")
    optics.add_argument("--focus-mm", type=_finite, default=None, metavar="Z",
                        help="best-focus plane relative to B, mm (recorded; the solver's model "
                        "is in focus)")
    optics.add_argument("--defocus", choices=("on", "off"), default=None,
                        help="recorded with the system; the solver's model is in focus")
    labels = p.add_mutually_exclusive_group()
    labels.add_argument("--label", metavar="FILE.json", default=None,
                        help="take pixel size, image centre, l, n and optics from this label "
                        "(default: each IMAGE's sidecar label when it exists)")
    labels.add_argument("--no-label", action="store_true",
                        help="ignore sidecar labels: only the options count")
    p.add_argument("--json", action="store_true",
                   help="accepted for compatibility: the output is always JSON lines")
    p.set_defaults(func=run)


def options_for(args: argparse.Namespace, image: str):
    """The :class:`SolveOptions` of one image: defaults, then its label, then the options."""
    from solver.optics import OpticalSystem
    from solver.sidecar import cube_of, find_label, label_values, read_label
    from solver.solve import SolveOptions

    values: dict = {"pixel_mm": None, "center_x": 0.0, "center_y": 0.0, "l": DEFAULT_L_MM,
                    "n": DEFAULT_N, "optics": None, "chamfer_mm": None}
    label_path = None if args.no_label else (args.label or find_label(image))
    if label_path is not None:
        values.update(label_values(read_label(label_path), label_path))
    for name, given in (("pixel_mm", args.pixel_size), ("center_x", args.center_x),
                        ("center_y", args.center_y), ("l", args.l), ("n", args.n),
                        ("chamfer_mm", args.chamfer)):
        if given is not None:
            values[name] = given
    if values["pixel_mm"] is None:
        raise SolverError("no pixel size: give --pixel-size, or a label (--label FILE, or "
                          "IMAGE's sidecar .json)")
    optics = values["optics"]
    if args.na is not None or args.optics == "diffraction":
        optics = dict(optics or {})
    if args.optics == "ideal":
        optics = None
    if optics is not None:
        for key, given in (("na", args.na), ("wavelength_nm", args.wavelength),
                           ("focus_mm", args.focus_mm)):
            if given is not None:
                optics[key] = given
        if args.coherent:
            optics["illumination"] = "coherent"
        if args.defocus is not None:
            optics["defocus"] = args.defocus == "on"
        optics = OpticalSystem(**optics)
    if args.cut is not None or args.diameter is not None or args.dihedral_errors is not None:
        spec = dict(values.get("cube") or {})
        if args.dihedral_errors is not None:
            spec["dihedral_errors_arcsec"] = args.dihedral_errors
        if args.cut is not None and args.cut != spec.get("cut"):
            spec.pop("diameter_mm", None)  # the label's belongs to its own cut
            spec["cut"] = args.cut
        if args.diameter is not None:
            spec["diameter_mm"] = args.diameter
        values["cube"] = spec
    cube = cube_of(values, label_path)
    return SolveOptions(values["pixel_mm"], values["center_x"], values["center_y"], cube,
                        args.method, not args.apex_on_axis, args.blur, args.dark, optics,
                        args.apex_max, args.lines, args.sector_levels)


def run(args: argparse.Namespace) -> int:
    """Solve every image; print one JSON line each; 0 if all ok, 1 if any failed.

    Images whose options are the same are solved together (one vectorised inversion).
    """
    from solver.records import error_record
    from solver.solve import solve_files

    groups: dict = {}
    records: dict[int, dict] = {}
    for i, image in enumerate(args.images):
        try:
            options = options_for(args, image)
        except SolverError as exc:
            if args.label is not None or len(args.images) == 1:
                raise  # printed by solver.cli.main (exit 2): the same for every image
            records[i] = error_record(image, args.method, str(exc))
            continue
        groups.setdefault(options, []).append(i)
    for options, members in groups.items():
        for i, rec in zip(members, solve_files([args.images[i] for i in members], options),
                          strict=True):
            records[i] = rec
    all_ok = True
    for i in range(len(args.images)):
        all_ok &= records[i]["status"] == "ok"
        print(json.dumps(records[i]), flush=True)
    return 0 if all_ok else 1
