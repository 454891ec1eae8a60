"""Where the seed's method (``--method paper``) loses against the image bound on the renders.

Run after ``benchmarks/bench_edge_lines_rendered.py --out DIR``: ``.venv/bin/python
benchmarks/study_paper_error.py DIR`` (~1 min). Prints one JSON object (docs/solver.md,
"On rendered images").

For each render ``DIR/k.png`` with its label and EXR, ``paper``'s geodesic error (arcsec) on
three images: the exact coverage of the chamfered polygon of the label's pose
(:func:`solver.edge_lines.band_image.chamfered_coverage`, with the entrance border, no
noise), the EXR (the renderer's noise-free irradiance) and the PNG (the sensor's noise);
each measured as the CLI measures it (:func:`solver.solve.measure_array`, the bands left out,
hidden short edges completed, :func:`solver.edge_lines.hidden_edges.complete_measurement`)
and solved by :func:`solver.seed_method.solve_paper` twice: with the seed's 1-arcsec
bisection and with one to :data:`TIGHT_RAD`. The exact images give the measurement's bias
(tight) and the bisection's floor (1"); the EXR the renderer's floor; the PNG the total.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.edge_lines.band_image import chamfered_coverage
from solver.edge_lines.hidden_edges import complete_measurement
from solver.image_io import read_exr, read_image
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.seed_method import SEED_TOLERANCE, solve_paper
from solver.sidecar import cube_of, label_values
from solver.solve import SolveOptions, measure_array

#: Stopping width of the tight bisection, radians.
TIGHT_RAD = 1e-10
COLUMNS = ("exact_tight", "exact_seed", "exr_tight", "exr_seed", "png_tight", "png_seed")


def errors(png: Path) -> tuple[list[float], bool]:
    """The six errors (arcsec, :data:`COLUMNS`) of one render, and whether its hexagon was
    completed (short edges hidden by the bands)."""
    label = json.loads(png.with_suffix(".json").read_text())
    values = label_values(label)
    cube = cube_of(values)
    R = np.asarray(label["R"], float)
    grid = PixelGrid(int(label["width"]), int(label["height"]), values["pixel_mm"],
                     values["center_x"], values["center_y"])
    opts = SolveOptions(pixel_mm=values["pixel_mm"], center_x=values["center_x"],
                        center_y=values["center_y"], cube=cube)
    out, completed = [], False
    for img, step in ((chamfered_coverage(R, cube, grid), 0.0),
                      (read_exr(png.with_suffix(".exr")), 0.0),
                      (read_image(png).pixels, 1.0)):
        m, note = complete_measurement(measure_array(img, opts, step), cube, values["pixel_mm"])
        completed = completed or note is not None
        for tol in (TIGHT_RAD, SEED_TOLERANCE):
            s = solve_paper(m.line_angles[None], m.line_distances[None], cube,
                            m.centroid[None], tolerance=tol)
            est = rotation_matrix(s.phi[0], s.theta[0], s.gamma[0])
            out.append(float(geodesic_error(R, est)) * ARCSEC_PER_RAD)
    return out, completed


def main() -> None:
    """Measure every render of DIR; print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="the --out of bench_edge_lines_rendered.py")
    args = ap.parse_args()
    pngs = sorted(args.dir.glob("[0-9][0-9][0-9].png"))
    if not pngs:
        raise SystemExit(f"no renders NNN.png in {args.dir}")
    rows, done = zip(*(errors(p) for p in pngs), strict=True)
    e = np.array(rows)
    whole = ~np.array(done)

    def rms(x: np.ndarray) -> list[float]:
        return np.sqrt(np.mean(x ** 2, axis=0)).tolist()

    print(json.dumps({
        "columns": COLUMNS,
        "rms_arcsec": dict(zip(COLUMNS, rms(e), strict=True)),
        "max_arcsec": dict(zip(COLUMNS, e.max(axis=0).tolist(), strict=True)),
        "rms_whole_hexagons_arcsec": dict(zip(COLUMNS, rms(e[whole]), strict=True)),
        "completed_poses": [int(p.stem) for p, d in zip(pngs, done, strict=True) if d],
        "per_pose_arcsec": {p.stem: r for p, r in zip(pngs, e.tolist(), strict=True)},
    }, indent=1))


if __name__ == "__main__":
    main()
