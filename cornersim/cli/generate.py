"""``cornersim generate CONFIG.toml --out DIR``: a labelled dataset."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``generate`` sub-command."""
    p = subparsers.add_parser(
        "generate", help="render, sense and label a dataset",
        description="Generate a labelled dataset (EXR, sensor image and label per sample).")
    p.add_argument("config", metavar="CONFIG.toml", help="dataset config (see datasets/)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("-n", type=int, default=None, metavar="N",
                   help="number of samples, at most 1000000 (default: the config's; on --resume "
                   "the dataset's)")
    p.add_argument("--workers", type=int, default=1, metavar="K",
                   help="parallel worker processes (default 1: the renderer already uses "
                   "every core)")
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local process pool (default) or a Ray cluster")
    p.add_argument("--address", default=None,
                   help="Ray cluster address HOST:PORT, ray://HOST:PORT or auto (default: start a "
                   "local instance); checked within 10 s")
    p.add_argument("--resume", action="store_true",
                   help="continue an unfinished dataset in DIR (same config, same content of the "
                   "files it names, same sample count)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate everything, then generate."""
    from cornersim.dataset.config import load_config
    from cornersim.dataset.generate import generate
    from cornersim.dataset.task import render_params
    from cornersim.errors import CornersimError

    config = load_config(args.config)
    if args.n is not None and args.n < 1:
        raise CornersimError(f"-n must be at least 1, got {args.n}")
    if args.workers < 1:
        raise CornersimError(f"--workers must be at least 1, got {args.workers}")
    # Fail on a bad render or sensor setting before any folder is touched.
    render_params(config, (0.0, 0.0, 0.0)).validate()
    from cornersim.sensor import resolve_sensor

    resolve_sensor(config["sensor"]["preset"])
    info = generate(config, args.out, n=args.n, workers=args.workers, engine=args.engine,
                    resume=args.resume, address=args.address, show_progress=not args.quiet)
    run_info = info["run"]
    stages = ", ".join(f"{k} {v:.2f} s" for k, v in run_info["stage_s"].items())
    made = f"{run_info['made_now']} made now in {run_info['wall_s']:.2f} s"
    detail = f"{made}; {stages}" if stages else made
    print(f"cornersim generate: {info['samples']} samples in {args.out} ({detail})")
    return 0
