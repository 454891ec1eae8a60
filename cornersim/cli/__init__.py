"""The ``cornersim`` command line: one sub-command per pipeline job.

Each sub-command lives in its own module of this package, exposing ``register(subparsers)``
which adds its parser and sets ``func`` (a callable taking the parsed arguments and returning
the exit status).

Exit statuses are those of ``python -m solver`` (:mod:`solver.cli`, whose ``run_command`` runs
both): 0 success, 1 failed samples where a sub-command says so, 2 usage error or bad input,
130 Ctrl-C, and 141 (128 + SIGPIPE) when stdout's reader closed the pipe early, as in
``cornersim validate DIR | head -1``: the command then stops quietly, nothing on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from cornersim import __version__
from cornersim.errors import CornersimError

#: Sub-command modules, in the order of the pipeline.
#: Each module must exist: the solver's command line is ``python -m solver solve``.
SUBCOMMAND_MODULES = ("render", "sense", "generate", "validate", "score", "study", "demo")


class _Parser(argparse.ArgumentParser):
    """Argument parser whose usage errors are one line and exit 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser with every available sub-command."""
    parser = _Parser(prog="cornersim", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"cornersim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(f"cornersim.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``cornersim`` command line; return the exit status."""
    from solver.cli import run_command

    return run_command(build_parser(), CornersimError, "cornersim", argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
