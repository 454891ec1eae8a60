"""Camera sensor model after EMVA 1288: irradiance (EXR) in, digital numbers (DN) out.

The pure kernel is :func:`~cornersim.sensor.model.sense`; :func:`apply_sensor` wraps it with
preset loading, the frame seed and the exposure scale, and returns the metadata that goes into
the label file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cornersim.sensor.fixed_pattern import FixedPattern, fixed_pattern
from cornersim.sensor.model import make_rng, sense
from cornersim.sensor.params import SensorParams
from cornersim.sensor.presets import known_presets, load_preset, load_sensor_file, resolve_sensor

__all__ = [
    "FixedPattern",
    "SensorParams",
    "apply_sensor",
    "fixed_pattern",
    "known_presets",
    "load_preset",
    "load_sensor_file",
    "resolve_sensor",
    "sense",
    "sensor_metadata",
]


def sensor_metadata(params: SensorParams, seed: int, exposure_scale: float = 1.0) -> dict[str, Any]:
    """The ``"sensor"`` block of a label: every parameter, the seed and derived values.

    Parameters
    ----------
    params : SensorParams
        The sensor as used (after the exposure scale).
    seed : int
        Temporal-noise seed of the frame.
    exposure_scale : float
        Exposure scale that was applied to the preset.
    """
    return {
        "model": "EMVA 1288 linear",
        "parameters": params.to_dict(),
        "seed": int(seed),
        "exposure_scale": float(exposure_scale),
        "photons_at_unit_irradiance": params.photons_at_unit_irradiance,
        "electrons_at_unit_irradiance": params.electrons_at_unit_irradiance,
        "max_dn": params.max_dn,
        "dtype": params.output_dtype.name,
    }


def apply_sensor(irradiance: np.ndarray, sensor: str | Path | SensorParams = "default",
                 seed: int = 0, exposure_scale: float = 1.0) -> tuple[np.ndarray, dict[str, Any]]:
    """Sense an irradiance image with a camera: the renderer's entry point.

    Parameters
    ----------
    irradiance : numpy.ndarray
        2-D relative irradiance (1.0 = lossless return of the whole beam), finite and >= 0.
    sensor : str, Path or SensorParams
        Preset name (``"ideal"``, ``"default"``, ``"lowcost8"``), a TOML file, or parameters.
    seed : int
        Temporal-noise seed: same seed, bit-identical image.
    exposure_scale : float
        Multiplies the exposure time (and so the photons and dark-current electrons).

    Returns
    -------
    dn_image : numpy.ndarray
        uint8 (bits <= 8) or uint16 DN image; float32 for a noise-free sensor.
    metadata : dict
        The label's ``"sensor"`` block (:func:`sensor_metadata`).

    Raises
    ------
    CornersimError
        For bad irradiance, an unknown preset or bad parameters.
    """
    params = resolve_sensor(sensor).with_exposure_scale(exposure_scale)
    rng = make_rng(seed)
    image = sense(irradiance, params, rng)  # sense() checks the irradiance
    return image, sensor_metadata(params, seed, exposure_scale)
