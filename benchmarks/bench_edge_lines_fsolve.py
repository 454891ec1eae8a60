"""Why the seed's solver of system (1) failed: closed form against generic root finders.

Run: ``.venv/bin/python benchmarks/bench_edge_lines_fsolve.py [--quick] [--png FILE]``.
Prints one JSON object; with ``--png`` draws the failure map (docs/edge_lines.md).

Over a dense grid of poses in the hollow corner's domain (the seed's system (1) is the
refraction-free one), the slopes of system (1) as printed are solved

* by the closed form (:func:`solver.edge_lines.solve.roots_batch`): the worst error of the
  nearest returned root against the true pose;
* by ``scipy.optimize.fsolve`` (MINPACK's hybrid Powell method) on system (1) in (P, Y, R),
  from the fixed start (0, 0, 0), as the seed tried with Matlab;
* by plain Newton on the same equations (central-difference Jacobian, 60 steps) from the same
  start.

An outcome is ``true`` (converged within 1e-6 rad of the pose), ``half_turn`` (converged to the
pose's half-turn about the optical axis, which has the same slopes), ``other_root`` (converged
to a root outside the domain) or ``failed`` (no convergence). To show why, each pose also
records whether the straight path from the start to the truth in (P, Y, R) crosses a pole of
system (1) (a denominator ``sin Y / sqrt 2 + cos Y cos(R + b_k)`` changes sign: that edge's
line passes through the vertical and its slope through infinity).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
from scipy.optimize import fsolve

from solver.conventions import rot_z, rotation_matrix_batch
from solver.edge_lines.angles import EDGE_ROLL_OFFSETS, pyr_from_rotation, rotation_from_pyr
from solver.edge_lines.closed_form import geodesic, in_domain
from solver.edge_lines.model import printed_slopes, wrap_line_angle
from solver.edge_lines.solve import roots_batch

HALF_TURN = np.diag([-1.0, -1.0, 1.0])
#: Converged means within this of a pose (radians); far above fsolve's xtol (1.5e-8 relative).
CONVERGED = 1e-6
OUTCOMES = ("true", "half_turn", "other_root", "failed")


def grid(quick: bool) -> np.ndarray:
    """Poses (phi, theta, gamma) in radians on the grid, those in the hollow domain."""
    step = 6.0 if quick else 3.0
    phi = np.deg2rad(np.arange(0.0, 360.0, 2.5 * step))
    theta = np.deg2rad(np.arange(1.0, 55.0, step))
    gamma = np.deg2rad(np.arange(-60.0, 60.0, 2.5 * step))
    P = np.stack([g.ravel() for g in np.meshgrid(phi, theta, gamma, indexing="ij")], -1)
    R = rotation_matrix_batch(P[:, 0], P[:, 1], P[:, 2])
    return P[in_domain(R, 1.0)]


def _roll_to_start(R_true: np.ndarray) -> np.ndarray:
    """Per pose, the body roll Rz(120 k) that brings the seed's R into [-60, 60) deg."""
    sym = rot_z(np.deg2rad([0.0, 120.0, 240.0]))
    rolls = np.stack([pyr_from_rotation(R_true @ s)[2] for s in sym], -1)
    return sym[np.argmin(np.abs(rolls), axis=-1)]


def classify(pyr: np.ndarray, converged: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    """Outcome index (into OUTCOMES) of each found (P, Y, R)."""
    R = rotation_from_pyr(pyr[:, 0], pyr[:, 1], pyr[:, 2])
    to_true = geodesic(R, R_true)
    to_twin = geodesic(R, HALF_TURN @ R_true)
    out = np.full(len(pyr), 3)
    out[converged] = 2
    out[converged & (to_twin < CONVERGED)] = 1
    out[converged & (to_true < CONVERGED)] = 0
    return out


def _slope_equations(p: np.ndarray, mi: np.ndarray) -> np.ndarray:
    """System (1) as equations in the slopes."""
    return printed_slopes(*p) - mi


def _angle_equations(p: np.ndarray, mi: np.ndarray) -> np.ndarray:
    """The same system in line angles (arctan of each side, wrapped): no poles."""
    return wrap_line_angle(np.arctan(printed_slopes(*p)) - np.arctan(mi))


def run_fsolve(m: np.ndarray, equations=_slope_equations) -> tuple[np.ndarray, np.ndarray]:
    """fsolve from (0, 0, 0) on each row of slopes; (P, Y, R) found and the converged flag."""
    found = np.zeros((len(m), 3))
    ok = np.zeros(len(m), bool)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # fsolve warns on every failure; they are counted
        for i, mi in enumerate(m):
            x, _, ier, _ = fsolve(equations, np.zeros(3), args=(mi,), full_output=True)
            found[i] = x
            ok[i] = ier == 1 and np.max(np.abs(printed_slopes(*x) - mi)) < 1e-8
    return found, ok


def run_newton(m: np.ndarray, steps: int = 60, h: float = 1e-7) -> tuple[np.ndarray, np.ndarray]:
    """Plain Newton from (0, 0, 0), vectorised; (P, Y, R) found and the converged flag."""
    x = np.zeros((len(m), 3))
    eye = np.eye(3)
    with np.errstate(all="ignore"):
        for _ in range(steps):
            f = printed_slopes(x[:, 0], x[:, 1], x[:, 2]) - m
            J = np.stack([(printed_slopes(*(x + h * eye[i]).T)
                           - printed_slopes(*(x - h * eye[i]).T)) / (2 * h)
                          for i in range(3)], -1)
            dx = np.linalg.solve(J + 1e-300 * eye, -f[..., None])[..., 0]
            x = np.where(np.isfinite(dx), x + dx, x)
        f = printed_slopes(x[:, 0], x[:, 1], x[:, 2]) - m
    ok = np.all(np.isfinite(f), -1) & (np.max(np.abs(f), -1) < 1e-8)
    return x, ok


def crosses_pole(pyr: np.ndarray, samples: int = 129) -> np.ndarray:
    """The straight path from (0, 0, 0) to each (P, Y, R) crosses a pole of system (1)."""
    s = np.linspace(0.0, 1.0, samples)[:, None, None]
    path = s * pyr[None]
    Y, R = path[..., 1:2], path[..., 2:3]
    den = np.sin(Y) / np.sqrt(2.0) + np.cos(Y) * np.cos(R + EDGE_ROLL_OFFSETS)  # (S, N, 3)
    return np.any(np.diff(np.sign(den), axis=0) != 0, axis=(0, 2))


def fractions(outcome: np.ndarray) -> dict:
    """Fraction of each outcome."""
    return {k: float(np.mean(outcome == i)) for i, k in enumerate(OUTCOMES)}


def _edges(values: np.ndarray) -> np.ndarray:
    """Bin edges halfway between the sorted distinct grid values."""
    v = np.unique(np.round(values, 9))
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def draw(path: str, poses: np.ndarray, roll: np.ndarray, outcomes: dict[str, np.ndarray]) -> None:
    """Failure map: fraction of poses where each finder returns neither the pose nor its
    half-turn (outcomes other_root and failed), over (phi, theta) and over (R, theta), R the
    seed's roll of the labelling used (the start has R = 0)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    deg = np.rad2deg(poses)
    x_sets = [(deg[:, 0], "tilt azimuth phi (deg)", _edges(deg[:, 0])),
              (np.rad2deg(roll), "seed's roll R (deg)", np.linspace(-60, 60, 25))]
    tb = _edges(deg[:, 1])
    fig, axes = plt.subplots(len(outcomes), 2, figsize=(10, 3.3 * len(outcomes)),
                             constrained_layout=True)
    for row, (name, out) in enumerate(outcomes.items()):
        miss = (out >= 2).astype(float)
        for col, (x, label, bins) in enumerate(x_sets):
            num, _, _ = np.histogram2d(x, deg[:, 1], [bins, tb], weights=miss)
            den, _, _ = np.histogram2d(x, deg[:, 1], [bins, tb])
            with np.errstate(invalid="ignore", divide="ignore"):
                frac = num / den
            ax = axes[row, col]
            im = ax.pcolormesh(bins, tb, frac.T, vmin=0, vmax=1, cmap="magma_r")
            ax.set_xlabel(label)
            ax.set_ylabel("tilt theta (deg)")
            ax.set_title(f"{name} from (P, Y, R) = 0: fraction failed "
                         f"({np.mean(miss):.1%} overall)", fontsize=9)
        fig.colorbar(im, ax=axes[row].tolist(), shrink=0.9)
    fig.savefig(path, dpi=72)


def main() -> None:
    """Run the benchmark and print its JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a coarser grid (about 8x fewer)")
    ap.add_argument("--png", default=None, help="write the failure map to this PNG")
    args = ap.parse_args()
    poses = grid(args.quick)
    R_true = rotation_matrix_batch(poses[:, 0], poses[:, 1], poses[:, 2])
    # The labelling of the three lines (m1 first) that puts the roll nearest the start: the
    # pose's 120-degree turn with R in [-60, 60) deg. The most favourable case for a fixed start.
    R_true = R_true @ _roll_to_start(R_true)
    pyr = np.stack(pyr_from_rotation(R_true), -1)
    m = printed_slopes(pyr[:, 0], pyr[:, 1], pyr[:, 2])

    t0 = time.perf_counter()
    roots = roots_batch(np.arctan(m), refraction_free=True)
    t_closed = time.perf_counter() - t0
    err = np.array([geodesic(r.R, Rt).min() if len(r.R) else np.inf
                    for r, Rt in zip(roots, R_true, strict=True)])
    n_roots = np.array([len(r.R) for r in roots])

    t0 = time.perf_counter()
    fs_x, fs_ok = run_fsolve(m)
    t_fsolve = time.perf_counter() - t0
    fs = classify(fs_x, fs_ok, R_true)
    nt_x, nt_ok = run_newton(m)
    nt = classify(nt_x, nt_ok, R_true)
    fa_x, fa_ok = run_fsolve(m, _angle_equations)
    fa = classify(fa_x, fa_ok, R_true)
    pole = crosses_pole(pyr)

    report = {
        "poses": int(len(poses)),
        "grid": "quick" if args.quick else "dense",
        "closed_form": {"worst_error_rad": float(err.max()),
                        "roots_per_pose": {str(k): int(np.sum(n_roots == k))
                                           for k in np.unique(n_roots)},
                        "seconds": t_closed},
        "fsolve": {**fractions(fs), "seconds": t_fsolve},
        "newton": fractions(nt),
        "fsolve_on_line_angles": fractions(fa),
        "why": {
            "fraction_of_poses_whose_path_crosses_a_pole": float(np.mean(pole)),
            "fsolve_failed_when_a_pole_is_crossed": float(np.mean(fs[pole] >= 2)),
            "fsolve_failed_when_no_pole_is_crossed": float(np.mean(fs[~pole] >= 2)),
            "newton_failed_when_a_pole_is_crossed": float(np.mean(nt[pole] >= 2)),
            "newton_failed_when_no_pole_is_crossed": float(np.mean(nt[~pole] >= 2)),
            "fsolve_on_line_angles_failed_when_a_pole_is_crossed": float(np.mean(fa[pole] >= 2)),
            "fsolve_on_line_angles_failed_when_no_pole_is_crossed": float(np.mean(
                fa[~pole] >= 2)),
        },
    }
    print(json.dumps(report, indent=1))
    if args.png:
        draw(args.png, poses, pyr[:, 2], {"fsolve (slopes)": fs, "Newton (slopes)": nt,
                               "fsolve (line angles)": fa})


if __name__ == "__main__":
    main()
