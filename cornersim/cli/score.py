"""``cornersim score DIR PREDICTIONS``: score an external solver's predictions on a dataset."""

from __future__ import annotations

import argparse

from cornersim.cli.validate import add_report_options, exit_status


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``score`` sub-command."""
    p = subparsers.add_parser(
        "score", help="score an external solver's predictions on a dataset",
        description="Score predictions (CSV, JSON lines or Parquet; one row per sample id with "
                    "a quaternion qw,qx,qy,qz, a matrix r00..r22 or R, or phi_deg, theta_deg, "
                    "gamma_deg; see datasets/README.md) against the dataset's labels, with "
                    "validate's metrics, report and plots. Exit 2 for a damaged dataset or a "
                    "bad predictions file, 1 when samples fail, else 0.")
    p.add_argument("dir", metavar="DIR", help="dataset folder made by cornersim generate")
    p.add_argument("predictions", metavar="PREDICTIONS", help="the predictions file")
    p.add_argument("--apex-on-axis", action="store_true",
                   help="the predictions took the apex as known on the optical axis: score "
                   "them against the bound with the apex known (default: the apex position "
                   "fitted, as the project's solver does)")
    add_report_options(p, "a new DIR/reports/<PREDICTIONS stem>-<k>")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Score and print the context and the table; the exit status of :func:`exit_status`."""
    from cornersim.predictions import score_predictions
    from cornersim.report import print_report

    summary = score_predictions(args.dir, args.predictions, args.out, args.bound,
                                args.apex_on_axis)
    print_report(f"cornersim score: {args.predictions} on {args.dir}", summary)
    return exit_status(summary, args.allow_failures)
