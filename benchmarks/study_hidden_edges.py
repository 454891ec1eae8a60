"""The seed's methods on chamfered hexagons near the parallelogram transition (hidden edges).

Run: ``.venv/bin/python benchmarks/study_hidden_edges.py [--poses N]`` (~30 s for 24).
Prints one JSON object (docs/solver.md, "Chamfered corners").

Poses: random, theta in [22, 40] deg, kept when the returned polygon is a parallelogram or a
hexagon whose shortest pair is under 45 px: where the dark bands hide a hexagon's short pair
(:mod:`solver.edge_lines.hidden_edges`). l = 12.1 mm, chamfer and entrance border 0.1 mm,
0.03 mm pixels; images the exact coverage of the polygon less the bands
(:func:`solver.edge_lines.band_image.chamfered_coverage`) at 12-bit levels, no noise. Each
solved by :func:`solver.solve.solve_array` with ``paper``, ``edge-lines`` (``--lines
polygon`` and ``bands``) and ``lsq``: the geodesic error (arcsec) or the error message, and
whether the hexagon was completed (the record's note).
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import chamfered_coverage
from solver.errors import ApertureError
from solver.forward import returned_polygon
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.solve import SolveOptions, solve_array

PIXEL_MM = 0.03
SHORT_PX = 45.0
RUNS = (("paper", None), ("edge-lines", "polygon"), ("edge-lines", "bands"), ("lsq", None))


def main() -> None:
    """Draw, solve, print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=24)
    args = ap.parse_args()
    cube = CubeCorner(l=12.1, chamfer_mm=0.1, entrance_chamfer_mm=0.1)
    rng = np.random.default_rng(np.random.SeedSequence(4242))
    rows = []
    while len(rows) < args.poses:
        angles = [rng.uniform(0, 360), rng.uniform(22, 40), rng.uniform(-60, 60)]
        R = rotation_matrix(*np.deg2rad(angles))
        try:
            poly = returned_polygon(R, cube)
        except ApertureError:
            continue
        v = poly.vertices
        short = float(np.min(np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1)) / PIXEL_MM)
        if poly.n_edges == 6 and short > SHORT_PX:
            continue
        lo, hi = v.min(0), v.max(0)
        c = np.round((lo + hi) / 2.0 / PIXEL_MM) * PIXEL_MM
        grid = PixelGrid(int(np.ceil((hi[0] - lo[0]) / PIXEL_MM)) + 40,
                         int(np.ceil((hi[1] - lo[1]) / PIXEL_MM)) + 40, PIXEL_MM,
                         float(c[0]), float(c[1]))
        img = np.rint(64 + 3000 * chamfered_coverage(R, cube, grid)).astype(np.uint16)
        row = {"angles_deg": angles, "edges": poly.n_edges,
               "shortest_px": short if poly.n_edges == 6 else None}
        for method, lines in RUNS:
            rec = solve_array(img, SolveOptions(
                pixel_mm=PIXEL_MM, center_x=grid.center_x, center_y=grid.center_y, cube=cube,
                method=method, lines=lines))
            key = method if lines is None else f"{method} ({lines})"
            row[key] = (float(geodesic_error(R, np.array(rec["rotation"])) * ARCSEC_PER_RAD)
                        if rec["status"] == "ok" else rec["error"])
            row[f"{key} completed"] = bool(rec["note"] and "hidden by the dark bands"
                                           in rec["note"])
        rows.append(row)
    print(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
