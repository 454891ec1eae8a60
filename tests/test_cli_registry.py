"""Every sub-command a ``--help`` lists is registered and answers ``--help`` (real processes)."""

import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _help(program: list[str], words: list[str]) -> str:
    env = {**os.environ, "COLUMNS": "200",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, *program, *words, "--help"], capture_output=True,
                         text=True, timeout=120, env=env, cwd=ROOT)
    assert out.returncode == 0, (words, out.stderr)
    assert out.stdout.startswith("usage:"), (words, out.stdout[:200])
    return out.stdout


def _listed(help_text: str) -> list[str]:
    """Sub-command names in a help text: 4-space-indented entries of "positional arguments"."""
    section = help_text.split("positional arguments:\n", 1)
    if len(section) == 1:
        return []
    body = section[1].split("\n\n", 1)[0]
    return [m.group(1) for m in re.finditer(r"^ {4}(\S+)", body, re.MULTILINE)]


def _walk(program: list[str], words: list[str]) -> list[tuple[str, ...]]:
    """Every command path below ``words``, each checked to answer --help with status 0."""
    found = []
    for name in _listed(_help(program, words)):
        found.append((*words, name))
        found += _walk(program, [*words, name])
    return found


@pytest.mark.parametrize("program, package", [
    (["-m", "cornersim"], "cornersim.cli"),
    (["-m", "solver"], "solver.cli"),
])
def test_every_listed_subcommand_answers_help(program, package):
    import importlib

    modules = importlib.import_module(package).SUBCOMMAND_MODULES
    paths = _walk(program, [])
    top = [p[0] for p in paths if len(p) == 1]
    # Every declared module registers its sub-command (none skipped), and nothing else is listed.
    assert top == list(modules)
    if package == "cornersim.cli":
        assert ("study", "pixel-size") in paths and ("study", "seed-figures") in paths
        assert "solve" not in top  # the solver's CLI is `python -m solver solve`


def test_unknown_subcommand_is_a_usage_error():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "cornersim", "solve"], capture_output=True,
                         text=True, timeout=120, env=env, cwd=ROOT)
    assert out.returncode == 2
    assert "invalid choice" in out.stderr and "Traceback" not in out.stderr
