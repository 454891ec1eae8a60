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
    code = (
        "import pkgutil, sys, importlib, solver\n"
        "for m in pkgutil.walk_packages(solver.__path__, 'solver.'):\n"
        "    if m.name != 'solver.__main__':\n"
        "        importlib.import_module(m.name)\n"
        f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {sorted(FORBIDDEN)!r})\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


SENSOR = SOLVER.parent / "cornersim" / "sensor"

#: The sensor package's layers: a module may import only the modules listed for it.
SENSOR_LAYERS = {
    "params": set(),
    "fixed_pattern": {"params"},
    "psf": {"params"},
    "model": {"params", "fixed_pattern", "psf"},
    "emva": set(),
    "presets": {"params"},
}


def test_sensor_modules_depend_one_way():
    """params <- fixed_pattern, psf <- model: no import cycle, also not inside functions."""
    found = {}
    for name in SENSOR_LAYERS:
        path = SENSOR / f"{name}.py"
        deps = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            deps |= {n.split(".")[2] for n in names if n.startswith("cornersim.sensor.")}
        found[name] = deps
    assert found == SENSOR_LAYERS
