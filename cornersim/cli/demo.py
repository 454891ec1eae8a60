"""``cornersim demo``: the main job on embedded defaults.

Generates the default dataset (the config of ``datasets/default.toml``, built in) into
``runs/demo``, validates it with the least-squares solver and prints the error table. A second
run reuses the finished samples. Exit 1 (with a one-line summary) when any sample fails
validation, as ``cornersim validate`` does.
"""

from __future__ import annotations

import argparse
import sys
import time


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``demo`` sub-command."""
    p = subparsers.add_parser("demo", help="generate and validate the default dataset",
                              description=__doc__.splitlines()[0] + " Exit 1 when samples "
                              "fail validation, else 0.")
    p.add_argument("--out", default="runs/demo", metavar="DIR",
                   help="dataset folder (default runs/demo)")
    p.add_argument("-n", type=int, default=None, metavar="N",
                   help="number of samples (default 24)")
    p.add_argument("--workers", type=int, default=1, metavar="K", help="worker processes")
    p.set_defaults(func=run)


def demo_config() -> dict:
    """The embedded default config (what ``datasets/default.toml`` spells out)."""
    from cornersim.dataset.config import validate_config

    return validate_config({
        "name": "default",
        "description": "Seed-paper cube corner, normals uniform up to 45 deg, 0.03 mm pixels, "
                       "12-bit sensor, diffraction optics",
        "seed": 20261213,
        # The polygon spans up to 27.1 mm at tilts to 45 deg: 1024 x 0.03 mm holds it.
        "render": {"pixel_mm": 0.03},
        # The physical default, spelled out: diffraction at the stop (incoherent, defocus on).
        "optics": {"model": "diffraction"},
    })


def run(args: argparse.Namespace) -> int:
    """Generate (or finish) the demo dataset, validate it, print the table."""
    from pathlib import Path

    from cornersim.cli.validate import exit_status
    from cornersim.dataset.generate import generate
    from cornersim.errors import CornersimError
    from cornersim.validate import REPORT, table, validate

    if args.n is not None and args.n < 1:
        raise CornersimError(f"-n must be at least 1, got {args.n}")
    config = demo_config()
    out = Path(args.out)
    t0 = time.perf_counter()
    print(f"cornersim demo: generating {args.n or config['samples']} labelled "
          f"{config['render']['width_px']}x{config['render']['height_px']} samples in {out}")
    info = generate(config, out, n=args.n, workers=args.workers, resume=out.exists())
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in info["run"]["stage_s"].items())
    print(f"made {info['run']['made_now']} samples in {info['run']['wall_s']:.1f} s ({stages})")
    print("validating with the least-squares solver...")
    summary = validate(out, "lsq")
    print(table(summary))
    print(f"report: {out}/{REPORT}; total {time.perf_counter() - t0:.1f} s")
    status = exit_status(summary, allow_failures=False)
    if status:
        print(f"cornersim demo: {len(summary['failures'])} of {summary['samples']} samples "
              f"failed validation (see {out}/{REPORT})", file=sys.stderr)
    return status
