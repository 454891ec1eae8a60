"""The two-trip light at the acute corner of (100, 35, -20) deg: the multi-trip trace against
the render (docs/optics.md, "A bright spot at acute corners").

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/study_two_trip_corner.py [--rays 16,32,64,256]
[--spp 1,4,16]``. Prints one JSON object: the path classes of the accepted leaves beyond one
trip, their exit tilt, weight and entry->exit Jacobian; the window's extra light (hits > 4)
from :func:`solver.raytrace_trips.trace_trips` at each ray grid (rays per 0.02 mm cell, per
side) and its sampling error against the finest; and the ideal render of the 32 x 32 px window
(``--round-trips 3`` minus ``1``, in process: :func:`cornersim.render.render`) at each spp,
against the finest trace: total and largest pixel difference, in pixels' full power and in
levels of the primary. Defaults: l = 12.1 mm, n = 1.51, 0.02 mm pixels, the 0.5 deg stop.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.pixel_grid import PixelGrid
from solver.raytrace_trips import beam_grid, path_label, trace_trips, trip_image

POSE_DEG = (100.0, 35.0, -20.0)
ACCEPT_DEG = 0.5
#: The entry region of the two-trip path (a full-beam pass found it there; see the test).
ENTRY_BOX = PixelGrid(8, 8, 0.02, -10.35, 9.312)


def _jacobian(R, cube, x0, hit, h=1e-4):
    """d(exit xy) / d(entry xy) of the leaf at ``hit`` of the ray entering at ``x0``."""
    pts = np.array([x0, x0 + [h, 0.0], x0 + [0.0, h]])
    tr = trace_trips(R, cube, pts, hits=hit)
    sel = [np.flatnonzero((tr.ray == i) & (tr.hit == hit))[0] for i in range(3)]
    P = tr.point[sel, :2]
    return np.column_stack([(P[1] - P[0]) / h, (P[2] - P[0]) / h])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", default="16,32,64,256", help="rays per cell per side, comma list")
    ap.add_argument("--spp", default="1,4,16", help="render spp values, comma list")
    args = ap.parse_args()
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    cube = CubeCorner()
    corner = returned_polygon(R, cube).vertices[3]
    win = PixelGrid(32, 32, 0.02, *corner)
    out: dict = {"pose_deg": POSE_DEG, "window_center_mm": corner.tolist(), "trace": {}}
    maps = {}
    for m in sorted(int(v) for v in args.rays.split(",")):
        xy, ray_power = beam_grid(ENTRY_BOX, m)
        tr = trace_trips(R, cube, xy, hits=12)
        late = np.flatnonzero(tr.accepted(ACCEPT_DEG) & (tr.hit > 4))
        maps[m] = trip_image(tr, win, ray_power, ACCEPT_DEG, tr.hit > 4)
        out["trace"][m] = {"extra_total": float(maps[m].sum()), "leaves": int(late.size)}
    finest = max(maps)
    for m in maps:
        out["trace"][m]["vs_finest_total"] = float(maps[m].sum() - maps[finest].sum())
        out["trace"][m]["vs_finest_max_px"] = float(np.abs(maps[m] - maps[finest]).max())
    labels = sorted({path_label(tr, i) for i in late})
    entry = xy[tr.ray[late]]
    i0 = late[np.argmin(np.linalg.norm(entry - entry.mean(0), axis=1))]  # mid-region ray
    out["paths"] = labels
    out["exit_tilt_deg"] = float(np.degrees(np.arccos(tr.direction[i0, 2])))
    out["weight_per_ray"] = float(tr.power[i0])
    out["jacobian"] = _jacobian(R, cube, xy[tr.ray[i0]], int(tr.hit[i0])).round(4).tolist()
    from cornersim.render import RenderParams, render

    level = None
    out["render"] = {}
    for spp in (int(v) for v in args.spp.split(",")):
        img = {}
        for k in (1, 3):
            p = RenderParams(phi_deg=POSE_DEG[0], theta_deg=POSE_DEG[1], gamma_deg=POSE_DEG[2],
                             width=32, height=32, center=tuple(corner), round_trips=k, spp=spp)
            img[k] = np.asarray(render(p)[0], float)
        if level is None:
            level = float(np.median(img[1][img[1] > 0.5 * img[1].max()]))
        extra = img[3] - img[1]
        diff = extra - maps[finest]
        out["render"][spp] = {"extra_total": float(extra.sum()),
                              "total_diff": float(diff.sum()),
                              "max_px_diff": float(np.abs(diff).max()),
                              "max_px_diff_levels": float(np.abs(diff).max() / level),
                              "peak_k3_levels": float(img[3].max() / level)}
    out["level"] = level
    out["extra_levels"] = float(maps[finest].sum() / level)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
