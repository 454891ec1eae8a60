"""The ``python -m solver`` command line.

Sub-commands live in modules of this package, each exposing ``register(subparsers)`` that adds
its parser and sets ``func`` (taking the parsed arguments, returning the exit status).
Usage errors and bad input give one line on stderr and exit status 2, never a traceback.

Exit statuses (shared by ``python -m solver`` and ``cornersim``, both run through
:func:`run_command`): 0 success, 1 where a sub-command documents it (e.g. failed samples),
2 usage error or bad input, 130 Ctrl-C, and 141 (128 + SIGPIPE, what a shell reports for a
program killed by SIGPIPE) when the reader of stdout closed the pipe early, as in
``python -m solver forward ... | head -1``: the command then stops quietly, with nothing on
stderr, and the rest of its output goes to ``os.devnull``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable

from solver.errors import SolverError

#: Sub-commands, in the order they are listed in ``--help``; each is the module
#: ``solver.cli.NAME`` with "-" read as "_".
SUBCOMMAND_MODULES = ("forward", "solve", "edge-lines")

#: Exit status when the reader of stdout closed the pipe: 128 + SIGPIPE (13).
PIPE_CLOSED_STATUS = 141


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
    ``PROG COMMAND: error: ...`` on stderr, exit 2. Ctrl-C: exit 130. Stdout's reader gone
    (a closed pipe): exit :data:`PIPE_CLOSED_STATUS`, quietly. Shared by ``python -m solver``
    and ``cornersim``.
    """
    return quiet_on_closed_pipe(lambda: _run_parsed(parser, errors, prog, argv))


def _run_parsed(parser: argparse.ArgumentParser, errors: type[Exception] | tuple,
                prog: str, argv: list[str] | None) -> int:
    """:func:`run_command` without the closed-pipe guard."""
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


def quiet_on_closed_pipe(run: Callable[[], int]) -> int:
    """Call ``run()``; when stdout's reader has closed the pipe, stop without a traceback.

    The pattern of the Python documentation (``signal`` module, "Note on SIGPIPE"): stdout
    is flushed inside the guard, so that a write the buffer held back fails here and not at
    interpreter exit; on :class:`BrokenPipeError` the stdout file descriptor is pointed at
    ``os.devnull``, so that the final flush at exit has nowhere to fail. A
    :class:`BrokenPipeError` from another pipe (stdout still open) and any other exception
    pass through unchanged.

    Parameters
    ----------
    run
        The command, returning its exit status; it may raise :class:`SystemExit` (argparse's
        ``--help``, ``--version`` and usage errors), which passes through.

    Returns
    -------
    int
        ``run()``'s status, or :data:`PIPE_CLOSED_STATUS` when stdout's pipe was closed.
    """
    try:
        try:
            status = run()
        except SystemExit:
            _flush_stdout()
            raise
        _flush_stdout()
        return status
    except BrokenPipeError:
        fd = _stdout_fd()
        if fd is None or not _pipe_closed(fd):
            raise
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
        return PIPE_CLOSED_STATUS


def _flush_stdout() -> None:
    """Flush stdout, where there is one (``pythonw`` has none)."""
    if sys.stdout is not None:
        sys.stdout.flush()


def _stdout_fd() -> int | None:
    """Stdout's file descriptor, or None where it has none (e.g. a test's capture)."""
    try:
        return sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return None


def _pipe_closed(fd: int) -> bool:
    """Whether writing to ``fd`` fails because its reader is gone (poll reports an error).

    Where ``select.poll`` is missing (Windows), a broken pipe is taken to be stdout's.
    """
    import select

    if not hasattr(select, "poll"):
        return True
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(events & (select.POLLERR | select.POLLHUP) for _, events in poller.poll(0))


def main(argv: list[str] | None = None) -> int:
    """Run the command line and return its exit status."""
    return run_command(build_parser(), SolverError, "solver", argv)
