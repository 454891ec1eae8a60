"""The ``python -m solver`` command line.

Sub-commands live in modules of this package, each exposing ``register(subparsers)`` that adds
its parser and sets ``func`` (taking the parsed arguments, returning the exit status).
Usage errors and bad input give one line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from solver.errors import SolverError

#: Sub-commands, in the order they are listed in ``--help``; each is the module
#: ``solver.cli.NAME`` with "-" read as "_".
SUBCOMMAND_MODULES = ("forward", "solve", "edge-lines")


class UsageError(SolverError):
    """A command-line usage error (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """Argument parser whose errors are one line with exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available sub-command."""
    from solver import __version__

    parser = _Parser(prog="python -m solver", description="Cube-corner orientation solver.")
    parser.add_argument("--version", action="version", version=f"solver {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in SUBCOMMAND_MODULES:
        # A listed module that is missing is a broken install: fail loudly, never drop the
        # sub-command silently.
        module = importlib.import_module(f"solver.cli.{name.replace('-', '_')}")
        module.register(sub)
    return parser


def run_command(parser: argparse.ArgumentParser, errors: type[Exception] | tuple,
                prog: str, argv: list[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen sub-command's ``func``; return the exit status.

    No sub-command: the help on stderr, exit 2. An expected error (``errors``): one line
    ``PROG COMMAND: error: ...`` on stderr, exit 2. Ctrl-C: exit 130. Shared by
    ``python -m solver`` and ``cornersim``.
    """
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args.func(args) or 0)
    except errors as exc:
        print(f"{prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog} {args.command}: interrupted", file=sys.stderr)
        return 130


def main(argv: list[str] | None = None) -> int:
    """Run the command line and return its exit status."""
    return run_command(build_parser(), SolverError, "solver", argv)
