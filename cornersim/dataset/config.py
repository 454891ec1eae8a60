"""Dataset configuration: a TOML file with units in its key names, validated before any work.

Every key is known, typed and range-checked; an unknown key or a bad value is a
:class:`~cornersim.errors.CornersimError` naming the key (``section.key``). The validated config
is a plain nested dict with every default filled in, which is what ``dataset.json`` records.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cornersim.errors import CornersimError
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N


@dataclass(frozen=True)
class Key:
    """One configuration key: its type, default, check and meaning (with unit)."""

    kind: type | tuple[type, ...]
    default: Any
    check: Callable[[Any], bool] | None
    doc: str


def _positive(x: float) -> bool:
    return math.isfinite(x) and x > 0


def _angle_list(x: list) -> bool:
    return len(x) > 0 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in x)


def _pose_list(x: list) -> bool:
    return len(x) > 0 and all(
        isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) for v in p)
        for p in x
    )


SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key(str, "dataset", lambda s: bool(s.strip()), "dataset name"),
        "seed": Key(int, 0, lambda s: s >= 0, "master seed (non-negative integer)"),
        "samples": Key(int, 24, lambda n: n >= 1, "number of samples (overridden by -n)"),
        "description": Key(str, "", None, "free text"),
    },
    "cube": {
        "l_mm": Key((int, float), DEFAULT_L_MM, _positive, "apex to entrance face, mm"),
        "n": Key((int, float), DEFAULT_N, lambda n: math.isfinite(n) and n > 1,
                 "refractive index (ignored when glass is set)"),
        "glass": Key(str, "", None, "named glass with a dispersion formula, '' for n"),
        "wavelength_nm": Key((int, float), 632.8, _positive, "wavelength, nm"),
        "coating": Key(str, "tir", lambda s: s in ("tir", "silver", "aluminium"),
                       "back faces: tir | silver | aluminium"),
        "ar_coating": Key(bool, False, None, "anti-reflection coated entrance face"),
    },
    "render": {
        "width_px": Key(int, 1024, lambda n: 1 <= n <= 16384, "image width, pixels"),
        "height_px": Key(int, 1024, lambda n: 1 <= n <= 16384, "image height, pixels"),
        "pixel_mm": Key((int, float), 0.02, _positive, "pixel pitch in object space, mm"),
        "center_on": Key(str, "polygon", lambda s: s in ("polygon", "apex"),
                         "image centre on the ideal polygon's centroid, or on the apex"),
        "center_x_mm": Key((int, float), 0.0, math.isfinite,
                           "world x of the image centre relative to center_on, mm"),
        "center_y_mm": Key((int, float), 0.0, math.isfinite,
                           "world y of the image centre relative to center_on, mm"),
        "integrator": Key(str, "specular", lambda s: s in ("specular", "path"),
                          "specular (deterministic) | path (Mitsuba's stock path tracer)"),
        "spp": Key(int, 0, lambda n: n >= 0, "samples per pixel, 0 for the integrator default"),
        "variant": Key(str, "auto", None, "Mitsuba variant, 'auto' for llvm else scalar"),
        "acceptance_deg": Key((int, float), 0.0, lambda a: math.isfinite(a) and a >= 0,
                              "detector acceptance half-angle, deg; 0 for the default"),
    },
    "sensor": {
        "preset": Key(str, "default", lambda s: bool(s), "sensor preset name or TOML path"),
        "exposure_scale": Key((int, float), 1.0, _positive, "multiplies the exposure"),
    },
    "poses": {
        "distribution": Key(str, "uniform", lambda s: s in ("uniform", "grid", "list"),
                            "uniform | grid | list"),
        "theta_max_deg": Key((int, float), 45.0, lambda t: 0 <= t < 90,
                             "uniform: largest tilt, deg (normals uniform on the cap)"),
        "theta_min_deg": Key((int, float), 0.0, lambda t: 0 <= t < 90,
                             "uniform: smallest tilt, deg"),
        "phi_deg": Key(list, [], None, "grid: azimuths, deg"),
        "theta_deg": Key(list, [], None, "grid: tilts, deg"),
        "gamma_deg": Key(list, [], None, "grid: rolls, deg"),
        "list_deg": Key(list, [], None, "list: [[phi, theta, gamma], ...], deg"),
    },
}


def _check_value(where: str, spec: Key, value: Any) -> Any:
    kinds = spec.kind if isinstance(spec.kind, tuple) else (spec.kind,)
    if isinstance(value, bool) and bool not in kinds:
        raise CornersimError(f"config key {where}: expected {spec.doc}, got {value!r}")
    if not isinstance(value, kinds):
        raise CornersimError(f"config key {where}: expected {spec.doc}, got {value!r}")
    if spec.check is not None and not spec.check(value):
        raise CornersimError(f"config key {where}: value {value!r} out of range ({spec.doc})")
    return float(value) if float in kinds and not isinstance(value, bool) else value


def validate_config(raw: dict[str, Any]) -> dict[str, Any]:
    """Check a parsed config against :data:`SCHEMA` and fill in the defaults.

    Raises
    ------
    CornersimError
        Naming the first unknown key, wrong type or out-of-range value.
    """
    out: dict[str, Any] = {}
    for key, value in raw.items():
        if isinstance(value, dict):
            if key not in SCHEMA or key == "":
                raise CornersimError(f"unknown config section [{key}]; known: "
                                     + ", ".join(s for s in SCHEMA if s))
        elif key not in SCHEMA[""]:
            raise CornersimError(f"unknown config key {key!r}; known top-level keys: "
                                 + ", ".join(SCHEMA[""]))
    for section, keys in SCHEMA.items():
        given = raw if section == "" else raw.get(section, {})
        target = out if section == "" else out.setdefault(section, {})
        for key, value in given.items():
            if section == "" and isinstance(value, dict):
                continue
            if key not in keys:
                raise CornersimError(f"unknown config key {section}.{key}; known: "
                                     + ", ".join(keys))
            target[key] = _check_value(f"{section}.{key}" if section else key, keys[key], value)
        for key, spec in keys.items():
            target.setdefault(key, spec.default)
    _check_poses(out["poses"])
    return out


def _check_poses(poses: dict[str, Any]) -> None:
    kind = poses["distribution"]
    if kind == "uniform" and poses["theta_min_deg"] > poses["theta_max_deg"]:
        raise CornersimError("config key poses.theta_min_deg: larger than poses.theta_max_deg")
    if kind == "grid":
        for key in ("phi_deg", "theta_deg", "gamma_deg"):
            if not _angle_list(poses[key]):
                raise CornersimError(f"config key poses.{key}: a grid needs a non-empty list of "
                                     "finite angles in degrees")
        if not all(0 <= t < 90 for t in poses["theta_deg"]):
            raise CornersimError("config key poses.theta_deg: tilts must be in [0, 90) degrees")
    if kind == "list":
        if not _pose_list(poses["list_deg"]):
            raise CornersimError("config key poses.list_deg: needs [[phi, theta, gamma], ...] "
                                 "in degrees")
        if not all(0 <= p[1] < 90 for p in poses["list_deg"]):
            raise CornersimError("config key poses.list_deg: tilts must be in [0, 90) degrees")


def load_config(path: str | Path) -> dict[str, Any]:
    """Read and validate a dataset config TOML file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CornersimError(f"cannot read config {path}: {exc.strerror}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CornersimError(f"config {path} is not valid TOML: {exc}") from None
    return validate_config(raw)
