"""Benchmark: the specular integrator against the stock path integrator, 1024 x 1024.

Run: ``.venv/bin/python benchmarks/bench_render.py [--runs 5] [--path-runs 3] [--rounds 3]``.

Times are wall-clock medians of whole ``cornersim.render.render`` calls (scene build, render,
copy-out) after one warm-up call each, so Dr.Jit kernels are compiled and cached. Each round
times both integrators in turn; on a shared machine the load changes from round to round, so
the headline numbers are the medians of the rounds' medians, and the speed-up is taken round
by round (both integrators under the same load) before its median. Noise: see ``main``. Peak
memory is the process's maximum resident set size (``ru_maxrss``) after each phase (the first
round's specular phase comes first, so its figure is the specular render's own peak).
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import time

import numpy as np


def _interior(params) -> np.ndarray:
    import cv2

    from solver.cube_corner import CubeCorner
    from solver.forward import returned_polygon
    from solver.raster import coverage

    poly = returned_polygon(params.rotation(), CubeCorner(params.l, params.index()))
    cov = coverage(poly.vertices, params.width, params.height, params.pixel_mm, params.center)
    inside = (cov > 1.0 - 1e-9).astype(np.uint8)
    return cv2.erode(inside, np.ones((7, 7), np.uint8)).astype(bool)


def _time(params, runs: int) -> tuple[list[float], np.ndarray]:
    from cornersim.render import render

    render(params)  # warm-up: compile and cache the kernels
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        img, _ = render(params)
        times.append(time.perf_counter() - t)
    return times, img


def _maxrss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--path-runs", type=int, default=3)
    ap.add_argument("--path-spp", type=int, default=64)
    ap.add_argument("--phi", type=float, default=10.0)
    ap.add_argument("--theta", type=float, default=20.0)
    ap.add_argument("--gamma", type=float, default=0.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--refine", type=int, default=None, help="default: the renderer's")
    args = ap.parse_args(argv)

    from cornersim.render import RenderParams

    pose = dict(phi_deg=args.phi, theta_deg=args.theta, gamma_deg=args.gamma)
    spec = RenderParams(**pose) if args.refine is None else RenderParams(**pose,
                                                                         refine=args.refine)
    path = RenderParams(**pose, integrator="path", spp=args.path_spp)
    inner = _interior(spec)

    rounds = []
    rss_spec = rss_path = 0.0
    for _ in range(max(args.rounds, 1)):
        t_spec, img_spec = _time(spec, args.runs)
        rss_spec = rss_spec or _maxrss_mib()
        t_path, img_path = _time(path, args.path_runs)
        rss_path = _maxrss_mib()
        rounds.append((t_spec, t_path))

    def noise(img: np.ndarray) -> float:
        v = img[inner].astype(np.float64)
        return float(v.std() / v.mean())

    # The default image carries the first ghost (T^2 R^2, ~0.17 % of the level) over part
    # of the interior: real structure, not noise. Noise of the specular integrator is
    # measured on the primary image alone (round_trips=1, uniform interior); the path's
    # as its RMS deviation from the deterministic image.
    from cornersim.render import render

    primary, _ = render(RenderParams(**pose, round_trips=1))
    level = float(img_spec[inner].mean())
    path_noise = float(np.sqrt(np.mean((img_path[inner] - img_spec[inner]) ** 2)) / level)

    med = statistics.median
    meds_s = [med(ts) for ts, _ in rounds]
    meds_p = [med(tp) for _, tp in rounds]
    med_s, med_p = med(meds_s), med(meds_p)
    speedup = med([p / s for s, p in zip(meds_s, meds_p, strict=True)])
    result = {
        "image": f"{spec.width}x{spec.height}", "pose_deg": pose, "refine": spec.refine,
        "specular_median_s": round(med_s, 4),
        "specular_round_medians_s": [round(t, 4) for t in meds_s],
        "specular_runs_s": [[round(t, 4) for t in ts] for ts, _ in rounds],
        "path_spp": args.path_spp, "path_median_s": round(med_p, 4),
        "path_round_medians_s": [round(t, 4) for t in meds_p],
        "path_runs_s": [[round(t, 4) for t in tp] for _, tp in rounds],
        "speedup": round(speedup, 2),
        "specular_noise_rel_rms": noise(primary),
        "specular_interior_rel_rms_with_ghost": noise(img_spec),
        "path_noise_rel_rms": path_noise,
        "interior_pixels": int(inner.sum()),
        "level_specular": float(img_spec[inner].mean()),
        "level_path": float(img_path[inner].mean()),
        "peak_rss_mib_after_specular": round(rss_spec, 1),
        "peak_rss_mib_after_path": round(rss_path, 1),
        "meets": {"specular_le_0.5s": med_s <= 0.5, "speedup_ge_20": speedup >= 20,
                  "noise_le_0.1pct": noise(primary) <= 1e-3},
    }
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
