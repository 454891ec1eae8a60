"""``cornersim validate DIR``: check a dataset, solve it and score it against its labels."""

from __future__ import annotations

import argparse


def add_report_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """The options ``validate`` and ``score`` share: ``--out``, ``--allow-failures``, bound."""
    p.add_argument("--out", metavar="DIR", default=None,
                   help=f"report folder (default: {default_out})")
    p.add_argument("--allow-failures", action="store_true",
                   help="exit 0 even when samples fail (default: exit 1)")
    p.add_argument("--no-bound", dest="bound", action="store_false",
                   help="leave out the per-sample Cramér–Rao bound (faster on large images)")


def exit_status(summary: dict, allow_failures: bool) -> int:
    """0, or 1 when samples failed and failures are not allowed."""
    return 1 if summary["failures"] and not allow_failures else 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``validate`` sub-command."""
    p = subparsers.add_parser(
        "validate", help="check a dataset, solve it and score it",
        description="Check the dataset's integrity (counts, files, tables, hashes), solve "
                    "every sample and score it against its label, beside its Cramér-Rao bound. "
                    "Exit 2 for a damaged dataset, 1 when samples fail, else 0.")
    p.add_argument("dir", metavar="DIR", help="dataset folder made by cornersim generate")
    p.add_argument("--method", choices=("lsq", "paper", "edge-lines"), default="lsq",
                   help="lsq (default), the seed paper's method (paper) or its edge lines "
                   "(edge-lines)")
    p.add_argument("--apex-on-axis", action="store_true",
                   help="lsq: take the apex as known on the optical axis instead of fitting it "
                   "(the bound then has the apex known too; paper and edge-lines always do)")
    add_report_options(p, "DIR itself: DIR/report.md, DIR/errors.csv, ...")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate and print the context and the table; the exit status of :func:`exit_status`."""
    from cornersim.report import print_report
    from cornersim.validate import validate

    summary = validate(args.dir, args.method, args.out, args.bound, args.apex_on_axis)
    print_report(f"cornersim validate: {args.dir} ({args.method})", summary)
    return exit_status(summary, args.allow_failures)
