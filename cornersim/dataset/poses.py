"""Pose distributions of a dataset, each sample's pose drawn from its own seed.

The pose of sample ``i`` depends only on ``(seed, i)`` and the distribution, never on how many
samples there are or which worker draws it, so shards, resumed runs and any worker count give
the same poses.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from cornersim.dataset.config import setting
from cornersim.errors import CornersimError

#: Spawn-key branch of a sample's SeedSequence that draws its pose.
POSE_STREAM = 0
#: Spawn-key branch that seeds its sensor's temporal noise.
NOISE_STREAM = 1
#: Most rotations the ``so3`` distribution draws for one sample before it gives up.
SO3_MAX_DRAWS = 100_000
#: Rotations the ``so3`` distribution draws at a time (a block; the first accepted is taken).
SO3_BLOCK = 256


def sample_seed_sequence(seed: int, index: int, stream: int) -> np.random.SeedSequence:
    """The SeedSequence of one sample's random stream: entropy ``seed``, key ``(index, stream)``."""
    return np.random.SeedSequence(entropy=seed, spawn_key=(index, stream))


def noise_seed(seed: int, index: int) -> int:
    """The integer seed of sample ``index``'s sensor noise (a 63-bit draw from its stream)."""
    state = sample_seed_sequence(seed, index, NOISE_STREAM).generate_state(2, np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def uniform_pose(rng: np.random.Generator, theta_min_deg: float, theta_max_deg: float,
                 phi_deg: tuple[float, float] = (0.0, 360.0),
                 gamma_deg: tuple[float, float] = (-60.0, 60.0)) -> tuple[float, float, float]:
    """A pose with its normal uniform on the spherical zone theta in [min, max], gamma uniform.

    Uniform on the sphere means ``cos(theta)`` uniform; ``phi`` uniform in ``phi_deg`` (default
    [0, 360)) and ``gamma`` uniform in ``gamma_deg`` (default [-60, 60)) degrees. With the
    defaults this is the uniform (Haar) distribution on SO(3) restricted to the tilt zone:
    ``R = Rz(phi) Ry(theta) Rz(gamma - phi)`` is a ZYZ Euler product, whose Haar density is
    ``sin(theta)``.
    """
    c_hi, c_lo = np.cos(np.deg2rad(theta_min_deg)), np.cos(np.deg2rad(theta_max_deg))
    u_phi, u_cos, u_gamma = rng.random(3)
    theta = float(np.rad2deg(np.arccos(c_hi - u_cos * (c_hi - c_lo))))
    phi = phi_deg[0] + (phi_deg[1] - phi_deg[0]) * u_phi
    gamma = gamma_deg[0] + (gamma_deg[1] - gamma_deg[0]) * u_gamma
    return float(phi), theta, float(gamma)


def angle_range(poses: dict[str, Any], angle: str) -> tuple[float, float]:
    """``(min, max)`` in degrees of ``angle`` (phi, theta or gamma) in a ``[poses]`` section."""
    config = {"poses": poses}
    return (setting(config, "poses", f"{angle}_min_deg"),
            setting(config, "poses", f"{angle}_max_deg"))


def so3_pose(rng: np.random.Generator, poses: dict[str, Any], l_mm: float, n: float
             ) -> tuple[tuple[float, float, float], int]:
    """A rotation uniform on SO(3), kept only where light returns and the angles are in range.

    Rejection sampling: rotations are drawn uniformly (:meth:`scipy.spatial.transform.Rotation.
    random`), reduced to canonical angles (:func:`solver.conventions.angles_from_rotation`),
    and the first whose returned-light polygon exists (:func:`solver.forward.
    returned_polygon_batch`) and whose ``theta``, ``phi``, ``gamma`` lie in the config's ranges
    is taken. What is accepted is therefore uniform on that subset of SO(3). The acceptance is
    the subset's share of SO(3); for the shipped cube (n = 1.51), measured on 400 000 draws:
    0.380 with no tilt limit (``theta_max_deg = 89.99``), and 0.147 with ``theta_max_deg = 45``
    (the share ``(1 - cos 45 deg) / 2`` of the zone itself: light returns at every tilt there).

    Returns
    -------
    angles : tuple of float
        ``(phi, theta, gamma)`` in degrees.
    draws : int
        Rotations drawn until this one (1 = the first), recorded in the label.

    Raises
    ------
    CornersimError
        When :data:`SO3_MAX_DRAWS` draws give no rotation in the ranges.
    """
    from scipy.spatial.transform import Rotation

    from solver.conventions import angles_from_rotation
    from solver.forward import returned_polygon_batch

    ranges = [angle_range(poses, angle) for angle in ("phi", "theta", "gamma")]
    for start in range(0, SO3_MAX_DRAWS, SO3_BLOCK):
        R = Rotation.random(SO3_BLOCK, random_state=rng).as_matrix()
        angles = np.rad2deg(np.stack(angles_from_rotation(R), -1))
        ok = returned_polygon_batch(R, l_mm, n).valid.copy()
        for k, (lo, hi) in enumerate(ranges):
            ok &= (angles[:, k] >= lo) & (angles[:, k] <= hi)
        hits = np.flatnonzero(ok)
        if hits.size:
            phi, theta, gamma = (float(v) for v in angles[hits[0]])
            return (phi, theta, gamma), start + int(hits[0]) + 1
    raise CornersimError(f"poses: no rotation of {SO3_MAX_DRAWS} drawn uniformly on SO(3) "
                         "returns light within the configured angle ranges")


def pose_count(poses: dict[str, Any]) -> int | None:
    """Number of poses a grid or list defines (None for the unbounded uniform distribution)."""
    if poses["distribution"] == "grid":
        return len(poses["phi_deg"]) * len(poses["theta_deg"]) * len(poses["gamma_deg"])
    if poses["distribution"] == "list":
        return len(poses["list_deg"])
    return None


def sample_pose(poses: dict[str, Any], seed: int, index: int, l_mm: float | None = None,
                n: float | None = None) -> tuple[float, float, float]:
    """``(phi, theta, gamma)`` in degrees of sample ``index``.

    Grids and lists cycle when there are more samples than poses. ``so3`` needs the cube's
    ``l_mm`` and index ``n`` (where light returns); see :func:`sample_pose_draws`.
    """
    return sample_pose_draws(poses, seed, index, l_mm, n)[0]


def sample_pose_draws(poses: dict[str, Any], seed: int, index: int, l_mm: float | None = None,
                      n: float | None = None) -> tuple[tuple[float, float, float], int]:
    """:func:`sample_pose` and the number of rotations drawn for it (1 unless ``so3``)."""
    kind = poses["distribution"]
    rng = np.random.default_rng(sample_seed_sequence(seed, index, POSE_STREAM))
    if kind == "so3":
        if l_mm is None or n is None:
            raise ValueError("the so3 distribution needs the cube's l_mm and n")
        return so3_pose(rng, poses, l_mm, n)
    if kind == "uniform":
        return uniform_pose(rng, poses["theta_min_deg"], poses["theta_max_deg"],
                            angle_range(poses, "phi"), angle_range(poses, "gamma")), 1
    if kind == "grid":
        grid = list(itertools.product(poses["phi_deg"], poses["theta_deg"], poses["gamma_deg"]))
        phi, theta, gamma = grid[index % len(grid)]
        return (float(phi), float(theta), float(gamma)), 1
    else:
        phi, theta, gamma = poses["list_deg"][index % len(poses["list_deg"])]
    return (float(phi), float(theta), float(gamma)), 1
