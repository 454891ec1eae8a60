"""Pose distributions of a dataset, each sample's pose drawn from its own seed.

The pose of sample ``i`` depends only on ``(seed, i)`` and the distribution, never on how many
samples there are or which worker draws it, so shards, resumed runs and any worker count give
the same poses.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

#: Spawn-key branch of a sample's SeedSequence that draws its pose.
POSE_STREAM = 0
#: Spawn-key branch that seeds its sensor's temporal noise.
NOISE_STREAM = 1


def sample_seed_sequence(seed: int, index: int, stream: int) -> np.random.SeedSequence:
    """The SeedSequence of one sample's random stream: entropy ``seed``, key ``(index, stream)``."""
    return np.random.SeedSequence(entropy=seed, spawn_key=(index, stream))


def noise_seed(seed: int, index: int) -> int:
    """The integer seed of sample ``index``'s sensor noise (a 63-bit draw from its stream)."""
    state = sample_seed_sequence(seed, index, NOISE_STREAM).generate_state(2, np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def uniform_pose(rng: np.random.Generator, theta_min_deg: float, theta_max_deg: float
                 ) -> tuple[float, float, float]:
    """A pose with its normal uniform on the spherical zone theta in [min, max], gamma uniform.

    Uniform on the sphere means ``cos(theta)`` uniform; ``phi`` uniform in [0, 360) and
    ``gamma`` uniform in [-60, 60) degrees.
    """
    c_hi, c_lo = np.cos(np.deg2rad(theta_min_deg)), np.cos(np.deg2rad(theta_max_deg))
    u_phi, u_cos, u_gamma = rng.random(3)
    theta = float(np.rad2deg(np.arccos(c_hi - u_cos * (c_hi - c_lo))))
    return float(360.0 * u_phi), theta, float(-60.0 + 120.0 * u_gamma)


def pose_count(poses: dict[str, Any]) -> int | None:
    """Number of poses a grid or list defines (None for the unbounded uniform distribution)."""
    if poses["distribution"] == "grid":
        return len(poses["phi_deg"]) * len(poses["theta_deg"]) * len(poses["gamma_deg"])
    if poses["distribution"] == "list":
        return len(poses["list_deg"])
    return None


def sample_pose(poses: dict[str, Any], seed: int, index: int) -> tuple[float, float, float]:
    """``(phi, theta, gamma)`` in degrees of sample ``index``.

    Grids and lists cycle when there are more samples than poses.
    """
    kind = poses["distribution"]
    if kind == "uniform":
        rng = np.random.default_rng(sample_seed_sequence(seed, index, POSE_STREAM))
        return uniform_pose(rng, poses["theta_min_deg"], poses["theta_max_deg"])
    if kind == "grid":
        grid = list(itertools.product(poses["phi_deg"], poses["theta_deg"], poses["gamma_deg"]))
        phi, theta, gamma = grid[index % len(grid)]
    else:
        phi, theta, gamma = poses["list_deg"][index % len(poses["list_deg"])]
    return float(phi), float(theta), float(gamma)
