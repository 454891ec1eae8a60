"""Fixed-pattern noise maps (DSNU offsets and PRNU gains) of one sensor for one frame shape."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from cornersim.sensor.params import SensorParams


@dataclass(frozen=True)
class FixedPattern:
    """Fixed-pattern maps of one sensor for one frame shape.

    Attributes
    ----------
    gain : numpy.ndarray or None
        Relative photo-response per pixel, mean 1 and standard deviation ``prnu_percent / 100``,
        clipped at 0 (None when PRNU is 0).
    dark_e : numpy.ndarray or None
        Dark-signal offset per pixel (e-), mean 0 and standard deviation ``dsnu_e``
        (None when DSNU is 0).
    """

    gain: np.ndarray | None
    dark_e: np.ndarray | None


@lru_cache(maxsize=8)
def _unit_map(sensor_seed: int, stream: int, shape: tuple[int, int]) -> np.ndarray:
    """A standardised Gaussian map (exact sample mean 0, sample std 1), read-only, float32."""
    seq = np.random.SeedSequence(sensor_seed, spawn_key=(1288, stream))
    z = np.random.Generator(np.random.PCG64(seq)).standard_normal(shape)
    if z.size > 1:
        z -= z.mean()
        std = z.std()
        if std > 0:
            z /= std
    out = z.astype(np.float32)
    out.setflags(write=False)
    return out


def fixed_pattern(params: SensorParams, shape: tuple[int, int]) -> FixedPattern:
    """Fixed-pattern maps of the sensor ``params`` for frames of ``shape`` (rows, columns).

    The maps depend only on ``sensor_seed``, the shape and the DSNU / PRNU amplitudes, never on
    the temporal seed: every frame of one sensor shares them. Each map is a white Gaussian field
    standardised to exact sample mean 0 and standard deviation 1, then scaled, so the
    realised DSNU and PRNU equal the configured values.

    Parameters
    ----------
    params : SensorParams
        The sensor.
    shape : tuple of int
        Frame shape (rows, columns).

    Returns
    -------
    FixedPattern
    """
    shape = (int(shape[0]), int(shape[1]))
    gain = dark = None
    if params.prnu_percent > 0:
        prnu = np.float32(params.prnu_percent / 100.0)
        gain = 1.0 + prnu * _unit_map(params.sensor_seed, 0, shape)
        np.maximum(gain, 0.0, out=gain)  # only bites for PRNU of tens of percent
    if params.dsnu_e > 0:
        dark = np.float32(params.dsnu_e) * _unit_map(params.sensor_seed, 1, shape)
    return FixedPattern(gain=gain, dark_e=dark)
