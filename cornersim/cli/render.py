"""``cornersim render``: render one pose to FILE.exr (irradiance) and FILE.json (label)."""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os

from cornersim.cli.optics_args import acceptance_deg, add_optics_arguments, optical_system, pixel_mm
from cornersim.errors import CornersimError
from cornersim.render import DEFAULT_ACCEPTANCE_DEG, DEFAULT_REFINE
from cornersim.render.coatings import COATINGS
from cornersim.render.params import INTEGRATORS
from cornersim.render.spectral import DEFAULT_SPECTRUM_NODES
from solver.cli.forward import CUBE_OPTIONS, add_cube_arguments, cube_from_args
from solver.cube_corner import CHAMFER_FINISHES, DEFAULT_CHAMFER_ALBEDO, DEFAULT_L_MM
from solver.errors import SolverError

#: Default object-space pixel pitch, mm.
DEFAULT_PIXEL_MM = 0.02
#: Run log appended (one JSON line per render) in the output's directory.
RUN_LOG = "cornersim-render.log"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``render`` sub-command."""
    p = subparsers.add_parser("render", help="render a pose to an EXR image and a JSON label",
                              description=__doc__.splitlines()[0])
    p.add_argument("--phi", type=float, required=True, metavar="DEG", help="tilt azimuth [0, 360)")
    p.add_argument("--theta", type=float, required=True, metavar="DEG", help="tilt [0, 90)")
    p.add_argument("--gamma", type=float, required=True, metavar="DEG", help="roll [-60, 60)")
    p.add_argument("--pixel-size", type=float, default=None, metavar="MM",
                   help="object-space pixel pitch (default 0.02)")
    p.add_argument("--width", type=int, default=1024, metavar="PX")
    p.add_argument("--height", type=int, default=1024, metavar="PX")
    p.add_argument("--center-x", type=float, default=0.0, metavar="MM")
    p.add_argument("--center-y", type=float, default=0.0, metavar="MM")
    p.add_argument("--tx", type=float, default=0.0, metavar="MM", help="apex position x")
    p.add_argument("--ty", type=float, default=0.0, metavar="MM", help="apex position y")
    p.add_argument("--l", type=float, default=DEFAULT_L_MM, metavar="MM",
                   help="apex to entrance face")
    glass = p.add_mutually_exclusive_group()
    glass.add_argument("--n", type=float, default=None, metavar="N", help="refractive index")
    glass.add_argument("--glass", default=None, metavar="NAME",
                       help="named glass: N-BK7, fused-silica, N-SF11")
    p.add_argument("--wavelength", type=float, default=632.8, metavar="NM")
    p.add_argument("--coating", default="tir", choices=COATINGS,
                   help="back faces: uncoated (TIR) or metal")
    p.add_argument("--ar-coating", action="store_true", help="AR-coated entrance face")
    add_cube_arguments(p, apex_offset=False)
    finish = p.add_argument_group("chamfer finish (renderer only; docs/cube_corners.md)")
    finish.add_argument("--chamfer-finish", default=None, choices=CHAMFER_FINISHES,
                        help="the dihedral-edge chamfer strips absorb (default) or scatter "
                        "as a Lambertian surface (needs --chamfer)")
    finish.add_argument("--chamfer-albedo", type=float, default=None, metavar="RHO",
                        help="albedo of a diffuse strip, in [0, 1] (default "
                        f"{DEFAULT_CHAMFER_ALBEDO:g})")
    add_optics_arguments(p)
    pol = p.add_argument_group("polarization and spectrum (docs/polarization.md; angles in the "
                               "image plane, degrees from +x toward +y)")
    pol.add_argument("--polarization", default=None, metavar="unpolarized|linear:DEG|circular",
                     help="source state; any of these three options renders with the Jones "
                     "field (default: the scalar renderer)")
    pol.add_argument("--analyzer", default=None, metavar="none|linear:DEG|pbs:DEG",
                     help="polariser in front of the camera, or a polarising beam splitter "
                     "that sends DEG to the corner and DEG+90 to the camera")
    pol.add_argument("--waveplate", default=None, metavar="quarter:DEG",
                     help="quarter-wave plate (fast axis DEG) between analyzer and corner")
    pol.add_argument("--spectrum", default=None, metavar="laser:NM|led:NM:FWHM|FILE.csv",
                     help="source spectrum (replaces --wavelength): renders at its "
                     "quadrature nodes, summed with their weights")
    pol.add_argument("--spectrum-nodes", type=int, default=DEFAULT_SPECTRUM_NODES, metavar="N",
                     help=f"wavelength nodes (default {DEFAULT_SPECTRUM_NODES}; N + 1 more are "
                     "rendered for the stated quadrature error)")
    pol.add_argument("--qe", default=None, metavar="FILE.csv",
                     help="camera's relative spectral response, lines 'wavelength_nm,qe' "
                     "(with --spectrum; default flat)")
    p.add_argument("--integrator", default="specular", choices=INTEGRATORS)
    p.add_argument("--spp", type=int, default=None, metavar="N",
                   help="samples per pixel (specular: a square, default 1; path: default 64)")
    p.add_argument("--variant", default=None, metavar="NAME", help="Mitsuba variant")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--beam-radius", type=float, default=0.0, metavar="MM",
                   help="1/e^2 radius of a Gaussian beam (0: uniform)")
    p.add_argument("--round-trips", type=int, default=3, metavar="K",
                   help="round trips to the apex followed inside the glass")
    p.add_argument("--refine", type=int, default=DEFAULT_REFINE, metavar="R",
                   help=f"edge-cell refinement, a power of two (default {DEFAULT_REFINE}: edge "
                   "cells are split exactly along their edge, so more buys nothing there)")
    p.add_argument("--sensor", default=None, metavar="NAME",
                   help="also write FILE.png through cornersim.sensor (an integer-DN sensor: PNG "
                   "cannot hold the float32 of a noise-free one)")
    p.add_argument("--out", required=True, metavar="FILE.exr")
    p.set_defaults(func=run)


def _check_output(path: str) -> str:
    if not path.lower().endswith(".exr"):
        raise CornersimError(f"--out must name a .exr file, got {path!r}")
    from cornersim.io import check_output_folder

    directory = os.path.dirname(os.path.abspath(path)) or "."
    check_output_folder(directory)
    if not os.access(directory, os.W_OK | os.X_OK):
        raise CornersimError(f"output directory {directory} is not writable")
    if os.path.isdir(path):
        raise CornersimError(f"--out {path} is a directory")
    return path


def _cube(args: argparse.Namespace):
    """The real corner the ``python -m solver forward`` options describe (their parsing and
    checks, :func:`solver.cli.forward.cube_from_args`), or None when none is given."""
    finish, albedo = getattr(args, "chamfer_finish", None), getattr(args, "chamfer_albedo", None)
    if albedo is not None and finish != "diffuse":
        raise CornersimError("--chamfer-albedo needs --chamfer-finish diffuse")
    if finish == "diffuse" and not (getattr(args, "chamfer", None) or 0.0) > 0:
        raise CornersimError("--chamfer-finish diffuse needs a chamfer: give --chamfer MM")
    if all(getattr(args, k, None) is None for k in CUBE_OPTIONS if k not in ("tx", "ty")):
        return None
    try:
        cube = cube_from_args(args, apex_offset=(0.0, 0.0))
        if finish == "diffuse":
            cube = dataclasses.replace(cube, chamfer_finish=finish, chamfer_albedo=albedo)
        return cube
    except SolverError as exc:
        raise CornersimError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    """Render, write FILE.exr and FILE.json (atomically), print the time, log the run."""
    from cornersim.pipeline import Exposure, SampleSpec, run_sample
    from cornersim.render import RenderParams

    out = _check_output(args.out)
    args.pixel_size_given = args.pixel_size is not None
    if args.pixel_size is None:
        args.pixel_size = DEFAULT_PIXEL_MM
    params = RenderParams(
        phi_deg=args.phi, theta_deg=args.theta, gamma_deg=args.gamma,
        t=(args.tx, args.ty, 0.0), l=args.l, n=args.n, glass=args.glass,
        wavelength_nm=args.wavelength, coating=args.coating, ar_coating=args.ar_coating,
        acceptance_deg=acceptance_deg(args, DEFAULT_ACCEPTANCE_DEG), pixel_mm=pixel_mm(args),
        width=args.width,
        height=args.height, center=(args.center_x, args.center_y),
        integrator=args.integrator, spp=args.spp, variant=args.variant, seed=args.seed,
        beam_radius_mm=args.beam_radius, round_trips=args.round_trips, refine=args.refine,
        polarization=args.polarization, analyzer=args.analyzer, waveplate=args.waveplate,
        spectrum=args.spectrum, spectrum_nodes=args.spectrum_nodes, qe=args.qe,
        cube=_cube(args))
    params.validate()
    exposures = ()
    if args.sensor is not None:
        from cornersim.io import check_image_path
        from cornersim.sensor import resolve_sensor

        sensor = resolve_sensor(args.sensor)
        # FILE.png must hold the sensor's images: refused before the render, not after it.
        check_image_path(os.path.splitext(out)[0] + ".png", sensor.output_dtype)
        exposures = (Exposure(sensor=sensor, seed=args.seed),)
    optics = optical_system(args, params.spectrum_center_nm(), DEFAULT_ACCEPTANCE_DEG)
    result = run_sample(SampleSpec(render=params, optics=optics, exposures=exposures))
    wall = result.timing_s["render"] + result.timing_s["optics"]
    _write_outputs(out, result)
    print(f"rendered {out} ({params.width}x{params.height}, {params.integrator}, "
          f"{result.label['variant']}, optics {args.optics}) in {wall:.3f} s")
    _log(out, params, result.label, wall)
    return 0


def _write_outputs(out: str, result) -> None:
    """FILE.png (when sensed), FILE.exr and FILE.json; on any failure none of them stays."""
    from cornersim.io import write_exr, write_image
    from cornersim.render.label import write_label

    base = os.path.splitext(out)[0]
    label = dict(result.label)
    written = []
    try:
        for frame in result.frames:
            label["sensor"] = frame.sensor
            write_image(base + ".png", frame.dn, frame.sensor["parameters"].get("bits"))
            written.append(base + ".png")
        write_exr(out, result.irradiance, {"cornersim": "irradiance"})
        written.append(out)
        write_label(base + ".json", label)
    except BaseException as exc:
        for path in written:  # no partial result set, whatever the failure
            if os.path.exists(path):
                os.remove(path)
        if isinstance(exc, OSError):
            raise CornersimError(f"cannot write {out}: {exc.strerror or exc}") from None
        raise


def _log(out: str, params, label: dict, wall: float) -> None:
    entry = {"time": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
             "out": os.path.abspath(out), "wall_s": round(wall, 4),
             "integrator": params.integrator, "variant": label["variant"],
             "width": params.width, "height": params.height, "spp": label["spp"]}
    from cornersim.io import json_text

    try:
        with open(os.path.join(os.path.dirname(os.path.abspath(out)), RUN_LOG), "a") as f:
            f.write(json_text(entry, indent=None) + "\n")
    except OSError:
        pass  # the log is best effort; the image and label are written
