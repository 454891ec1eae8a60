"""Sensor presets: TOML files of :class:`~cornersim.sensor.params.SensorParams` keys.

A sensor file holds the keys of :class:`SensorParams` at top level (units are in the key
names). The optional key ``base`` names a preset whose values the file starts from, so a user
file may change only a few keys::

    base = "default"
    exposure_time_s = 0.004
    sensor_seed = 7

The shipped presets live in ``cornersim/sensors/*.toml``.
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

from cornersim.errors import CornersimError
from cornersim.sensor.params import SensorParams

#: Keys a sensor file may hold.
KEYS = tuple(f.name for f in dataclasses.fields(SensorParams))


def known_presets() -> list[str]:
    """Names of the shipped presets, sorted."""
    folder = resources.files("cornersim") / "sensors"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CornersimError(f"{source}: invalid TOML: {exc}") from None


def params_from_mapping(data: Mapping[str, Any], source: str = "sensor",
                        _depth: int = 0) -> SensorParams:
    """Build :class:`SensorParams` from a mapping of sensor keys.

    Parameters
    ----------
    data : Mapping
        Sensor keys (those of :class:`SensorParams`, plus ``base``).
    source : str
        Where the mapping came from, for error messages.

    Raises
    ------
    CornersimError
        For an unknown key (naming it), an out-of-range value or an unknown base preset.
    """
    values: dict[str, Any] = {}
    for key in data:
        if key != "base" and key not in KEYS:
            near = difflib.get_close_matches(key, KEYS, n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            raise CornersimError(f"{source}: unknown sensor key '{key}'{hint}")
    if "base" in data:
        base = data["base"]
        if not isinstance(base, str):
            raise CornersimError(f"{source}: sensor key 'base' must be a preset name")
        if _depth > 4:
            raise CornersimError(f"{source}: 'base' chain too deep")
        values.update(load_preset(base, _depth=_depth + 1).to_dict())
        # a file that names its own photon source replaces the base's one
        if "photons_per_pixel" in data or "beam_power_w" in data or "beam_area_mm2" in data:
            for key in ("photons_per_pixel", "beam_power_w", "beam_area_mm2"):
                values[key] = None
    values.update({k: v for k, v in data.items() if k != "base"})
    try:
        return SensorParams(**values)
    except CornersimError as exc:
        raise CornersimError(f"{source}: {exc}") from None


def load_preset(name: str, _depth: int = 0) -> SensorParams:
    """Load a shipped preset by name.

    Raises
    ------
    CornersimError
        If there is no such preset; the message lists the known ones.
    """
    known = known_presets()
    if name not in known:
        raise CornersimError(f"unknown sensor preset '{name}' (known presets: {', '.join(known)})")
    text = (resources.files("cornersim") / "sensors" / f"{name}.toml").read_text("utf-8")
    data = _parse_toml(text, f"sensor preset '{name}'")
    data.setdefault("name", name)
    return params_from_mapping(data, f"sensor preset '{name}'", _depth)


def load_sensor_file(path: str | Path) -> SensorParams:
    """Load a sensor TOML file (its ``name`` defaults to the file stem)."""
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as exc:
        raise CornersimError(f"cannot read sensor file {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CornersimError(f"sensor file {path} is not UTF-8 text") from None
    data = _parse_toml(text, str(path))
    data.setdefault("name", path.stem)
    return params_from_mapping(data, str(path))


def is_sensor_file(sensor: object) -> bool:
    """Whether ``sensor`` names a TOML file (a Path, or a string ending in ``.toml`` or holding
    a ``/``) rather than a preset: the rule of :func:`resolve_sensor`."""
    return isinstance(sensor, Path) or (isinstance(sensor, str)
                                        and (sensor.endswith(".toml") or "/" in sensor))


def resolve_sensor(sensor: str | Path | SensorParams) -> SensorParams:
    """Sensor parameters from a preset name, a ``.toml`` path or ready parameters."""
    if isinstance(sensor, SensorParams):
        return sensor
    if is_sensor_file(sensor):
        return load_sensor_file(sensor)
    if not isinstance(sensor, str):
        raise CornersimError(f"sensor must be a preset name, a .toml path or SensorParams, "
                             f"got {type(sensor).__name__}")
    return load_preset(sensor)
