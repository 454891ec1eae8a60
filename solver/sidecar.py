"""Camera, cube and optics parameters from an image's label (cornersim's JSON sidecar).

A cornersim render writes ``NAME.exr`` with ``NAME.json`` beside it; a dataset keeps
``images/NNNNNN.png`` with ``labels/NNNNNN.json``. :func:`find_label` finds that file for an
image, :func:`label_values` reads from it what the solver needs (pixel size, image centre,
``l``, ``n`` and the optical system), so that no value has to be copied by hand. The solver
needs nothing else of the label, and never its ground truth.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

from solver.cube_corner import CubeCorner
from solver.errors import SolverError


def find_label(image: str | os.PathLike) -> Path | None:
    """The sidecar label of ``image``: ``NAME.json`` beside it, else, for an image in a
    dataset's ``images/`` folder, ``labels/NAME.json``; None when neither exists."""
    path = Path(image)
    beside = path.with_suffix(".json")
    if beside.is_file() and beside != path:
        return beside
    if path.parent.name == "images":
        in_dataset = path.parent.parent / "labels" / f"{path.stem}.json"
        if in_dataset.is_file():
            return in_dataset
    return None


def read_label(path: str | os.PathLike) -> dict[str, Any]:
    """The label at ``path`` as a dict.

    Raises
    ------
    SolverError
        One line, when the file cannot be read or is not a JSON object.
    """
    try:
        data = json.loads(Path(path).read_bytes().decode("utf-8"))
    except OSError as exc:
        raise SolverError(f"cannot read label {path}: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise SolverError(f"label {path} is corrupt: not JSON text") from None
    if not isinstance(data, dict):
        raise SolverError(f"label {path} is corrupt: not a JSON object")
    return data


def _number(label: dict[str, Any], key: str, path: Any) -> float | None:
    value = label.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SolverError(f"label {path}: {key} is {value!r}, not a finite number")
    return float(value)


def label_values(label: dict[str, Any], path: Any = "<label>") -> dict[str, Any]:
    """What the solver takes from a label: ``pixel_mm``, ``center_x``, ``center_y``, ``l``,
    ``n``, ``cube`` (a real corner's whole description, the fields of
    :class:`solver.cube_corner.CubeCorner`; see :func:`cube_of`) and ``optics`` (a dict of
    :class:`solver.optics.OpticalSystem` fields, or None for the ideal geometric image); only
    the keys the label has.

    Raises
    ------
    SolverError
        When a present key has a value of the wrong kind.
    """
    out: dict[str, Any] = {}
    for key, name in (("pixel_mm", "pixel_mm"), ("l_mm", "l"), ("n", "n")):
        v = _number(label, key, path)
        if v is not None:
            out[name] = v
    centre = label.get("image_center_mm")
    if centre is not None:
        if not (isinstance(centre, list) and len(centre) == 2
                and all(isinstance(c, int | float) and math.isfinite(c) for c in centre)):
            raise SolverError(f"label {path}: image_center_mm is {centre!r}, not [x, y] in mm")
        out["center_x"], out["center_y"] = float(centre[0]), float(centre[1])
    cube = label.get("cube")
    if cube is not None:
        if not isinstance(cube, dict):
            raise SolverError(f"label {path}: cube is {cube!r}, not a cube-corner description")
        out["cube"] = cube
    optics = label.get("optics")
    if isinstance(optics, dict):
        if optics.get("model") == "diffraction":
            fields = ("na", "wavelength_nm", "illumination", "defocus", "focus_mm", "fill_factor",
                      "spectrum")
            out["optics"] = {k: optics[k] for k in fields if k in optics}
        elif optics.get("model") == "ideal":
            out["optics"] = None
    return out


def cube_of(values: dict[str, Any], path: Any = "<label>") -> CubeCorner:
    """The :class:`CubeCorner` of :func:`label_values` (plus any options merged into them):
    the label's ``cube`` description with ``l`` and ``n`` from ``values`` (a hollow corner
    keeps n = 1) and ``chamfer_mm`` where given (``--chamfer``), or the ideal triangle of ``l``
    and ``n``.

    Raises
    ------
    SolverError
        One line, for a description that is not a valid corner.
    """
    cube = values.get("cube") or {}
    fields = {f.name for f in dataclasses.fields(CubeCorner)}
    unknown = sorted(set(cube) - fields)
    if unknown:
        raise SolverError(f"label {path}: cube has unknown keys {', '.join(unknown)}")
    spec = {k: tuple(v) if isinstance(v, list) else v for k, v in cube.items()}
    spec["l"] = values["l"]
    if not spec.get("hollow", False):
        spec["n"] = values["n"]
    if values.get("chamfer_mm") is not None:  # an option given over the label's
        spec["chamfer_mm"] = values["chamfer_mm"]
    return CubeCorner(**spec)
