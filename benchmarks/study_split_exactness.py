"""Study: exactness of the edge-cell split where a cell accepts more than one leaf.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/study_split_exactness.py [--thetas 0,0.1,0.3,5,20]
[--round-trips 1,3] [--phi 0]``.

Each render (ideal corner, l = 3 mm, 128 x 128 px of 0.05 mm, n = 1.51) is compared with the
sum of its one-slot renders (the integrator's ``slots`` property: each records one hit's
leaves, so each is refined along its own edges alone) and, at one round trip, with the exact
coverage (:func:`solver.raster.coverage`) of the returned region
(:func:`solver.forward_cut.returned_region`) plus, where the glint is accepted, the entrance
triangle. Errors are fractions of the closed-form primary level. One line per render, with
the first 16 hex digits of the image's SHA-256.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from cornersim.render import RenderParams, render  # noqa: E402
from cornersim.render.renderer import _render_images  # noqa: E402
from solver.forward_cut import returned_region  # noqa: E402
from solver.raster import coverage  # noqa: E402
from tests.render_fixtures import primary_level  # noqa: E402


def _ccw(v: np.ndarray) -> np.ndarray:
    """The polygon's vertices counter-clockwise."""
    v = np.asarray(v, float)
    x, y = v[:, 0], v[:, 1]
    return v if (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() > 0 else v[::-1]


def study(theta: float, round_trips: int, phi: float) -> str:
    """One render's errors, as a line of text."""
    p = RenderParams(phi_deg=phi, theta_deg=theta, gamma_deg=0.0, l=3.0, width=128,
                     height=128, pixel_mm=0.05, round_trips=round_trips)
    img, _ = render(p)
    level = primary_level(p)
    slots = list(range(1 + 4 * round_trips))
    parts, _ = _render_images(p, [{"slots": str(k)} for k in slots])
    ref = np.sum([a.astype(np.float64) for a in parts], axis=0)
    lit = [k for k, a in zip(slots, parts, strict=True) if a.any()]
    err = np.abs(img - ref) / level
    line = (f"theta {theta} round_trips {round_trips} phi {phi}: slots lit {lit}; "
            f"max|render - sum of slots| {err.max():.2e} (pixels > 1e-4: {(err > 1e-4).sum()})")
    if round_trips == 1:
        region = returned_region(p.rotation(), p.corner(), np.zeros(2))
        model = level * coverage(_ccw(region.boundary), 128, 128, 0.05)
        if 0 in lit:
            tri = (p.rotation() @ p.corner().entrance_vertices().T).T[:, :2]
            model = model + parts[0].max() * coverage(_ccw(tri), 128, 128, 0.05)
        line += f"; max|render - exact| {np.abs(img - model).max() / level:.2e}"
    return line + f"; sha256 {hashlib.sha256(img.tobytes()).hexdigest()[:16]}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--thetas", default="0,0.1,0.3,5,20", help="tilts, degrees")
    ap.add_argument("--round-trips", default="1,3", help="round trips followed")
    ap.add_argument("--phi", type=float, default=0.0, help="azimuth, degrees")
    args = ap.parse_args()
    for theta in (float(t) for t in args.thetas.split(",")):
        for rt in (int(r) for r in args.round_trips.split(",")):
            print(study(theta, rt, args.phi), flush=True)


if __name__ == "__main__":
    main()
