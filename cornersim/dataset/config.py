"""Dataset configuration: a TOML file with units in its key names, validated before any work.

Every key is known, typed and range-checked; an unknown key or a bad value is a
:class:`~cornersim.errors.CornersimError` naming the key (``section.key``). The validated config
is a plain nested dict with every default filled in, which is what ``dataset.json`` records,
except for the keys added after the first dataset format (:data:`LATE_KEYS`): those are recorded
only where they differ from their default, so a config that does not use them records the same
``config.json`` bytes as before they existed and its datasets still resume. Read any key with
:func:`setting`, which fills the default back in. One key's absence means different things in
a config and in a record (:data:`RECORD_DEFAULTS`): a config without ``[optics]`` images through
the diffraction-limited stop, a record without it was made with the ideal geometric image.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from cornersim.dataset.imperfections import CUBE_KEYS, CUTS, NUISANCE_KEYS
from cornersim.errors import CornersimError
from cornersim.render.coatings import COATINGS
from cornersim.render.glass import DEFAULT_WAVELENGTH_NM
from cornersim.render.params import INTEGRATORS, MAX_SEED, MAX_SIDE
from cornersim.schema import Field, doc_table, validate
from solver.cube_corner import CHAMFER_FINISHES, DEFAULT_L_MM, DEFAULT_N


def _angle_list(x: list) -> bool:
    return len(x) > 0 and all(isinstance(v, (int, float)) and math.isfinite(v) for v in x)


def _pose_list(x: list) -> bool:
    return len(x) > 0 and all(
        isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) for v in p)
        for p in x
    )


_TILT = {"lo": 0.0, "hi": 90.0, "hi_open": True, "unit": "deg"}
_ANGLE = {"lo": -360.0, "hi": 360.0, "unit": "deg"}


def _distribution(default: Any, doc: str, unit: str = "", **item: Any) -> Field:
    """A per-sample random parameter (:data:`cornersim.schema.DISTRIBUTIONS`)."""
    strings = item.pop("strings", False)
    kind = str if strings or isinstance(default, str) else float
    return Field(kind=dict, default=None if default == "" else {"fixed": default}, doc=doc,
                 unit=unit, optional=default == "", item=Field(kind=kind, unit=unit, **item))


#: Section -> key -> :class:`~cornersim.schema.Field`; section "" is the top level.
SCHEMA: dict[str, dict[str, Field]] = {
    "": {
        "name": Field(kind=str, default="dataset", doc="dataset name", nonempty=True),
        "seed": Field(kind=int, default=0, doc="master seed (also the render seed)", lo=0,
                      hi=MAX_SEED),
        "samples": Field(kind=int, default=24, doc="number of samples (overridden by -n)", lo=1),
        "description": Field(kind=str, default="", doc="free text"),
        "license": Field(kind=str, default="", doc="licence of the dataset for its card "
                         "(README.md), e.g. 'cc-by-4.0'; '' writes 'unknown'"),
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
        "distribution": Field(kind=str, default="uniform",
                              choices=("uniform", "so3", "grid", "list"),
                              doc="how poses are drawn: uniform (normals uniform on the zone), "
                              "so3 (rotations uniform on SO(3) where light returns), grid, list"),
        "theta_max_deg": Field(kind=float, default=45.0, **_TILT,
                               doc="uniform: largest tilt (normals uniform on the cap)"),
        "theta_min_deg": Field(kind=float, default=0.0, **_TILT, doc="uniform: smallest tilt"),
        "phi_min_deg": Field(kind=float, default=0.0, **_ANGLE,
                             doc="uniform, so3: smallest tilt azimuth"),
        "phi_max_deg": Field(kind=float, default=360.0, **_ANGLE,
                             doc="uniform, so3: largest tilt azimuth"),
        "gamma_min_deg": Field(kind=float, default=-60.0, lo=-60.0, hi=60.0, unit="deg",
                               doc="uniform, so3: smallest roll (canonical rolls are in "
                               "[-60, 60))"),
        "gamma_max_deg": Field(kind=float, default=60.0, lo=-60.0, hi=60.0, unit="deg",
                               doc="uniform, so3: largest roll"),
        "phi_deg": Field(kind=list, default=[], unit="deg", doc="grid: azimuths"),
        "theta_deg": Field(kind=list, default=[], unit="deg", doc="grid: tilts"),
        "gamma_deg": Field(kind=list, default=[], unit="deg", doc="grid: rolls"),
        "list_deg": Field(kind=list, default=[], unit="deg",
                          doc="list: [[phi, theta, gamma], ...]"),
    },
    "nuisance": {
        "apex_x_mm": _distribution(0.0, "per-sample world x offset of the apex (t_x)", "mm",
                                   lo=-1e3, hi=1e3),
        "apex_y_mm": _distribution(0.0, "per-sample world y offset of the apex (t_y)", "mm",
                                   lo=-1e3, hi=1e3),
        "exposure_scale": _distribution(1.0, "per-sample factor on sensor.exposure_scale",
                                        lo=0.0, lo_open=True, hi=1e6),
        "sensor_preset": _distribution("", "per-sample sensor preset name or TOML path; "
                                       "none: sensor.preset", strings=True, nonempty=True),
        "focus_mm": _distribution(0.0, "per-sample shift of the best-focus plane, added to "
                                  "optics.focus_mm (diffraction optics only)", "mm",
                                  lo=-1e2, hi=1e2),
    },
    "preview": {
        "outline": Field(kind=bool, default=False,
                         doc="draw the ideal polygon's outline on previews/NNNNNN.png"),
    },
    "optics": {
        "model": Field(kind=str, default="diffraction", choices=("ideal", "diffraction"),
                       doc="imaging optics: diffraction at the stop (docs/optics.md), or "
                           "'ideal', the geometric image (what a record without it means)"),
        "na": Field(kind=float, default=0.0, lo=0.0, hi=1.0, hi_open=True,
                    doc="object-side NA of the telecentric stop; 0: the render's "
                        "acceptance_deg as asin(NA) (one stop)"),
        "illumination": Field(kind=str, default="incoherent",
                              choices=("incoherent", "coherent"),
                              doc="incoherent (LED) or coherent (laser)"),
        "defocus": Field(kind=bool, default=True,
                         doc="defocus across the tilted entrance face"),
        "focus_mm": Field(kind=float, default=0.0, lo=-1e3, hi=1e3, unit="mm",
                          doc="best-focus plane from B, > 0 nearer the lens"),
        "fill_factor": Field(kind=float, default=1.0, lo=0.0, lo_open=True, hi=1.0,
                             doc="active area fraction of a pixel"),
    },
    "polarization": {
        "source": Field(kind=str, default="", doc="source state: unpolarized, linear:DEG or "
                        "circular; '' with analyzer and waveplate '' for the scalar renderer"),
        "analyzer": Field(kind=str, default="", doc="none, linear:DEG or pbs:DEG ('': none)"),
        "waveplate": Field(kind=str, default="", doc="quarter:DEG ('': no plate)"),
    },
    "spectrum": {
        "source": Field(kind=str, default="", doc="laser:NM, led:NM:FWHM or FILE.csv (replaces "
                        "cube.wavelength_nm); '' for one wavelength"),
        "nodes": Field(kind=int, default=2, lo=1, hi=39,
                       doc="wavelength quadrature nodes (N + 1 more for the stated error)"),
    },
}

# The cube corner's imperfections (cornersim.dataset.imperfections): [cube] keys and [nuisance]
# distributions, all late keys (recorded only where they differ from their default).
SCHEMA["cube"].update({
    "cut": Field(kind=str, default=CUBE_KEYS["cut"][0], doc=CUBE_KEYS["cut"][2], choices=CUTS),
    "diameter_mm": Field(kind=float, default=CUBE_KEYS["diameter_mm"][0], lo=0.0,
                         unit=CUBE_KEYS["diameter_mm"][1], doc=CUBE_KEYS["diameter_mm"][2]),
    "chamfer_finish": Field(kind=str, default=CUBE_KEYS["chamfer_finish"][0],
                            doc=CUBE_KEYS["chamfer_finish"][2], choices=CHAMFER_FINISHES),
    "chamfer_albedo": Field(kind=float, default=CUBE_KEYS["chamfer_albedo"][0], lo=0.0, hi=1.0,
                            doc=CUBE_KEYS["chamfer_albedo"][2]),
})
SCHEMA["nuisance"].update({key: _distribution(0.0, doc, unit, **bounds)
                           for key, (unit, doc, bounds) in NUISANCE_KEYS.items()})

#: Keys added after the first dataset format, recorded only where they differ from their
#: default (so configs that do not use them keep their ``config.json`` bytes).
LATE_KEYS: dict[str, tuple[str, ...]] = {
    "": ("license",),
    "poses": ("phi_min_deg", "phi_max_deg", "gamma_min_deg", "gamma_max_deg"),
    "nuisance": tuple(SCHEMA["nuisance"]),
    "preview": tuple(SCHEMA["preview"]),
    "optics": tuple(SCHEMA["optics"]),
    "polarization": tuple(SCHEMA["polarization"]),
    "spectrum": tuple(SCHEMA["spectrum"]),
}
LATE_KEYS["cube"] = tuple(CUBE_KEYS)

#: Sections made of late keys alone: left out of the record when they hold none.
LATE_SECTIONS = ("nuisance", "preview", "optics", "polarization", "spectrum")

#: What a late key left out of a record (``config.json``) means, where that differs from what
#: a config that leaves it out means (the :data:`SCHEMA` default). ``optics.model``: a config
#: without it is diffraction-limited (the physical default), but a record without it was made
#: before that default, with the geometric image; so ``"ideal"`` is the key left out of the
#: record and ``"diffraction"`` is always recorded (a record says what made its samples, and an
#: ideal config keeps the ``config.json`` bytes of the datasets made before the flip).
RECORD_DEFAULTS: dict[tuple[str, str], Any] = {("optics", "model"): "ideal"}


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
    _check_polarization(out)
    out = _drop_late_defaults(out)
    optical_system(out)  # a bad stop or focus fails here, before any work
    return out


def setting(config: dict[str, Any], section: str, key: str) -> Any:
    """``config[section][key]`` (``section`` "" for the top level), or what its absence means.

    Use it for the :data:`LATE_KEYS`, which a validated config (a record) holds only when not
    at their record default: :data:`RECORD_DEFAULTS`, else the schema's default.
    """
    values = config if section == "" else config.get(section, {})
    return values[key] if key in values else _record_default(section, key)


def _record_default(section: str, key: str) -> Any:
    """The value a late key left out of a record stands for."""
    return RECORD_DEFAULTS.get((section, key), SCHEMA[section][key].default)


def optical_system(config: dict[str, Any]) -> Any:
    """The :class:`solver.optics.OpticalSystem` of a validated config (None: ideal optics).

    The stop is ``optics.na``, or when that is 0 the render's acceptance half-angle; the
    wavelength is the cube's (one value for the glass index and the optics).
    """
    if setting(config, "optics", "model") == "ideal":
        return None
    from cornersim.render import DEFAULT_ACCEPTANCE_DEG
    from solver.optics import OpticalSystem, OpticsError, na_from_acceptance_deg

    na = setting(config, "optics", "na") or na_from_acceptance_deg(
        config["render"]["acceptance_deg"] or DEFAULT_ACCEPTANCE_DEG)
    try:
        return OpticalSystem(
            na=float(na), wavelength_nm=float(config["cube"]["wavelength_nm"]),
            illumination=setting(config, "optics", "illumination"),
            defocus=bool(setting(config, "optics", "defocus")),
            focus_mm=float(setting(config, "optics", "focus_mm")),
            fill_factor=float(setting(config, "optics", "fill_factor")))
    except OpticsError as exc:
        raise CornersimError(f"config section optics: {exc}") from None


def _drop_late_defaults(config: dict[str, Any]) -> dict[str, Any]:
    for section, keys in LATE_KEYS.items():
        values = config if section == "" else config[section]
        for key in keys:
            if values[key] == _record_default(section, key):
                del values[key]
    for section in LATE_SECTIONS:
        if not config[section]:
            del config[section]
    return config


def config_table() -> str:
    """The Markdown table of every config key (``section.key``), generated from :data:`SCHEMA`."""
    return doc_table({f"{s}.{k}" if s else k: f for s, keys in SCHEMA.items()
                      for k, f in keys.items()})


def _check_poses(poses: dict[str, Any]) -> None:
    kind = poses["distribution"]
    for angle in ("theta", "phi", "gamma"):
        if kind in ("uniform", "so3") and poses[f"{angle}_min_deg"] > poses[f"{angle}_max_deg"]:
            raise CornersimError(f"config key poses.{angle}_min_deg: larger than "
                                 f"poses.{angle}_max_deg")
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


def _check_polarization(config: dict[str, Any]) -> None:
    """Parse the [polarization] and [spectrum] strings (their one-line errors, with the key)."""
    from cornersim.polarization.options import (
        parse_analyzer,
        parse_polarization,
        parse_spectrum,
        parse_waveplate,
    )

    for section, key, parse in (("polarization", "source", parse_polarization),
                                ("polarization", "analyzer", parse_analyzer),
                                ("polarization", "waveplate", parse_waveplate),
                                ("spectrum", "source", parse_spectrum)):
        text = config[section][key]
        if text:
            try:
                parse(text)
            except CornersimError as exc:
                raise CornersimError(f"config key {section}.{key}: {exc}") from None
    pol = config["polarization"]
    if (any(pol.values()) and config["render"]["integrator"] != "specular"):
        raise CornersimError("config section polarization: needs render.integrator = "
                             "'specular'")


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
