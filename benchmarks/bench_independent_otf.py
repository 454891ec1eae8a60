"""Benchmark: independent incoherent-OTF images solved by the real CLI, against the optics CRB.

Run: ``PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_independent_otf.py [--poses 24]
[--seed 2026] [--fixed-pose I] [--keep DIR] [--json]``.

Each pose draws (numpy Generator from ``SeedSequence(seed)``) a small solid cube corner,
``l`` uniform in 2-4 mm, ``n = 1.51``, apex on the optical axis, ``theta`` uniform in
1-45 deg, ``phi`` and ``gamma`` uniform in 0-360 deg. Its image is made without
:mod:`solver.imagefit`, by the route of ``tests/_imagefit_images.py``: exact coverage
(:func:`solver.raster.coverage`) of the returned polygon (:func:`solver.forward.returned_polygon`)
on a grid 4 x finer than the 0.02 mm pixels, FFT, the analytic incoherent OTF of a circular
pupil ``(2/pi)(acos v - v sqrt(1 - v^2))`` at NA 0.0087 and 632.8 nm, inverse FFT, 4 x 4
binning (the pixel integral, fill factor 1). **In focus**: no defocus across the tilted face,
so the solve runs with ``--defocus off``.

The first ghost return of the uncoated entrance face is in the image, as in a render and as
the solver's optical fit models it by default (the CLI has no option to leave it out): the
unit image is ``1_H + g 1_G``, ``G = H ∩ (H + s)`` with ``s`` and ``g`` from
:func:`solver.imagefit.ghost.first_ghost` (checked against a ray trace in
tests/test_imagefit_ghost.py); ``G`` is clipped here (Sutherland-Hodgman), not by the solver's
:func:`solver.imagefit.lines.ghost_part`.

Camera: 3000 e- per fully lit pixel, a bias of 100 e- (kept above 0 so the read noise is not
clipped), Poisson shot noise, 5 e- RMS Gaussian read noise, gain 1 DN/e-, rounded and
clipped to 12 bits (0..4095), written as a 16-bit PNG (``cv2.imwrite``). The frame is the
polygon's bounding box plus a 24-pixel margin, its centre (rounded to 0.02 mm) given to
the CLI as ``--center-x/--center-y``. Each image is solved by a subprocess

    python -m solver solve IMG.png --no-label --pixel-size 0.02 --center-x X --center-y Y
        --l L --n 1.51 --na 0.0087 --wavelength 632.8 --defocus off

(the default ``lsq`` method with the free apex). The bound is the optics-aware Cramér-Rao
bound with the free apex (:func:`solver.crb_optics.optics_image_jacobian` with the ghost and
``translation=True``, :func:`solver.crb.fisher_bound` with ``free_translation=True``), the
same light, bias shot noise, read noise and quantisation step (1 e-). Reported: solved count,
the RMS geodesic error (:func:`solver.metrics.geodesic_error`) over the solved poses, the RMS
of the per-pose bounds, their ratio, and the RMS over poses of error / bound. ``--fixed-pose I``
repeats pose ``I`` of the draw with ``--poses`` independent noise draws (the estimator's
scatter at one pose against its bound).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import cv2
import numpy as np
import scipy.fft as sfft

from solver.conventions import rotation_matrix
from solver.crb import fisher_bound
from solver.crb_optics import optics_image_jacobian
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.ghost import first_ghost
from solver.metrics import geodesic_error
from solver.optics import OpticalSystem
from solver.pixel_grid import PixelGrid
from solver.raster import coverage

NA = 0.0087
WAVELENGTH_NM = 632.8
PIXEL_MM = 0.02
N_INDEX = 1.51
FINE = 4
MARGIN_PX = 24
BRIGHT_E = 3000.0
BIAS_E = 100.0
READ_E = 5.0
GAIN_DN_PER_E = 1.0
FULL_SCALE_DN = 4095
ARCSEC_PER_RAD = 180.0 / np.pi * 3600.0


def otf_circular(fx, fy, na: float = NA, wavelength_mm: float = WAVELENGTH_NM * 1e-6):
    """Incoherent OTF of an aberration-free circular pupil (fx, fy in cycles/mm)."""
    v = np.minimum(np.hypot(fx, fy) / (2.0 * na / wavelength_mm), 1.0)
    return (2.0 / np.pi) * (np.arccos(v) - v * np.sqrt(1.0 - v * v))


def clip_convex(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Intersection of two convex ccw polygons (Sutherland-Hodgman), vertices (k, 2) mm."""
    out = [tuple(p) for p in subject]
    for i in range(len(clip)):
        a, b = clip[i], clip[(i + 1) % len(clip)]
        inp, out = out, []
        if not inp:
            break

        def side(p, a=a, b=b):
            return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])

        for j in range(len(inp)):
            p, q = np.asarray(inp[j - 1]), np.asarray(inp[j])
            sp, sq = side(p), side(q)
            if sq >= 0:
                if sp < 0:
                    out.append(tuple(p + (q - p) * sp / (sp - sq)))
                out.append(tuple(q))
            elif sp >= 0:
                out.append(tuple(p + (q - p) * sp / (sp - sq)))
    return np.asarray(out, float).reshape(-1, 2)


def _ccw(v: np.ndarray) -> np.ndarray:
    area = 0.5 * np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    return v if area > 0 else v[::-1]


def unit_image(vertices, ghost_vertices, ghost_level: float, grid: PixelGrid) -> np.ndarray:
    """Noise-free image at unit light of ``1_H + g 1_G`` through the circular pupil's OTF."""
    W, H, pf = grid.width, grid.height, grid.pixel_mm / FINE
    ctr = (grid.center_x, grid.center_y)
    cov = coverage(vertices, W * FINE, H * FINE, pf, ctr)
    if ghost_vertices is not None and len(ghost_vertices) >= 3:
        cov = cov + ghost_level * coverage(ghost_vertices, W * FINE, H * FINE, pf, ctr)
    n = sfft.next_fast_len(2 * max(W, H) * FINE, real=True)  # period: twice the frame
    buf = np.zeros((n, n))
    buf[:H * FINE, :W * FINE] = cov
    fx = sfft.rfftfreq(n, pf)[None, :]
    fy = sfft.fftfreq(n, pf)[:, None]
    img = sfft.irfft2(sfft.rfft2(buf, workers=-1) * otf_circular(fx, fy), s=(n, n), workers=-1)
    return img[:H * FINE, :W * FINE].reshape(H, FINE, W, FINE).mean(axis=(1, 3))


def frame_of(vertices: np.ndarray) -> PixelGrid:
    """The polygon's bounding box plus :data:`MARGIN_PX`, its centre rounded to 0.02 mm."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    W, H = (int(v) + 2 * MARGIN_PX for v in np.ceil((hi - lo) / PIXEL_MM))
    c = np.round(0.5 * (lo + hi) / PIXEL_MM) * PIXEL_MM
    return PixelGrid(W, H, PIXEL_MM, float(c[0]), float(c[1]))


def draw_poses(n: int, seed: int) -> list[dict]:
    """``n`` poses and cube sizes from ``SeedSequence(seed)`` (angles in degrees, l in mm)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    return [{"l": float(rng.uniform(2.0, 4.0)), "theta": float(rng.uniform(1.0, 45.0)),
             "phi": float(rng.uniform(0.0, 360.0)), "gamma": float(rng.uniform(0.0, 360.0)),
             "noise_seed": int(rng.integers(2**31))} for _ in range(n)]


def make_image(pose: dict, path: str) -> tuple[np.ndarray, CubeCorner, PixelGrid, float]:
    """Write the pose's noisy 12-bit image to ``path``; returns (R, cube, grid, ghost level)."""
    R = rotation_matrix(*np.deg2rad([pose["phi"], pose["theta"], pose["gamma"]]))
    cube = CubeCorner(pose["l"], N_INDEX)
    v = _ccw(returned_polygon(R, cube).vertices)
    gh = first_ghost(R, cube)
    gv = clip_convex(v, v + gh.shift)
    grid = frame_of(v)
    mean_e = BIAS_E + BRIGHT_E * unit_image(v, gv, gh.level, grid)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(pose["noise_seed"])))
    e = rng.poisson(np.maximum(mean_e, 0.0)) + rng.normal(0.0, READ_E, mean_e.shape)
    dn = np.clip(np.round(e * GAIN_DN_PER_E), 0, FULL_SCALE_DN).astype(np.uint16)
    if not cv2.imwrite(path, dn):
        raise OSError(f"cannot write {path}")
    return R, cube, grid, gh.level


def solve_cli(path: str, cube: CubeCorner, grid: PixelGrid) -> dict:
    """One image through ``python -m solver solve`` (a subprocess); its JSON record."""
    cmd = [sys.executable, "-m", "solver", "solve", path, "--no-label",
           "--pixel-size", str(PIXEL_MM), "--center-x", repr(grid.center_x),
           "--center-y", repr(grid.center_y), "--l", repr(cube.l), "--n", str(N_INDEX),
           "--na", str(NA), "--wavelength", str(WAVELENGTH_NM), "--defocus", "off"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    lines = [ln for ln in out.stdout.splitlines() if ln.strip()]
    if not lines:
        return {"status": "error", "error": out.stderr.strip().splitlines()[-1:]}
    return json.loads(lines[-1])


def bound_rad(R: np.ndarray, cube: CubeCorner, grid: PixelGrid) -> float:
    """RMS geodesic free-apex optics CRB (radians) at the benchmark's light and noise."""
    system = OpticalSystem(na=NA, wavelength_nm=WAVELENGTH_NM, defocus=False)
    jac = optics_image_jacobian(R, grid, cube, system, translation=True, ghost=True)
    res = fisher_bound(jac, BRIGHT_E, read_e=READ_E, dark_e=BIAS_E,
                       quant_e=1.0 / GAIN_DN_PER_E, free_translation=True)
    return float(res.geodesic_rms)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=24)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--fixed-pose", type=int, metavar="I",
                    help="noise test: every image is pose I of the draw, each with its own noise")
    ap.add_argument("--keep", metavar="DIR", help="write the PNGs here (default: a temp dir)")
    ap.add_argument("--json", action="store_true", help="one JSON summary instead of a table")
    a = ap.parse_args(argv)
    tmp = None if a.keep else tempfile.TemporaryDirectory()
    folder = a.keep or tmp.name
    os.makedirs(folder, exist_ok=True)
    rows = []
    poses = draw_poses(a.poses, a.seed)
    if a.fixed_pose is not None:
        base = draw_poses(a.fixed_pose + 1, a.seed)[a.fixed_pose]
        poses = [{**base, "noise_seed": p["noise_seed"]} for p in poses]
    for i, pose in enumerate(poses):
        path = os.path.join(folder, f"pose_{i:02d}.png")
        R, cube, grid, g = make_image(pose, path)
        rec = solve_cli(path, cube, grid)
        ok = rec.get("status") == "ok"
        err = float(geodesic_error(R, np.array(rec["rotation"]))) if ok else float("nan")
        rows.append({**pose, "size_px": [grid.width, grid.height], "ghost_level": g,
                     "status": rec.get("status"), "error": rec.get("error"),
                     "note": rec.get("note"), "err_arcsec": err * ARCSEC_PER_RAD,
                     "bound_arcsec": bound_rad(R, cube, grid) * ARCSEC_PER_RAD})
        if not a.json:
            r = rows[-1]
            print(f"{i:2d} l={r['l']:.2f} th={r['theta']:5.1f} ph={r['phi']:5.1f} "
                  f"ga={r['gamma']:5.1f} {grid.width}x{grid.height} {r['status']} "
                  f"err={r['err_arcsec']:.3f}\" bound={r['bound_arcsec']:.3f}\""
                  + (f" note={r['note']}" if r["note"] else "")
                  + (f" error={r['error']}" if r["error"] else ""), flush=True)
    solved = [r for r in rows if r["status"] == "ok"]
    rms_err = float(np.sqrt(np.mean([r["err_arcsec"] ** 2 for r in solved]))) if solved else None
    rms_bound = float(np.sqrt(np.mean([r["bound_arcsec"] ** 2 for r in solved]))) \
        if solved else None
    # Per pose E[err^2] = bound^2 for an efficient estimator: the RMS of err / bound is
    # a second ratio that weights every pose alike (the first is led by the small cubes).
    rms_norm = float(np.sqrt(np.mean([(r["err_arcsec"] / r["bound_arcsec"]) ** 2
                                      for r in solved]))) if solved else None
    summary = {"poses": len(rows), "solved": len(solved), "rms_geodesic_arcsec": rms_err,
               "rms_bound_arcsec": rms_bound,
               "ratio": rms_err / rms_bound if solved else None,
               "rms_error_over_bound": rms_norm,
               "failed": [i for i, r in enumerate(rows) if r["status"] != "ok"]}
    if a.json:
        print(json.dumps({**summary, "rows": rows}))
    else:
        print(json.dumps(summary))
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
