"""Dataset throughput: labelled samples per second with the default config, split per stage.

Command::

    .venv/bin/python benchmarks/bench_generate.py [--samples 8] [--runs 3] [--no-ray]

Each run generates ``--samples`` samples of the default dataset config (``datasets/default.toml``:
1024 x 1024, 0.03 mm, specular integrator, diffraction optics at the default stop (rendered 4 x 4
finer), default 12-bit sensor) into a fresh temporary folder,
with one local worker, then two (a fresh process pool each run, its start-up included), then,
in the same run, on a Ray cluster of ``--ray-nodes`` local nodes of one CPU each
(``ray.cluster_utils.Cluster``), ``--ray-nodes`` tasks in flight; the driver connects once and a
warm-up run starts Ray's workers, so Ray's start-up is not timed. Per-sample stage times (render,
sense, encode in the task; write in the driver) come from ``dataset.json``. Kernels are compiled
by a warm-up sample first. Prints one JSON object with the medians over runs.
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


def one_run(config: dict, samples: int, workers: int, engine: str = "local") -> dict:
    """Generate ``samples`` samples with ``workers`` workers; wall time per sample."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        info = generate(config, Path(tmp) / "ds", n=samples, workers=workers, engine=engine,
                        show_progress=False)
        wall = time.perf_counter() - t0
    return {"wall_s_per_sample": wall / samples,
            "stage_s_per_sample": {k: v / samples for k, v in info["run"]["stage_s"].items()}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=8)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--ray-nodes", type=int, default=2,
                        help="nodes of the local Ray cluster (one CPU each)")
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray engine")
    args = parser.parse_args()
    config = load_config(ROOT / "datasets" / "default.toml")
    with tempfile.TemporaryDirectory() as tmp:  # warm-up: compile the kernels
        make_sample(config, 0, tmp)
    cases = {"workers_1": ("local", 1), "workers_2": ("local", 2)}
    cluster = None
    if not args.no_ray:
        import ray
        from ray.cluster_utils import Cluster

        cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
        for _ in range(args.ray_nodes - 1):
            cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
        one_run(config, args.ray_nodes, args.ray_nodes, "ray")  # start and warm the workers
        cases[f"ray_{args.ray_nodes}_nodes"] = ("ray", args.ray_nodes)
    results: dict[str, list[dict]] = {name: [] for name in cases}
    try:
        for _ in range(args.runs):
            for name, (engine, workers) in cases.items():
                results[name].append(one_run(config, args.samples, workers, engine))
    finally:
        if cluster is not None:
            ray.shutdown()
            cluster.shutdown()
    out = {"config": "datasets/default.toml", "samples_per_run": args.samples,
           "runs": args.runs}
    for name, runs in results.items():
        wall = statistics.median(r["wall_s_per_sample"] for r in runs)
        stages = {k: statistics.median(r["stage_s_per_sample"][k] for r in runs)
                  for k in runs[0]["stage_s_per_sample"]}
        out[name] = {
            "median_wall_s_per_sample": round(wall, 4),
            "median_samples_per_s": round(1.0 / wall, 3),
            "median_stage_s_per_sample": {k: round(v, 4) for k, v in stages.items()},
            "all_wall_s_per_sample": [round(r["wall_s_per_sample"], 4) for r in runs],
        }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
