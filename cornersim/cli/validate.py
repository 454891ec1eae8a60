"""``cornersim validate DIR``: solve a dataset and score it against its labels."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``validate`` sub-command."""
    p = subparsers.add_parser("validate", help="solve a dataset and score it",
                              description="Solve every sample and score it against its label.")
    p.add_argument("dir", metavar="DIR", help="dataset folder made by cornersim generate")
    p.add_argument("--method", choices=("lsq", "paper"), default="lsq",
                   help="lsq (default) or the seed paper's method")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate and print the table; exit 0 (failures are reported, not fatal)."""
    from cornersim.validate import ERRORS_CSV, REPORT, table, validate

    summary = validate(args.dir, args.method)
    print(f"cornersim validate: {args.dir} ({args.method})")
    print(table(summary))
    print(f"report: {args.dir}/{REPORT}, per-sample errors: {args.dir}/{ERRORS_CSV}")
    return 0
