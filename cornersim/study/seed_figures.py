"""The seed paper's figures 6-10 and its two numbers, recomputed with the corrected model.

The seed plots, for l = 12.1 mm and n = 1.51 with gamma = 0, its function ``X(phi, theta)``
(Fig. 6), ``X(120 deg - phi, theta)`` (Fig. 7), the curves ``x_p = X`` and ``y_p = X(120 - .)``
of the example (10 deg, 20 deg) (Fig. 8), the sensitivity ``Delta(phi, theta)`` of the two
distances to one arcsecond of tilt (Fig. 9; the seed quotes a mean of about 5e-5 mm over
[0, 60 deg]^2) and the sensitivity of ``gamma_p`` to one arcsecond of roll (Fig. 10), and counts
about 340 bisection steps. Angles here are the seed's: its ``phi`` is this project's
``psi = 90 deg + gamma - phi`` (see :mod:`solver.seed_method`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cornersim.io import write_json
from cornersim.study.plotting import new_figure, save_figure
from solver.conventions import RAD_PER_ARCSEC
from solver.cube_corner import CubeCorner
from solver.seed_method import (
    SEED_BRACKET,
    SEED_TOLERANCE,
    bisection_steps,
    corrected_X,
    solve_seed_features,
)


def sensitivity(cube: CubeCorner, phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The seed's ``Delta(phi, theta)``: change of (x_p, y_p) per arcsecond of tilt, mm."""
    dx = corrected_X(phi, theta + RAD_PER_ARCSEC, cube) - corrected_X(phi, theta, cube)
    a = np.deg2rad(120.0) - phi
    dy = corrected_X(a, theta + RAD_PER_ARCSEC, cube) - corrected_X(a, theta, cube)
    return np.hypot(dx, dy)


def gamma_sensitivity(gamma: np.ndarray, phi: float = np.deg2rad(10.0),
                      theta: float = np.deg2rad(20.0)) -> np.ndarray:
    """The seed's ``Delta_gamma``: change of gamma_p (radians) per arcsecond of roll."""
    def gp(g):
        return np.arctan(np.tan(phi + g) * np.cos(theta))
    return gp(gamma + RAD_PER_ARCSEC) - gp(gamma)


def seed_figures(out_dir: str | Path, cube: CubeCorner | None = None,
                 grid_points: int = 241) -> dict[str, Any]:
    """Write the five figures as PNG and ``seed_figures.json`` into ``out_dir``.

    Returns
    -------
    dict
        ``mean_delta_mm_per_arcsec`` over [0, 60 deg]^2, ``bisection_steps`` of the seed's
        double bisection, and the recovered example angles in degrees.
    """
    cube = cube or CubeCorner()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ex_phi, ex_theta = np.deg2rad(10.0), np.deg2rad(20.0)
    x_p = float(corrected_X(ex_phi, ex_theta, cube))
    y_p = float(corrected_X(np.deg2rad(110.0), ex_theta, cube))

    wide = np.deg2rad(np.linspace(-15.0, 75.0, grid_points))
    P, T = np.meshgrid(wide, wide)
    for name, values, level, title in (
        ("fig6_X.png", corrected_X(P, T, cube), x_p, "X(phi, theta)"),
        ("fig7_X120.png", corrected_X(np.deg2rad(120.0) - P, T, cube), y_p,
         "X(120 deg - phi, theta)"),
    ):
        fig = new_figure()
        ax = fig.add_subplot()
        im = ax.pcolormesh(np.rad2deg(P), np.rad2deg(T), values, shading="auto")
        ax.contour(np.rad2deg(P), np.rad2deg(T), values, levels=[level], colors="w")
        fig.colorbar(im, ax=ax, label="mm")
        ax.set(xlabel="seed phi (deg)", ylabel="theta (deg)", title=f"corrected {title}")
        save_figure(fig, out / name)

    fig = new_figure()
    ax = fig.add_subplot()
    ax.contour(np.rad2deg(P), np.rad2deg(T), corrected_X(P, T, cube), levels=[x_p],
               colors="tab:blue")
    ax.contour(np.rad2deg(P), np.rad2deg(T), corrected_X(np.deg2rad(120.0) - P, T, cube),
               levels=[y_p], colors="tab:red")
    ax.plot([10.0], [20.0], "ko")
    ax.set(xlabel="seed phi (deg)", ylabel="theta (deg)",
           title="x_p = X (blue), y_p = X(120 - phi) (red)")
    save_figure(fig, out / "fig8_curves.png")

    square = np.deg2rad(np.linspace(0.0, 60.0, grid_points))
    P, T = np.meshgrid(square, square)
    delta = sensitivity(cube, P, T)
    fig = new_figure()
    ax = fig.add_subplot()
    im = ax.pcolormesh(np.rad2deg(P), np.rad2deg(T), delta * 1e5, shading="auto")
    fig.colorbar(im, ax=ax, label="1e-5 mm per arcsec")
    ax.set(xlabel="seed phi (deg)", ylabel="theta (deg)", title="Delta(phi, theta)")
    save_figure(fig, out / "fig9_delta.png")

    gamma = np.deg2rad(np.linspace(-15.0, 75.0, grid_points))
    dg = gamma_sensitivity(gamma) / RAD_PER_ARCSEC
    fig = new_figure()
    ax = fig.add_subplot()
    ax.plot(np.rad2deg(gamma), dg)
    ax.set(xlabel="gamma (deg)", ylabel="arcsec of gamma_p per arcsec of gamma",
           title="Delta_gamma at (10 deg, 20 deg)")
    save_figure(fig, out / "fig10_delta_gamma.png")

    sol = solve_seed_features(x_p, y_p, 0.0, cube)
    summary = {
        "l_mm": cube.l,
        "n": cube.n,
        "mean_delta_mm_per_arcsec": float(delta.mean()),
        "seed_mean_delta_mm_per_arcsec": 5e-5,
        "delta_range_mm_per_arcsec": [float(delta.min()), float(delta.max())],
        "delta_gamma_range": [float(dg.min()), float(dg.max())],
        "bisection_steps": bisection_steps(SEED_BRACKET, SEED_TOLERANCE) ** 2,
        "seed_bisection_steps": 340,
        "example_recovered_deg": {"phi": float(np.rad2deg(sol.psi)),
                                  "theta": float(np.rad2deg(sol.theta_raw))},
        "figures": ["fig6_X.png", "fig7_X120.png", "fig8_curves.png", "fig9_delta.png",
                    "fig10_delta_gamma.png"],
    }
    write_json(out / "seed_figures.json", summary)
    return summary
