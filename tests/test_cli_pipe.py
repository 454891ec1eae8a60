"""A reader that closes stdout's pipe early (``... | head -1``) stops the CLIs quietly.

Real processes on a real pipe whose read end is closed before the child starts, so that the
child's first write to stdout fails with EPIPE every time (no race with the reader).
"""

import os
import pathlib
import subprocess
import sys

import pytest

from solver.cli import PIPE_CLOSED_STATUS, quiet_on_closed_pipe

ROOT = pathlib.Path(__file__).resolve().parents[1]

FORWARD = ["-m", "solver", "forward", "--phi", "10", "--theta", "20", "--gamma", "5"]


def _run_into_closed_pipe(args: list[str], buffered: bool) -> subprocess.CompletedProcess:
    """Run ``python ARGS`` with stdout a pipe nobody reads; return its status and stderr."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT),
                                                        os.environ.get("PYTHONPATH", "")])}
    env.pop("PYTHONUNBUFFERED", None)
    if not buffered:
        env["PYTHONUNBUFFERED"] = "1"
    read_end, write_end = os.pipe()
    os.close(read_end)  # the reader is gone before the child writes anything
    try:
        proc = subprocess.run([sys.executable, *args], stdout=write_end,
                              stderr=subprocess.PIPE, text=True, timeout=120, env=env,
                              cwd=ROOT)
    finally:
        os.close(write_end)
    return proc


@pytest.mark.parametrize("buffered", [True, False], ids=["buffered", "unbuffered"])
def test_solver_forward_into_closed_pipe_exits_quietly(buffered):
    # Unbuffered, print() fails inside the sub-command; buffered, the flush at its end fails.
    proc = _run_into_closed_pipe(FORWARD, buffered)
    assert "Traceback" not in proc.stderr
    assert proc.stderr == ""
    assert proc.returncode == PIPE_CLOSED_STATUS == 141


@pytest.mark.parametrize("args", [
    ["-m", "cornersim", "study"],  # a cornersim sub-command printing its help on stdout
    ["-m", "solver", "--help"],  # argparse's --help: the pipe fails on the flush at SystemExit
    ["-m", "cornersim", "--help"],
], ids=["cornersim-study", "solver-help", "cornersim-help"])
def test_every_entry_point_into_closed_pipe_exits_quietly(args):
    # Buffered only: unbuffered, argparse's own print_help already swallows the OSError.
    proc = _run_into_closed_pipe(args, buffered=True)
    assert "Traceback" not in proc.stderr
    assert proc.stderr == ""
    assert proc.returncode == PIPE_CLOSED_STATUS


def test_forward_into_open_pipe_is_unchanged():
    # The guard changes nothing while the reader stays: the JSON line and status 0.
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, *FORWARD], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    line = proc.stdout.readline()
    proc.stdout.close()
    err = proc.stderr.read()
    proc.stderr.close()
    assert proc.wait(timeout=120) == 0
    assert line.startswith('{"vertices_mm"') and line.endswith("}\n")
    assert err == ""


def test_guard_passes_status_and_other_broken_pipes_through():
    assert quiet_on_closed_pipe(lambda: 3) == 3

    def other_pipe() -> int:  # e.g. a worker's pipe; stdout (pytest's capture) is still open
        raise BrokenPipeError(32, "Broken pipe")

    with pytest.raises(BrokenPipeError):
        quiet_on_closed_pipe(other_pipe)
