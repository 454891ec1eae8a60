"""``cornersim study pixel-size``: the argument parser and the command."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cornersim.errors import CornersimError
from cornersim.study.pixel_size.config import (
    DEFAULT_SIZES,
    StudyConfig,
    base_sensor,
    layout,
    study_poses,
)
from cornersim.study.pixel_size.report import markdown, write_outputs
from cornersim.study.pixel_size.run import pixel_size_study
from solver.cube_corner import DEFAULT_N


def _sizes(text: str) -> tuple[float, ...]:
    try:
        sizes = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be comma-separated pixel sizes in mm, got {text!r}") from None
    if not sizes:
        raise argparse.ArgumentTypeError("needs at least one pixel size")
    for p in sizes:
        if not (math.isfinite(p) and p > 0):
            raise argparse.ArgumentTypeError(f"pixel sizes must be positive mm, got {p:g}")
    return sizes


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
    s.add_argument("--sizes", type=_sizes, default=DEFAULT_SIZES, metavar="MM,MM,...",
                   help="pixel pitches in object space, mm (default 0.005,0.01,0.02,0.04,0.08)")
    s.add_argument("-n", type=_positive_int, default=StudyConfig.n, metavar="N",
                   help=f"poses (default {StudyConfig.n})")
    s.add_argument("--l", type=float, default=StudyConfig.l, metavar="MM",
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
    s.add_argument("--refine", type=int, default=StudyConfig.refine,
                   help=f"renderer edge refinement, a power of two (default {StudyConfig.refine})")
    s.add_argument("--out", default="pixel_size_study", metavar="DIR",
                   help="output folder (default ./pixel_size_study)")
    s.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    cfg = StudyConfig(sizes_mm=tuple(args.sizes), n=args.n, l=args.l, index=args.index,
                      field_mm=args.field_mm, theta_max_deg=args.theta_max, seed=args.seed,
                      sensor=args.sensor, psf_sigma_px=args.psf_sigma_px, refine=args.refine)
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
