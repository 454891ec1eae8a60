"""The solve methods on RENDERED images of a chamfered corner, each beside its bound.

Run: ``.venv/bin/python benchmarks/bench_edge_lines_rendered.py [--poses N] [--pixel-size MM]
[--chamfer MM] [--theta-max DEG] [--optics ideal|diffraction] [--out DIR]``. Prints one
JSON object (docs/solver.md, "Edge lines", rendered table); about 40 s per pose on the shared
2 cores (ideal optics; several times that with diffraction).

Images: ``cornersim render --chamfer MM --sensor default`` (Mitsuba, ideal optics, or with
``--optics diffraction`` the render's default diffraction optics: incoherent light at
NA = sin 0.5 deg, defocus across the tilted face; the default 12-bit sensor, seed = pose
index), l = 12.1 mm, n = 1.51, the chamfer also the
entrance face's border (the render's default), apex on the axis; each frame fits its polygon
with a 24-pixel margin. Random hexagons, theta in [5, ``--theta-max``] deg (only poses whose
returned polygon is a hexagon). Every image is solved by the real CLI, ``python -m solver
solve`` (the pixel size, centre and corner from the sidecar label), with ``--method lsq``
(free apex, the default), ``paper``, ``edge-lines --lines bands`` and ``edge-lines --lines
polygon``; the EXR (noise-free irradiance) too, for each method's model floor. Bounds: the
Cramér-Rao bound of the whole chamfered image (with diffraction optics: validate's bound,
:func:`cornersim.bounds.label_bound`, the corner's region with its bands through the label's
optics, :func:`solver.crb_cut.crb_cut`; until 2026-12-24 the polygon through the optics
without the bands, which docs/solver.md's table has; else the polygon less its bands as strips,
:func:`solver.edge_lines.band_image.chamfered_coverage`, box pixels, the sample's sensor
noise, :func:`cornersim.bounds.noise_terms`), with the apex free (how ``lsq`` solves) and
known (how ``paper`` and ``edge-lines`` solve); for the band lines also the bound from the
three band angles alone (their fitted covariance, :func:`solver.edge_lines.model.line_angle_bound`),
for the polygon's lines the first-order error of the seed's construction from the measured
edges' covariances (:func:`solver.edge_lines.polygon.construction_covariance`), and for
``paper`` the error its own estimator makes from the measured edges' noise:
:data:`PAPER_DRAWS` Monte-Carlo draws of the six lines from their fitted covariances, each
solved by :func:`solver.seed_method.solve_paper` with a :data:`PAPER_TIGHT_RAD` bisection
(the seed's 1-arcsec stop is a separate floor), its RMS geodesic distance from the solve of
the undrawn lines (the labelling may change between draws, as it may between noise draws).
Hexagons whose two short edges the bands hide (four measured edges) are completed from the
band lines (:func:`solver.edge_lines.hidden_edges.complete_measurement`) for these bounds,
as the seed's methods complete them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from cornersim.bounds import FREE_APEX, KNOWN_APEX, label_bound, lit_level, noise_terms
from cornersim.sensor import SensorParams
from solver.centroid import least_squares_point
from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.crb import fisher_bound, jacobian_of
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import chamfered_coverage
from solver.edge_lines.band_solve import measure_bands_array
from solver.edge_lines.hidden_edges import complete_measurement
from solver.edge_lines.model import line_angle_bound
from solver.edge_lines.polygon import construction_covariance
from solver.errors import SolverError
from solver.forward import returned_polygon
from solver.image_io import read_exr, read_image
from solver.metrics import geodesic_error
from solver.optics import OpticalSystem
from solver.pixel_grid import PixelGrid
from solver.seed_method import solve_paper
from solver.sidecar import cube_of, label_values
from solver.solve import SolveOptions, measure_array

RUNS = (("lsq", ["--method", "lsq"]), ("paper", ["--method", "paper"]),
        ("edge-lines (bands)", ["--method", "edge-lines", "--lines", "bands"]),
        ("edge-lines (polygon)", ["--method", "edge-lines", "--lines", "polygon"]))
MARGIN_PX = 24
#: Monte-Carlo draws of the measured lines for ``paper``'s noise error, and its bisection's
#: stopping width (radians; the seed's is 1 arcsec = 4.8e-6 rad).
PAPER_DRAWS = 200
PAPER_TIGHT_RAD = 1e-10


def render(k: int, angles: np.ndarray, cube: CubeCorner, pixel_mm: float, out: Path,
           optics: str = "ideal") -> Path:
    """Render pose ``k`` with the CLI into ``out/k.exr`` (+ ``.png``, ``.json``)."""
    poly = returned_polygon(rotation_matrix(*np.deg2rad(angles)), cube)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    c = np.round((lo + hi) / 2.0 / pixel_mm) * pixel_mm
    W = int(np.ceil((hi[0] - lo[0]) / pixel_mm)) + 2 * MARGIN_PX
    H = int(np.ceil((hi[1] - lo[1]) / pixel_mm)) + 2 * MARGIN_PX
    exr = out / f"{k:03d}.exr"
    label = exr.with_suffix(".json")
    if exr.is_file() and exr.with_suffix(".png").is_file() and label.is_file():
        old = json.loads(label.read_text())  # reuse a render of the same pose and camera
        same = (np.allclose([old["angles_deg"][a] for a in ("phi", "theta", "gamma")], angles,
                            rtol=0, atol=1e-12) and old["pixel_mm"] == pixel_mm
                and old["cube"]["chamfer_mm"] == cube.chamfer_mm and old["l_mm"] == cube.l
                and old.get("optics", {}).get("model", "ideal") == optics)
        if same:
            return exr
    cmd = [sys.executable, "-m", "cornersim", "render", "--phi", repr(float(angles[0])),
           "--theta", repr(float(angles[1])), "--gamma", repr(float(angles[2])),
           "--l", repr(cube.l),
           "--chamfer", repr(cube.chamfer_mm), "--pixel-size", repr(pixel_mm),
           "--width", str(W), "--height", str(H), "--center-x", repr(float(c[0])),
           "--center-y", repr(float(c[1])), "--optics", optics, "--sensor", "default",
           "--seed", str(k), "--out", str(exr)]
    subprocess.run(cmd, check=True, capture_output=True)
    return exr


def solve(paths: list[Path], args: list[str]) -> list[dict]:
    """``python -m solver solve PATHS ARGS`` -> records (the label beside each image)."""
    p = subprocess.run([sys.executable, "-m", "solver", "solve", *map(str, paths), *args],
                       capture_output=True, text=True)
    return [json.loads(line) for line in p.stdout.splitlines() if line.strip()]


def bounds(label: dict, exr: Path) -> tuple[float, float, float, float]:
    """Free-apex and known-apex image bounds, the band-angle bound, the first-order error
    of the seed's construction from the measured edges' covariances and ``paper``'s error
    from their noise (:func:`paper_noise`); geodesic, radians."""
    values = label_values(label)
    cube = cube_of(values)
    R = np.asarray(label["R"], float)
    grid = PixelGrid(int(label["width"]), int(label["height"]), values["pixel_mm"],
                     values["center_x"], values["center_y"])
    level = lit_level(read_exr(exr))
    system = OpticalSystem(**values["optics"]) if values.get("optics") else None
    if system is None:
        jac = jacobian_of(lambda Rk, t: chamfered_coverage(Rk, cube, grid, t), R, cube.l,
                          translation=True)
        block = label["sensor"]
        bright = level * float(block["electrons_at_unit_irradiance"])
        noise = noise_terms(SensorParams(**block["parameters"]))
        free = fisher_bound(jac, bright, **noise, free_translation=True).geodesic_rms
        known = fisher_bound(jac, bright, **noise).geodesic_rms
    else:  # validate's: the region with its bands through the optics (solver.crb_cut)
        free, known = (label_bound(label, level, apex=a)["sigma"]["geodesic"]
                       for a in (FREE_APEX, KNOWN_APEX))
    opts = SolveOptions(pixel_mm=values["pixel_mm"], center_x=values["center_x"],
                        center_y=values["center_y"], cube=cube, optics=system)
    img = read_image(exr.with_suffix(".png")).pixels
    try:  # the measured bands' and edges' covariances (NaN where the image is not measured)
        bm = measure_bands_array(img, opts, 1.0)
        band = line_angle_bound(R, cube.n, np.diag([b.cov[0, 0] for b in bm.bands]))
        m4 = measure_array(img, opts, 1.0)
        m, _ = complete_measurement(m4, cube, values["pixel_mm"])
    except SolverError:
        return free, known, np.nan, np.nan, np.nan
    if m.n_edges != 6:
        return free, known, band, np.nan, np.nan
    poly = line_angle_bound(R, cube.n, construction_covariance(
        m.line_angles, m.line_offsets, m.line_covs))
    seed = np.random.SeedSequence([12, 7, 3, int(label.get("seed", 0))])
    return free, known, band, poly, paper_noise(m, cube, seed)


def _paper_poses(ang: np.ndarray, off: np.ndarray, pairs: list[int], cube: CubeCorner):
    """``solve_paper`` (bisection to PAPER_TIGHT_RAD) of lines (N, 6), the centroid from the
    opposite pairs ``pairs`` (i, i + 3), as the measurement finds it; rotations (N, 3, 3)."""
    p = np.asarray(pairs)
    cx, cy, _ = least_squares_point(np.cos(ang[:, p]) - np.cos(ang[:, p + 3]),
                                    np.sin(ang[:, p]) - np.sin(ang[:, p + 3]),
                                    off[:, p] - off[:, p + 3])
    dist = off - np.cos(ang) * cx[:, None] - np.sin(ang) * cy[:, None]
    s = solve_paper(ang, dist, cube, np.stack([cx, cy], -1), tolerance=PAPER_TIGHT_RAD)
    return rotation_matrix(s.phi, s.theta, s.gamma)


def paper_noise(m, cube: CubeCorner, seed: np.random.SeedSequence) -> float:
    """RMS geodesic error (radians) of ``paper`` from the measured lines' noise: PAPER_DRAWS
    draws of the six lines from their covariances (independent edges), each solved, against
    the solve of the lines themselves; the centroid from the measured pairs (a completed
    edge has no pixels), as the measurement has it."""
    rng = np.random.default_rng(seed)
    ang0, off0 = m.line_angles, m.line_offsets
    pairs = [i for i in range(3) if m.edges[i].n_pixels > 0 and m.edges[i + 3].n_pixels > 0]
    d = np.stack([rng.multivariate_normal(np.zeros(2), c, PAPER_DRAWS) for c in m.line_covs], 1)
    R0 = _paper_poses(ang0[None], off0[None], pairs, cube)[0]
    Rk = _paper_poses(ang0 + d[..., 0], off0 + d[..., 1], pairs, cube)
    return float(np.sqrt(np.nanmean(geodesic_error(R0, Rk) ** 2)))


def main() -> None:
    """Render, solve, bound; print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--pixel-size", type=float, default=0.03, help="mm")
    ap.add_argument("--l", type=float, default=12.1, help="apex to entrance face, mm")
    ap.add_argument("--chamfer", type=float, default=0.1, help="chamfer width, mm")
    ap.add_argument("--theta-max", type=float, default=45.0, help="deg")
    ap.add_argument("--optics", choices=("ideal", "diffraction"), default="ideal",
                    help="the renders' optics (default ideal)")
    ap.add_argument("--out", type=Path, help="keep the renders here (default: a temp dir); "
                    "renders of the same pose and camera already there are reused")
    args = ap.parse_args()
    rng = np.random.default_rng(np.random.SeedSequence([12, 7, 3]))
    cube = CubeCorner(l=args.l, chamfer_mm=args.chamfer, entrance_chamfer_mm=args.chamfer)
    tmp = None if args.out else tempfile.TemporaryDirectory()
    out = args.out or Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    poses: list[list[float]] = []
    while len(poses) < args.poses:
        angles = np.array([rng.uniform(0, 360), rng.uniform(5, args.theta_max),
                           rng.uniform(-60, 60)])
        if returned_polygon(rotation_matrix(*np.deg2rad(angles)), cube).n_edges == 6:
            poses.append(angles.tolist())
    exrs = [render(k, np.array(a, float), cube, args.pixel_size, out, args.optics)
            for k, a in enumerate(poses)]
    labels = [json.loads(p.with_suffix(".json").read_text()) for p in exrs]
    pngs = [p.with_suffix(".png") for p in exrs]
    b = np.array([bounds(lab, p) for lab, p in zip(labels, exrs, strict=True)])
    err: dict[str, list[float]] = {}
    floor: dict[str, list[float]] = {}
    msgs: dict[str, list[str]] = {}
    for key, flags in RUNS:
        recs = solve(pngs + exrs, flags)
        e = [geodesic_error(np.asarray(lab["R"]), np.asarray(r["rotation"]))
             if r["status"] == "ok" else np.nan
             for lab, r in zip(labels + labels, recs, strict=True)]
        err[key], floor[key] = e[:len(pngs)], e[len(pngs):]
        msgs[key] = sorted({r["error"] for r in recs if r["status"] != "ok"})

    def rms(x) -> float:
        return float(np.sqrt(np.nanmean(np.square(x))) * ARCSEC_PER_RAD)

    def ratio(e, bound) -> float:
        e = np.asarray(e, float)
        ok = np.isfinite(e) & np.isfinite(bound)
        return float(np.sqrt(np.mean(e[ok] ** 2) / np.mean(bound[ok] ** 2)))

    col = {"lsq": 0, "paper": 1, "edge-lines (bands)": 2, "edge-lines (polygon)": 3}

    free, known, band, cons = rms(b[:, 0]), rms(b[:, 1]), rms(b[:, 2]), rms(b[:, 3])
    paper_noise_rms = rms(b[:, 4])
    result = {
        "images": f"cornersim render --chamfer --optics {args.optics} (Mitsuba) + default "
                  "12-bit sensor",
        "pixel_mm": args.pixel_size, "l_mm": args.l, "chamfer_mm": args.chamfer,
        "poses_deg": poses,
        "rms_geodesic_arcsec": {k: rms(v) for k, v in err.items()},
        "max_geodesic_arcsec": {k: float(np.nanmax(v) * ARCSEC_PER_RAD) if np.any(
            np.isfinite(v)) else None for k, v in err.items()},
        "failed": {k: int(np.sum(np.isnan(v))) for k, v in err.items()},
        "failure_messages": msgs,
        "noise_free_max_arcsec": {k: float(np.nanmax(v) * ARCSEC_PER_RAD) if np.any(
            np.isfinite(v)) else None for k, v in floor.items()},
        "noise_free_failed": {k: int(np.sum(np.isnan(v))) for k, v in floor.items()},
        "crb_image_free_apex_rms_arcsec": free,
        "crb_image_known_apex_rms_arcsec": known,
        "crb_band_angles_rms_arcsec": band,
        "construction_sigma_rms_arcsec": cons,
        "paper_noise_rms_arcsec": paper_noise_rms,
        "rms_over_paper_noise": {"paper": ratio(err["paper"], b[:, 4])},
        "per_pose_arcsec": {
            "bounds_free_known_band_construction": (b[:, :4] * ARCSEC_PER_RAD).tolist(),
            "paper_noise": (b[:, 4] * ARCSEC_PER_RAD).tolist(),
            **{k: (np.asarray(v) * ARCSEC_PER_RAD).tolist() for k, v in err.items()}},
        # Ratios over the poses the method solved (its failures have no error).
        "rms_over_known_apex_bound": {k: ratio(v, b[:, 1]) for k, v in err.items()},
        "rms_over_own_bound": {k: ratio(v, b[:, col[k]]) for k, v in err.items()},
        "median_error_over_own_bound": {
            k: float(np.nanmedian(np.asarray(v) / b[:, col[k]])) for k, v in err.items()},
        "own_bound": {"lsq": "image, free apex", "paper": "image, known apex",
                      "edge-lines (bands)": "band angles",
                      "edge-lines (polygon)": "the construction's first-order error"},
    }
    print(json.dumps(result, indent=1))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
