"""Dataset configuration: a TOML file with units in its key names, validated before any work.

Every key is known, typed and range-checked; an unknown key or a bad value is a
:class:`~cornersim.errors.CornersimError` naming the key (``section.key``). The validated config
is a plain nested dict with every default filled in, which is what ``dataset.json`` records.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from cornersim.errors import CornersimError
from cornersim.render.coatings import COATINGS
from cornersim.render.glass import DEFAULT_WAVELENGTH_NM
from cornersim.render.params import INTEGRATORS, MAX_SEED, MAX_SIDE
from cornersim.schema import Field, doc_table, validate
from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N


def _angle_list(x: list) -> bool:
    return len(x) > 0 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in x)


def _pose_list(x: list) -> bool:
    return len(x) > 0 and all(
        isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) for v in p)
        for p in x
    )


_TILT = {"lo": 0.0, "hi": 90.0, "hi_open": True, "unit": "deg"}

#: Section -> key -> :class:`~cornersim.schema.Field`; section "" is the top level.
SCHEMA: dict[str, dict[str, Field]] = {
    "": {
        "name": Field(kind=str, default="dataset", doc="dataset name", nonempty=True),
        "seed": Field(kind=int, default=0, doc="master seed (also the render seed)", lo=0,
                      hi=MAX_SEED),
        "samples": Field(kind=int, default=24, doc="number of samples (overridden by -n)", lo=1),
        "description": Field(kind=str, default="", doc="free text"),
    },
    "cube": {
        "l_mm": Field(kind=float, default=DEFAULT_L_MM, doc="apex to entrance face", unit="mm",
                      lo=0.0, lo_open=True),
        "n": Field(kind=float, default=DEFAULT_N, doc="refractive index (ignored when glass "
                   "is set)", lo=1.0, lo_open=True),
        "glass": Field(kind=str, default="", doc="named glass with a dispersion formula, '' "
                       "for n"),
        "wavelength_nm": Field(kind=float, default=DEFAULT_WAVELENGTH_NM, doc="wavelength",
                               unit="nm", lo=0.0, lo_open=True),
        "coating": Field(kind=str, default="tir", doc="back faces", choices=COATINGS),
        "ar_coating": Field(kind=bool, default=False, doc="anti-reflection coated entrance "
                            "face"),
    },
    "render": {
        "width_px": Field(kind=int, default=1024, doc="image width", unit="px", lo=1,
                          hi=MAX_SIDE),
        "height_px": Field(kind=int, default=1024, doc="image height", unit="px", lo=1,
                           hi=MAX_SIDE),
        "pixel_mm": Field(kind=float, default=0.02, doc="pixel pitch in object space",
                          unit="mm", lo=0.0, lo_open=True),
        "center_on": Field(kind=str, default="polygon", choices=("polygon", "apex"),
                           doc="image centre on the ideal polygon's centroid, or on the apex"),
        "center_x_mm": Field(kind=float, default=0.0, unit="mm",
                             doc="world x of the image centre relative to center_on"),
        "center_y_mm": Field(kind=float, default=0.0, unit="mm",
                             doc="world y of the image centre relative to center_on"),
        "integrator": Field(kind=str, default="specular", choices=INTEGRATORS,
                            doc="specular (deterministic) or path (Mitsuba's stock path "
                            "tracer)"),
        "spp": Field(kind=int, default=0, doc="samples per pixel, 0 for the integrator default",
                     lo=0),
        "variant": Field(kind=str, default="auto", doc="Mitsuba variant, 'auto' for llvm else "
                         "scalar"),
        "acceptance_deg": Field(kind=float, default=0.0, unit="deg", lo=0.0,
                                doc="detector acceptance half-angle; 0 for the default"),
    },
    "sensor": {
        "preset": Field(kind=str, default="default", doc="sensor preset name or TOML path",
                        nonempty=True),
        "exposure_scale": Field(kind=float, default=1.0, doc="multiplies the exposure",
                                lo=0.0, lo_open=True),
    },
    "poses": {
        "distribution": Field(kind=str, default="uniform", choices=("uniform", "grid", "list"),
                              doc="how poses are drawn"),
        "theta_max_deg": Field(kind=float, default=45.0, **_TILT,
                               doc="uniform: largest tilt (normals uniform on the cap)"),
        "theta_min_deg": Field(kind=float, default=0.0, **_TILT, doc="uniform: smallest tilt"),
        "phi_deg": Field(kind=list, default=[], unit="deg", doc="grid: azimuths"),
        "theta_deg": Field(kind=list, default=[], unit="deg", doc="grid: tilts"),
        "gamma_deg": Field(kind=list, default=[], unit="deg", doc="grid: rolls"),
        "list_deg": Field(kind=list, default=[], unit="deg",
                          doc="list: [[phi, theta, gamma], ...]"),
    },
}


def validate_config(raw: dict[str, Any]) -> dict[str, Any]:
    """Check a parsed config against :data:`SCHEMA` and fill in the defaults.

    Raises
    ------
    CornersimError
        Naming the first unknown key, wrong type or out-of-range value.
    """
    for key, value in raw.items():
        if isinstance(value, dict):
            if key not in SCHEMA or key == "":
                raise CornersimError(f"unknown config section [{key}]; known: "
                                     + ", ".join(s for s in SCHEMA if s))
        elif key not in SCHEMA[""]:
            raise CornersimError(f"unknown config key {key!r}; known top-level keys: "
                                 + ", ".join(SCHEMA[""]))
    top = {k: v for k, v in raw.items() if not isinstance(v, dict)}
    out = validate(top, SCHEMA[""], name="config key {key}")
    for section, keys in SCHEMA.items():
        if section:
            out[section] = validate(raw.get(section, {}), keys,
                                    name=f"config key {section}.{{key}}")
    _check_poses(out["poses"])
    return out


def config_table() -> str:
    """The Markdown table of every config key (``section.key``), generated from :data:`SCHEMA`."""
    return doc_table({f"{s}.{k}" if s else k: f for s, keys in SCHEMA.items()
                      for k, f in keys.items()})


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
    except UnicodeDecodeError as exc:
        raise CornersimError(f"config {path} is not UTF-8 text (byte {exc.start})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CornersimError(f"config {path} is not valid TOML: {exc}") from None
    return validate_config(raw)
