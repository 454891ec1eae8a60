"""The solver package stands alone: it never imports mitsuba, drjit or cornersim."""

import ast
import json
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


#: Distributions that only the simulator's extra (`cornersim[render]`) brings.
SIMULATOR_ONLY = ("mitsuba", "drjit", "cornersim", "OpenEXR", "matplotlib", "pandas", "pyarrow",
                  "tqdm", "ray", "datasets")

_BLOCKER = """
import importlib.abc, sys
BLOCKED = set({blocked!r})
class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in BLOCKED:
            raise ImportError(f'{{name}} is not installed (blocked by the test)')
        return None
sys.meta_path.insert(0, Blocker())
"""


def test_solver_runs_with_its_core_dependencies_alone(tmp_path):
    """What `pip install .` gives (numpy, scipy, OpenCV): every solver module imports, and the
    solver's command line forwards a pose and solves a PNG with the simulator's packages
    unimportable."""
    import cv2
    import numpy as np

    from solver.conventions import rotation_matrix
    from solver.cube_corner import CubeCorner
    from solver.forward import returned_polygon
    from solver.raster import coverage

    poly = returned_polygon(rotation_matrix(*np.deg2rad([10.0, 20.0, 0.0])), CubeCorner(4.0))
    img = 100 + 3000 * coverage(poly.vertices, 256, 256, 0.04, (float(poly.centroid[0]),
                                                              float(poly.centroid[1])))
    png = tmp_path / "cc.png"
    cx, cy = float(poly.centroid[0]), float(poly.centroid[1])
    cv2.imwrite(str(png), np.round(img).astype(np.uint16))
    code = _BLOCKER.format(blocked=SIMULATOR_ONLY) + (
        "import importlib, json, pkgutil, solver\n"
        "for m in pkgutil.walk_packages(solver.__path__, 'solver.'):\n"
        "    if m.name != 'solver.__main__':\n"
        "        importlib.import_module(m.name)\n"
        "from solver.cli import main\n"
        "assert main(['forward', '--phi', '10', '--theta', '20', '--gamma', '0', '--json']) == 0\n"
        f"assert main(['solve', {str(png)!r}, '--pixel-size', '0.04', '--l', '4',\n"
        f"             '--center-x', '{cx!r}', '--center-y', '{cy!r}',\n"
        "             '--json']) == 0\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    record = json.loads(out.stdout.strip().splitlines()[-1])
    assert record["status"] == "ok", record
    # 12-bit-like noise-free image of a 4 mm part at 0.04 mm: the solver is exact to well
    # below an arcsecond on ideal images (tests/test_solve_cli.py); 1 arcsec catches a wrong
    # answer without depending on the last digits.
    assert abs(record["theta_deg"] - 20.0) * 3600 < 1.0


def test_core_dependencies_are_the_solvers():
    """`pip install .` installs numpy, scipy and OpenCV only; the simulator is an extra."""
    import tomllib

    meta = tomllib.loads((SOLVER.parent / "pyproject.toml").read_text())["project"]
    names = {d.split(">")[0].split("=")[0].split("[")[0].strip() for d in meta["dependencies"]}
    assert names == {"numpy", "scipy", "opencv-python-headless"}
    render = " ".join(meta["optional-dependencies"]["render"])
    assert "mitsuba" in render and "drjit" in render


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


CORNERSIM = SOLVER.parent / "cornersim"

#: What each part of cornersim may import from cornersim (docs/architecture.md). The generic
#: helpers import nothing above them; the stages (render, optics, sensor, scoring) import no
#: other stage; only the pipeline composes them; the adapters (dataset, validate, study, cli)
#: sit on top. Every part may import `solver`.
CORNERSIM_LAYERS = {
    "errors": set(),
    "atomic": {"errors"},
    "io": {"atomic", "errors", "png"},
    "png": {"errors"},
    "preview": {"errors", "io"},
    "schema": {"errors"},
    # render parses the polarisation/spectrum options and takes the Jones elements and the
    # wavelength quadrature from polarization, which takes the glass and metal data from render.
    "render": {"__version__", "errors", "io", "polarization", "schema"},
    "optics": {"errors"},
    "polarization": {"errors", "render"},
    "sensor": {"errors", "io", "schema"},
    "scoring": {"errors"},
    "bounds": {"errors", "sensor"},
    "pipeline": {"errors", "optics", "render", "scoring", "sensor"},
    "dataset": {"__version__", "atomic", "bounds", "errors", "io", "optics", "pipeline",
                "polarization", "preview", "render", "schema", "sensor"},
    "report": {"atomic", "bounds", "dataset", "errors", "io", "preview", "scoring", "study"},
    "predictions": {"dataset", "errors", "report"},
    "validate": {"atomic", "bounds", "dataset", "errors", "io", "pipeline", "report",
                 "scoring", "sensor", "study"},
    "study": {"atomic", "bounds", "dataset", "errors", "io", "optics", "pipeline", "render",
              "schema", "scoring", "sensor"},
    "cli": None,  # the command line may import anything
    "__main__": {"cli"},
    "__init__": set(),
}


def _cornersim_imports() -> dict[str, set[str]]:
    found: dict[str, set[str]] = {}
    for path in CORNERSIM.rglob("*.py"):
        rel = path.relative_to(CORNERSIM).parts
        unit = rel[0].removesuffix(".py")
        deps = found.setdefault(unit, set())
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
                if node.module == "cornersim":
                    names = [f"cornersim.{a.name}" for a in node.names]
            else:
                continue
            deps |= {n.split(".")[1] for n in names
                     if n.startswith("cornersim.") and n.split(".")[1] != unit}
    return found


def test_cornersim_parts_import_only_their_layers():
    found = _cornersim_imports()
    assert set(found) <= set(CORNERSIM_LAYERS), "a new part: add it to docs/architecture.md"
    bad = {unit: sorted(deps - CORNERSIM_LAYERS[unit]) for unit, deps in found.items()
           if CORNERSIM_LAYERS[unit] is not None and deps - CORNERSIM_LAYERS[unit]}
    assert bad == {}


def test_the_stages_do_not_import_each_other():
    stages = {"render", "optics", "sensor", "scoring"}
    found = _cornersim_imports()
    assert {unit: found[unit] & stages for unit in stages} == {unit: set() for unit in stages}
