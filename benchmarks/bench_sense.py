"""Benchmark: sensing one 1024 x 1024 frame with a sensor preset (target <= 50 ms).

Run from the repository root::

    .venv/bin/python benchmarks/bench_sense.py [--sensor default] [--runs 15]

It times :func:`cornersim.sensor.apply_sensor` (preset loading, PSF, shot noise, QE thinning,
dark current, read noise, ADC) on two irradiance frames and prints the median and the
quartiles over ``--runs`` runs with different seeds, after one warm-up run (which builds the
cached fixed-pattern maps, as a camera's are fixed):

* ``scene``: a hexagon of irradiance 0.9 covering about 60 % of the frame on a dark
  background, like a cube-corner return;
* ``flat``: irradiance 1.0 everywhere (the worst case: every pixel draws photons).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from cornersim.sensor import apply_sensor


def hexagon_scene(size: int = 1024) -> np.ndarray:
    """Irradiance 0.9 inside a regular hexagon of circumradius 0.47 * size, 0 outside."""
    v, u = np.mgrid[0:size, 0:size] + 0.5 - size / 2
    inside = np.ones((size, size), bool)
    for k in range(6):
        a = np.pi / 3 * k
        inside &= u * np.cos(a) + v * np.sin(a) <= 0.47 * size * np.cos(np.pi / 6)
    return np.where(inside, 0.9, 0.0).astype(np.float32)


def bench(irradiance: np.ndarray, sensor: str, runs: int) -> list[float]:
    """Wall times (ms) of ``runs`` calls of apply_sensor."""
    apply_sensor(irradiance, sensor, seed=0)  # warm-up
    times = []
    for seed in range(1, runs + 1):
        t0 = time.perf_counter()
        apply_sensor(irradiance, sensor, seed=seed)
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sensor", default="default")
    parser.add_argument("--runs", type=int, default=15)
    args = parser.parse_args()
    frames = {"scene": hexagon_scene(), "flat": np.ones((1024, 1024), np.float32)}
    for name, irr in frames.items():
        t = bench(irr, args.sensor, args.runs)
        q1, med, q3 = statistics.quantiles(t, n=4)
        print(f"{args.sensor:>9} {name:>5} 1024x1024: median {med:6.1f} ms "
              f"(quartiles {q1:.1f}-{q3:.1f} ms, {args.runs} runs)")


if __name__ == "__main__":
    main()
