"""``cornersim study pixel-size``: the argument parser and the command."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cornersim.errors import CornersimError
from cornersim.study.pixel_size.cameras import CAMERAS
from cornersim.study.pixel_size.config import (
    DEFAULT_BOUND_SIZES,
    DEFAULT_MAGNIFICATIONS,
    DEFAULT_NAS,
    DEFAULT_SIZES,
    OPTICS,
    StudyConfig,
    base_sensor,
    layout,
    study_poses,
)
from cornersim.study.pixel_size.report import markdown, write_outputs
from cornersim.study.pixel_size.run import pixel_size_study
from solver.cube_corner import DEFAULT_N
from solver.optics.system import DEFAULT_NA, ILLUMINATIONS


def _numbers(what: str, unit: str, hi: float = math.inf):
    """Parser of a comma-separated list of positive numbers below ``hi``."""
    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(s) for s in text.split(",") if s.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be comma-separated {what}{unit}, got {text!r}") from None
        if not values:
            raise argparse.ArgumentTypeError(f"needs at least one of the {what}")
        for v in values:
            if not (math.isfinite(v) and 0 < v < hi):
                bound = "" if hi == math.inf else f" below {hi:g}"
                raise argparse.ArgumentTypeError(f"{what} must be positive{unit}{bound}, "
                                                 f"got {v:g}")
        return values
    return parse


_sizes = _numbers("pixel sizes", " mm")

#: ``--quick``: a tiny diffraction run for the tests (seconds): these replace the defaults of
#: the options not given.
QUICK = {"sizes": (0.02,), "n": 1, "l": 1.0, "nas": (DEFAULT_NA,), "bound_n": 1,
         "bound_sizes": (0.01, 0.04), "magnifications": (0.5,), "cameras": (2,),
         "refine": 32, "measure": False}


def _cameras(text: str) -> tuple[int, ...]:
    """``all``, ``none`` or comma-separated camera numbers (1-based, the table's order)."""
    if text == "all":
        return tuple(range(1, len(CAMERAS) + 1))
    if text == "none":
        return ()
    try:
        numbers = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        numbers = ()
    if not numbers or any(not 1 <= k <= len(CAMERAS) for k in numbers):
        raise argparse.ArgumentTypeError(
            f"must be all, none or camera numbers 1-{len(CAMERAS)}, got {text!r}")
    return numbers


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def register(studies: argparse._SubParsersAction) -> None:
    """Add ``cornersim study pixel-size``."""
    s = studies.add_parser(
        "pixel-size", help="orientation error against pixel size, with the Cramér-Rao bound",
        description="Render, sense and solve the same poses over the same field at several "
                    "pixel sizes under two exposure rules (constant electrons per pixel; "
                    "constant photons per mm^2); report RMS errors beside the Cramér-Rao bound "
                    "and their log-log slopes.")
    s.add_argument("--sizes", type=_sizes, default=None, metavar="MM,MM,...",
                   help="pixel pitches in object space, mm (default 0.005,0.01,0.02,0.04,0.08)")
    s.add_argument("-n", type=_positive_int, default=None, metavar="N",
                   help=f"poses (default {StudyConfig.n})")
    s.add_argument("--l", type=float, default=None, metavar="MM",
                   help=f"apex-to-entrance-face distance, mm (default {StudyConfig.l:g}: small "
                        "enough for 0.005 mm pixels on 2 cores)")
    s.add_argument("--index", type=float, default=StudyConfig.index, metavar="N",
                   help=f"refractive index (default {DEFAULT_N:g})")
    s.add_argument("--field-mm", type=float, default=None, metavar="MM",
                   help="side of the square field, mm (default: the smallest that holds every "
                        "pose's polygon at the largest pitch)")
    s.add_argument("--theta-max", type=float, default=StudyConfig.theta_max_deg, metavar="DEG",
                   help=f"largest tilt of the poses, deg (default {StudyConfig.theta_max_deg:g})")
    s.add_argument("--seed", type=int, default=0, help="seed of poses and noise (default 0)")
    s.add_argument("--sensor", default="default", metavar="NAME|FILE.toml",
                   help="sensor preset or file (default 'default'); its PSF is replaced by "
                        "--psf-sigma-px")
    s.add_argument("--psf-sigma-px", type=float, default=0.0, metavar="PX",
                   help="Gaussian PSF in pixels at every pitch, >= 0.75 (default 0: box pixels)")
    s.add_argument("--refine", type=int, default=None,
                   help=f"renderer edge refinement, a power of two (default {StudyConfig.refine})")
    s.add_argument("--optics", choices=OPTICS, default="ideal",
                   help="imaging optics: 'ideal' (box pixels, the geometric image; default) or "
                        "'diffraction' (a diffraction-limited telecentric lens at --measure-na, "
                        "in focus: measured points through it, plus bound curves at every --na "
                        "and the datasheet camera sweep)")
    s.add_argument("--measure-na", type=_numbers("NAs", "", 1.0), default=None, metavar="NA",
                   help=f"object-side NA of the measured points (default {DEFAULT_NA:.4g})")
    s.add_argument("--na", dest="nas", type=_numbers("NAs", "", 1.0), default=None,
                   metavar="NA,NA,...",
                   help="NAs of the bound curves (default "
                        + ",".join(f"{a:.3g}" for a in DEFAULT_NAS) + "; the measured NA is "
                        "added)")
    s.add_argument("--wavelength-nm", type=float, default=StudyConfig.wavelength_nm,
                   metavar="NM", help="wavelength, nm (default 632.8)")
    s.add_argument("--illumination", choices=ILLUMINATIONS, default="incoherent",
                   help="incoherent (LED; default) or coherent (laser)")
    s.add_argument("--bound-sizes", type=_sizes, default=None, metavar="MM,MM,...",
                   help="pitches of the bound curves, mm (default 0.0025 to 0.08 in steps of "
                        "sqrt 2)")
    s.add_argument("--bound-n", type=_positive_int, default=None, metavar="N",
                   help=f"poses of the bound curves and the camera sweep (default "
                        f"{StudyConfig.bound_n})")
    s.add_argument("--magnifications", type=_numbers("magnifications", "", 10.0),
                   default=None, metavar="M,M,...",
                   help="lens magnifications of the camera sweep (default 0.1,0.2,0.5,1)")
    s.add_argument("--cameras", type=_cameras, default=None, metavar="all|none|K,K,...",
                   help="datasheet cameras of the sweep with --optics diffraction, by number "
                        "in docs/study.md's table (default all)")
    s.add_argument("--measure", action=argparse.BooleanOptionalAction, default=None,
                   help="render and solve the measured points (default on; --no-measure: "
                        "with --optics diffraction, the bound curves and cameras only; "
                        "--sizes still sets the field and the photons-per-mm^2 reference)")
    s.add_argument("--round-trips", type=int, default=StudyConfig.round_trips, metavar="N",
                   help=f"renderer round trips to the apex (default {StudyConfig.round_trips}; "
                        "1 leaves out the ghost returns)")
    s.add_argument("--reference-mm", type=float, default=None, metavar="MM",
                   help="pitch at which a lit pixel gets the sensor preset's photons under "
                        "constant photons per mm^2 (default: the largest of --sizes)")
    s.add_argument("--quick", action="store_true",
                   help="a tiny diffraction run (seconds, for tests): --optics diffraction with "
                        "small defaults for the options not given")
    s.add_argument("--out", default="pixel_size_study", metavar="DIR",
                   help="output folder (default ./pixel_size_study)")
    s.set_defaults(func=_run)


def _pick(args: argparse.Namespace, key: str, default: object) -> object:
    """The option's value, else the ``--quick`` default, else ``default``."""
    value = getattr(args, key)
    if value is not None:
        return value
    return QUICK[key] if args.quick and key in QUICK else default


def _run(args: argparse.Namespace) -> int:
    measure_na = _pick(args, "measure_na", None)
    if measure_na is not None and len(measure_na) != 1:
        raise CornersimError("--measure-na takes one NA")
    cfg = StudyConfig(sizes_mm=tuple(_pick(args, "sizes", DEFAULT_SIZES)),
                      n=_pick(args, "n", StudyConfig.n), l=_pick(args, "l", StudyConfig.l),
                      index=args.index, field_mm=args.field_mm, theta_max_deg=args.theta_max,
                      seed=args.seed, sensor=args.sensor, psf_sigma_px=args.psf_sigma_px,
                      refine=_pick(args, "refine", StudyConfig.refine),
                      optics="diffraction" if args.quick else args.optics,
                      measure_na=DEFAULT_NA if measure_na is None else measure_na[0],
                      nas=tuple(_pick(args, "nas", DEFAULT_NAS)),
                      wavelength_nm=args.wavelength_nm, illumination=args.illumination,
                      bound_sizes_mm=tuple(_pick(args, "bound_sizes", DEFAULT_BOUND_SIZES)),
                      bound_n=_pick(args, "bound_n", StudyConfig.bound_n),
                      magnifications=tuple(_pick(args, "magnifications",
                                                 DEFAULT_MAGNIFICATIONS)),
                      cameras=tuple(_pick(args, "cameras", StudyConfig.cameras)),
                      measure=bool(_pick(args, "measure", True)), round_trips=args.round_trips,
                      reference_mm=args.reference_mm)
    cfg.validate()
    base_sensor(cfg)  # a bad sensor name fails before any work
    layout(cfg, study_poses(cfg))
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CornersimError(f"--out {out} exists and is not a folder")
    command = "cornersim study pixel-size " + " ".join(sys.argv[sys.argv.index("pixel-size") + 1:]
                                                      if "pixel-size" in sys.argv else [])
    results = pixel_size_study(cfg, log=sys.stderr)
    paths = write_outputs(results, out, command.strip())
    print(markdown(results))
    print(json.dumps({"slopes": results["slopes"], "seconds": round(results["seconds"], 1)},
                     indent=2))
    print("written: " + ", ".join(str(p) for p in paths))
    return 0
