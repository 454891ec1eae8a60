"""Benchmark: a polarised render against the scalar render of the same scene, 1024 x 1024.

Run: ``.venv/bin/python benchmarks/bench_polarization.py [--runs 5] [--rounds 3]``.

Times are wall-clock medians of whole ``cornersim.render.render`` calls after one warm-up call
each (Dr.Jit kernels compiled and cached). Each round times the scalar render and the
polarised ones in turn, so all see the same machine load; the ratio is taken round by round
before its median (issue 14's target: at most 3x). The polarised renders are unpolarised light
without an analyzer (the same light as the scalar image; its Jones chain carries two source
fields) and a linear source with a PBS and a quarter-wave plate (every element used).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time


def _time(params, runs: int) -> list[float]:
    from cornersim.render import render

    render(params)  # warm-up: compile and cache the kernels
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        render(params)
        times.append(time.perf_counter() - t)
    return times


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--phi", type=float, default=10.0)
    ap.add_argument("--theta", type=float, default=20.0)
    ap.add_argument("--gamma", type=float, default=0.0)
    ap.add_argument("--coating", default="tir")
    ap.add_argument("--size", type=int, default=1024)
    args = ap.parse_args(argv)

    from cornersim.render import RenderParams

    base = dict(phi_deg=args.phi, theta_deg=args.theta, gamma_deg=args.gamma,
                coating=args.coating, width=args.size, height=args.size)
    cases = {
        "scalar": RenderParams(**base),
        "unpolarized": RenderParams(**base, polarization="unpolarized"),
        "pbs_quarter": RenderParams(**base, polarization="linear:0", analyzer="pbs:0",
                                    waveplate="quarter:22.5"),
    }
    rounds = []
    for _ in range(max(args.rounds, 1)):
        rounds.append({name: statistics.median(_time(p, args.runs))
                       for name, p in cases.items()})
    out = {
        "size_px": args.size, "pose_deg": [args.phi, args.theta, args.gamma],
        "coating": args.coating, "runs": args.runs, "rounds": args.rounds,
        "median_s": {name: statistics.median(r[name] for r in rounds) for name in cases},
        "ratio_to_scalar": {name: statistics.median(r[name] / r["scalar"] for r in rounds)
                            for name in cases if name != "scalar"},
        "round_medians_s": rounds,
    }
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
