"""Per-sample random nuisances of a dataset: apex offset, exposure, sensor preset, focus.

Each key of the config's ``[nuisance]`` section is a distribution (``{fixed = x}``,
``{uniform = [a, b]}``, ``{normal = [mu, sigma]}`` or ``{choice = [x, ...]}``, checked by
:mod:`cornersim.schema`). The value of sample ``i`` is drawn from its own stream,
``SeedSequence(seed, spawn_key=(i, stream))`` with one :data:`STREAMS` entry per key, so adding
a nuisance changes no other draw, and a ``fixed`` value draws nothing. A normal distribution is
truncated to the key's allowed range by redrawing (at most :data:`MAX_REDRAWS` times).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cornersim.dataset.config import SCHEMA, setting
from cornersim.errors import CornersimError
from cornersim.schema import Field, check

#: Spawn-key stream of each nuisance (0 and 1 are the pose and the sensor noise).
STREAMS = {"apex_x_mm": 2, "apex_y_mm": 3, "exposure_scale": 4, "sensor_preset": 5,
           "focus_mm": 6}

#: Redraws of a truncated normal before it gives up.
MAX_REDRAWS = 1000


def draw(dist: dict[str, Any], rng: np.random.Generator, item: Field, name: str) -> Any:
    """One value of a distribution (a validated one-key table).

    Raises
    ------
    CornersimError
        When a normal distribution gives no allowed value in :data:`MAX_REDRAWS` draws.
    """
    ((form, arg),) = dist.items()
    if form == "fixed":
        return arg
    if form == "choice":
        return arg[int(rng.integers(len(arg)))]
    if form == "uniform":
        return float(rng.uniform(arg[0], arg[1]))
    for _ in range(MAX_REDRAWS):
        x = float(rng.normal(arg[0], arg[1]))
        try:
            check(item, x, name)
            return x
        except CornersimError:
            continue
    raise CornersimError(f"{name}: {MAX_REDRAWS} draws of normal{arg} gave no value that is "
                         f"{item.describe()}")


def sample_nuisances(config: dict[str, Any], index: int) -> dict[str, Any] | None:
    """The nuisances of sample ``index``, or None when the config has no ``[nuisance]`` section.

    Returns
    -------
    dict or None
        ``apex_x_mm``, ``apex_y_mm`` (mm), ``exposure_scale`` (the factor on
        ``sensor.exposure_scale``), ``sensor_preset`` (the preset used) and ``focus_mm`` (mm
        added to the optics' focus plane; no effect with ideal optics); recorded in the
        label's ``nuisance`` block.
    """
    from cornersim.dataset.poses import sample_seed_sequence

    if "nuisance" not in config:
        return None
    out: dict[str, Any] = {}
    for key, stream in STREAMS.items():
        dist = setting(config, "nuisance", key)
        if dist is None:  # sensor_preset: the [sensor] section's
            out[key] = config["sensor"]["preset"]
            continue
        rng = np.random.default_rng(sample_seed_sequence(config["seed"], index, stream))
        field = SCHEMA["nuisance"][key]
        value = draw(dist, rng, field.item, f"config key nuisance.{key}")
        out[key] = float(value) if field.item.kind is float else value
    return out
