"""The solver package stands alone: it never imports mitsuba, drjit or cornersim."""

import ast
import pathlib
import subprocess
import sys

FORBIDDEN = {"mitsuba", "drjit", "cornersim"}
SOLVER = pathlib.Path(__file__).resolve().parents[1] / "solver"


def test_solver_sources_do_not_import_the_simulator():
    offenders = []
    for path in SOLVER.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in FORBIDDEN]
    assert offenders == []


def test_importing_every_solver_module_loads_no_simulator_module():
    # pkgutil.walk_packages recurses into the subpackages (solver.invert, solver.measure, ...).
    code = (
        "import pkgutil, sys, importlib, solver\n"
        "seen = []\n"
        "for m in pkgutil.walk_packages(solver.__path__, 'solver.'):\n"
        "    if m.name != 'solver.__main__':\n"
        "        importlib.import_module(m.name)\n"
        "        seen.append(m.name)\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {sorted(FORBIDDEN)!r})\n"
        "print(','.join(bad))\n"
        "print(','.join(seen))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    bad, seen = out.stdout.splitlines()
    assert bad == ""
    # Every module file under solver/ was imported, subpackages included.
    files = {
        ".".join(("solver", *p.relative_to(SOLVER).with_suffix("").parts)).removesuffix(
            ".__init__")
        for p in SOLVER.rglob("*.py")
    }
    files -= {"solver", "solver.__main__"}
    assert files <= set(seen.split(","))
    assert {"solver.invert.fast", "solver.measure.profile"} <= files
