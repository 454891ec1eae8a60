"""Benchmark: a 1024 x 1024 diffraction-limited render with defocus, against the ideal optics.

Run: ``.venv/bin/python benchmarks/bench_optics.py [--runs 3] [--json]``.

Times are wall-clock medians of ``--runs`` (>= 3) samples, each the render and optics stages
exactly as :func:`cornersim.pipeline.run_sample` runs them, after one warm-up sample per case
(Dr.Jit kernels compiled and cached); the process CPU time (all threads) is given beside it,
since on a shared machine the wall clock also counts other processes (the 1-min load average
is printed at the start and after each case), at the pose ``(phi, theta, gamma) = (10, 20, 0)
deg`` of the default cube (l = 12.1 mm: the entrance face spans about +-5 mm of defocus),
0.02 mm pixels, the frame centred on the returned polygon's centroid. Rows:

* ``ideal``: the geometric image (``optics=None``): the baseline, render only.
* ``diffraction``: the default ``OpticalSystem()`` (incoherent, NA 0.0087, 632.8 nm, defocus
  on): the supersampled render plus the optics stage (``timing_s`` ``render + optics``).
* ``optics stage``: the optics stage alone (``timing_s["optics"]``: defocus map and
  :func:`cornersim.optics.form_image`).

``meets`` compares the wall-clock medians with the issue's limits (1.5 s total, 0.3 s for the
optics stage); ``meets_idle_bound`` compares the CPU medians: the timed stages do no I/O and
never sleep, so on an idle machine the wall time is at most the process CPU time, and a CPU
median within the limit means an idle run meets it (a bound, not an idle measurement).

Peak memory is the process's maximum resident set size (``ru_maxrss``) after each case (the
ideal case runs first, so its figure is its own peak), and for the optics stage alone the peak
of the memory it allocates (``tracemalloc``, which numpy reports to), in one extra sample.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import statistics
import time


def _maxrss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _params(phi: float, theta: float, gamma: float):
    from cornersim.render import RenderParams
    from solver.cube_corner import CubeCorner
    from solver.forward import returned_polygon

    params = RenderParams(phi_deg=phi, theta_deg=theta, gamma_deg=gamma)
    poly = returned_polygon(params.rotation(), CubeCorner(params.l, params.index()))
    centre = tuple(float(v) for v in poly.vertices.mean(axis=0))
    return dataclasses.replace(params, center=centre)


def _sample(params, optics) -> dict[str, float]:
    """One sample's render and optics stages, as :func:`cornersim.pipeline.run_sample` runs
    them: wall-clock (``perf_counter``) and process CPU (``process_time``, all threads) s."""
    from cornersim.pipeline import optics_grid, optics_stage, render_stage

    w0, c0 = time.perf_counter(), time.process_time()
    fine, k = optics_grid(params, optics)
    irradiance, _ = render_stage(fine)
    w1, c1 = time.perf_counter(), time.process_time()
    optics_stage(irradiance, optics, params, k)
    w2, c2 = time.perf_counter(), time.process_time()
    return {"render": w1 - w0, "optics": w2 - w1, "render_cpu": c1 - c0, "optics_cpu": c2 - c1}


def _optics_peak_mib(params, optics) -> tuple[float, float]:
    """Peak numpy/Python memory (tracemalloc) of the optics stage alone, and of its input."""
    import tracemalloc

    from cornersim.pipeline import optics_grid, optics_stage, render_stage

    fine, k = optics_grid(params, optics)
    irradiance, _ = render_stage(fine)
    tracemalloc.start()
    optics_stage(irradiance, optics, params, k)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20, irradiance.nbytes / 2**20


def _time(params, optics, runs: int) -> list[dict[str, float]]:
    _sample(params, optics)  # warm-up: compile and cache the kernels
    return [_sample(params, optics) for _ in range(runs)]


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print a table (or one JSON object with ``--json``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--phi", type=float, default=10.0)
    ap.add_argument("--theta", type=float, default=20.0)
    ap.add_argument("--gamma", type=float, default=0.0)
    ap.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = ap.parse_args(argv)
    if args.runs < 3:
        ap.error("--runs must be >= 3 (medians)")

    from cornersim.optics import supersampling_factor
    from solver.optics import OpticalSystem

    params = _params(args.phi, args.theta, args.gamma)
    optics = OpticalSystem()
    load = {"start": os.getloadavg()[0]}
    ideal = _time(params, None, args.runs)
    rss_ideal = _maxrss_mib()
    load["ideal"] = os.getloadavg()[0]
    diff = _time(params, optics, args.runs)
    rss_diff = _maxrss_mib()
    load["diffraction"] = os.getloadavg()[0]
    optics_peak, input_mib = _optics_peak_mib(params, optics)

    med = statistics.median
    rows = {
        "ideal": [t["render"] + t["optics"] for t in ideal],
        "diffraction": [t["render"] + t["optics"] for t in diff],
        "diffraction render": [t["render"] for t in diff],
        "optics stage": [t["optics"] for t in diff],
    }
    cpu = {
        "ideal": [t["render_cpu"] + t["optics_cpu"] for t in ideal],
        "diffraction": [t["render_cpu"] + t["optics_cpu"] for t in diff],
        "diffraction render": [t["render_cpu"] for t in diff],
        "optics stage": [t["optics_cpu"] for t in diff],
    }
    limits = {"diffraction": 1.5, "optics stage": 0.3}
    result = {
        "image": f"{params.width}x{params.height}", "pixel_mm": params.pixel_mm,
        "pose_deg": [args.phi, args.theta, args.gamma],
        "supersampling": supersampling_factor(optics, params.pixel_mm), "runs": args.runs,
        "median_s": {name: round(med(ts), 4) for name, ts in rows.items()},
        "runs_s": {name: [round(t, 4) for t in ts] for name, ts in rows.items()},
        "median_cpu_s": {name: round(med(ts), 4) for name, ts in cpu.items()},
        "load_average_1min": {name: round(v, 2) for name, v in load.items()},
        "cpus": os.cpu_count(),
        "peak_rss_mib": {"ideal": round(rss_ideal, 1), "diffraction": round(rss_diff, 1)},
        "optics_stage_peak_traced_mib": round(optics_peak, 1),
        "supersampled_irradiance_mib": round(input_mib, 1),
        "meets": {f"{name}_le_{lim}s": med(rows[name]) <= lim for name, lim in limits.items()},
        "meets_idle_bound": {f"{name}_cpu_le_{lim}s": med(cpu[name]) <= lim
                             for name, lim in limits.items()},
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{result['image']} at {params.pixel_mm} mm, pose {result['pose_deg']} deg, "
          f"k = {result['supersampling']}, medians of {args.runs} runs")
    print(f"{'case':<20} {'median s':>9} {'CPU s':>7}  runs s")
    for name, ts in rows.items():
        print(f"{name:<20} {med(ts):9.3f} {med(cpu[name]):7.3f}  "
              f"{' '.join(f'{t:.3f}' for t in ts)}")
    print(f"peak RSS: ideal {rss_ideal:.0f} MiB, with diffraction {rss_diff:.0f} MiB; "
          f"on {result['cpus']} CPUs; 1-min load average at the start {load['start']:.2f}, "
          f"after the ideal runs {load['ideal']:.2f}, after the diffraction runs "
          f"{load['diffraction']:.2f}")
    print(f"optics stage alone: peak {optics_peak:.0f} MiB allocated (tracemalloc), beside its "
          f"{input_mib:.0f} MiB supersampled input")
    for key, ok in result["meets"].items():
        print(f"{key}: {'yes' if ok else 'no'}")
    for key, ok in result["meets_idle_bound"].items():
        print(f"{key} (an idle run's wall time is at most this): {'yes' if ok else 'no'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
