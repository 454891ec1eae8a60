"""Dataset throughput: labelled samples per second with the default config, split per stage.

Command::

    .venv/bin/python benchmarks/bench_generate.py [--samples 8] [--runs 3]

Each run generates ``--samples`` samples of the default dataset config (``datasets/default.toml``:
1024 x 1024, 0.03 mm, specular integrator, default 12-bit sensor) into a fresh temporary folder,
first with one worker and then, in the same run, with two (the comparison baseline). Per-sample
stage times (render, sense, write) come from the task itself. Kernels are compiled by a warm-up
sample first. Prints one JSON object with the medians over runs.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from cornersim.dataset.config import load_config
from cornersim.dataset.generate import generate
from cornersim.dataset.task import make_sample

ROOT = Path(__file__).resolve().parents[1]


def one_run(config: dict, samples: int, workers: int) -> dict:
    """Generate ``samples`` samples with ``workers`` workers; wall time per sample."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        info = generate(config, Path(tmp) / "ds", n=samples, workers=workers,
                        show_progress=False)
        wall = time.perf_counter() - t0
    return {"wall_s_per_sample": wall / samples,
            "stage_s_per_sample": {k: v / samples for k, v in info["run"]["stage_s"].items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args()
    config = load_config(ROOT / "datasets" / "default.toml")
    with tempfile.TemporaryDirectory() as tmp:  # warm-up: compile the kernels
        (Path(tmp) / "labels").mkdir()
        (Path(tmp) / "images").mkdir()
        (Path(tmp) / "linear").mkdir()
        make_sample(config, 0, tmp)
    results = {1: [], 2: []}
    for _ in range(args.runs):
        for workers in (1, 2):
            results[workers].append(one_run(config, args.samples, workers))
    out = {"config": "datasets/default.toml", "samples_per_run": args.samples,
           "runs": args.runs}
    for workers, runs in results.items():
        wall = statistics.median(r["wall_s_per_sample"] for r in runs)
        stages = {k: statistics.median(r["stage_s_per_sample"][k] for r in runs)
                  for k in runs[0]["stage_s_per_sample"]}
        out[f"workers_{workers}"] = {
            "median_wall_s_per_sample": round(wall, 4),
            "median_samples_per_s": round(1.0 / wall, 3),
            "median_stage_s_per_sample": {k: round(v, 4) for k, v in stages.items()},
            "all_wall_s_per_sample": [round(r["wall_s_per_sample"], 4) for r in runs],
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
