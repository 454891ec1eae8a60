"""``cornersim study``: offline studies (pixel size; the seed paper's figures, corrected)."""

from __future__ import annotations

import argparse
import importlib
import json

from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``study`` and its studies."""
    p = subparsers.add_parser("study", help="offline accuracy studies",
                              description="Offline studies of the model and the solver.")
    studies = p.add_subparsers(dest="study", metavar="STUDY", parser_class=type(p))
    s = studies.add_parser("seed-figures", help="the seed paper's figures 6-10, corrected model")
    s.add_argument("--out", default="seed_figures", metavar="DIR",
                   help="output folder (default ./seed_figures)")
    s.add_argument("--l", type=float, default=DEFAULT_L_MM, metavar="MM", help="apex distance, mm")
    s.add_argument("--n", type=float, default=DEFAULT_N, help="refractive index")
    s.set_defaults(func=_run_seed_figures)
    for module in ("cornersim.study.pixel_size", "cornersim.study.tolerance"):
        try:
            study = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
        else:
            study.register(studies)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _run_seed_figures(args: argparse.Namespace) -> int:
    from cornersim.errors import CornersimError
    from cornersim.study.seed_figures import seed_figures
    from solver.cube_corner import CubeCorner
    from solver.errors import SolverError

    try:
        cube = CubeCorner(args.l, args.n)
    except SolverError as exc:
        raise CornersimError(str(exc)) from None
    summary = seed_figures(args.out, cube)
    print(json.dumps(summary, indent=2))
    print(f"figures written to {args.out}/")
    return 0
