"""Dihedral-angle errors on rendered images: when the residual check sees them, how biased
the answer is below that, and whether the scaled sigma covers the error above it.

Run: ``PYTHONPATH=$PWD .venv/bin/python benchmarks/study_dihedral_detection.py
[--poses 4] [--magnitudes 0,1,2,5,10,20] [--out DIR]``. Prints one JSON object
(docs/solver.md, "Residual check"); about 20 s per image on the shared 2 cores.

Images: ``cornersim render --dihedral-errors`` (Mitsuba, the default diffraction optics,
the ``default`` 12-bit sensor, sensor seed = pose index, so every magnitude of a pose has the
same noise), l = 3 mm, n = 1.51, 0.03 mm pixels, 256 x 256, the frame centred on the polygon.
Poses: theta uniform in [5, 35] deg, phi and gamma uniform, apex on the axis; per pose one
random sign pattern ``s``, errors ``magnitude * s`` arcsec (all three of the same size).

Each PNG solved by the real CLI (``python -m solver solve``, default ``lsq``, free apex,
label values from the sidecar): status, whether the residual note fired, the reported sigma.
The same solve in process (:func:`solver.cli.solve.options_for`, :func:`solver.solve.measure_array`,
:func:`solver.solve.invert_measurements`: what the CLI runs) gives chi2, dof and the p-value
of every row, flagged or not (the CLI prints chi2 only in the note); its angles are checked
against the CLI's. ``bias``: the same in-process solve of the noise-free EXR (the render
before the sensor), so the error without noise. ``known``: the PNG's lines corrected for the
label's known errors (:func:`solver.dihedral_lines.corrected_lines` at the first solution),
re-inverted with the ideal corner. ``linear_*``: the linear model of the errors' effect on
the line inversion with that row's measured line covariances (:func:`visibility`).

Bound: the IDEAL corner's (no dihedral errors) free-apex Cramér–Rao bound through the label's
optics (:func:`solver.crb_optics.optics_image_jacobian`, :func:`solver.crb.fisher_bound`,
:func:`cornersim.bounds.noise_terms`, the image's lit level), geodesic RMS. ``z``: per-angle
error over the reported (scaled where the note fired) sigma, the largest of phi, theta, gamma.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from cornersim.bounds import lit_level, noise_terms
from cornersim.sensor import SensorParams
from solver.cli import build_parser
from solver.cli.solve import options_for
from solver.conventions import ARCSEC_PER_RAD, angles_from_rotation, rotation_matrix
from solver.crb import fisher_bound, jacobian_of
from solver.crb_optics import optics_image_jacobian
from solver.cube_corner import CubeCorner
from solver.dihedral_lines import corrected_lines, line_shifts
from solver.forward import returned_polygon
from solver.image_io import read_exr, read_image
from solver.imagefit.lines import lines_of_polygon
from solver.invert import invert_lines
from solver.invert.features import LineFeatures
from solver.metrics import angle_errors, geodesic_error
from solver.optics import OpticalSystem
from solver.pixel_grid import PixelGrid
from solver.sidecar import label_values
from solver.solve import features_of, invert_measurements, measure_array

L_MM, N, PIXEL_MM, SIZE = 3.0, 1.51, 0.03, 256
NOTE = "do not fit within their noise"


def in_process(path: Path, R_true: np.ndarray, known: bool) -> dict:
    """The CLI's lsq solve of one image, in process: error, chi2, dof, p-value; with
    ``known`` also the solve of the lines corrected for the label's dihedral errors."""
    name = str(path)
    options = options_for(build_parser().parse_args(["solve", name]), name)
    img = read_image(name)
    m = measure_array(img.pixels, options, img.quantization_step)
    r = invert_measurements([m], options)
    out = {"R": r.R[0], "err_arcsec": float(geodesic_error(R_true, r.R[0]) * ARCSEC_PER_RAD),
           "chi2": float(r.chi2[0]), "dof": int(r.dof[0]), "p_value": float(r.p_value[0])}
    if known:
        f = features_of([m])
        ok = f.valid[0]
        ang, off = corrected_lines(f.angle[0, ok], f.offset[0, ok], r.R[0], options.cube,
                                   r.t_xy[0])
        feats = LineFeatures.from_arrays(ang[None], off[None], f.cov[0, ok][None])
        rk = invert_lines(feats, CubeCorner(options.cube.l, options.cube.n), None,
                          scale_mm=options.pixel_mm, apex_max_mm=options.apex_max_mm)
        out["known_err_arcsec"] = float(geodesic_error(R_true, rk.R[0]) * ARCSEC_PER_RAD)
        out["known_chi2"] = float(rk.chi2[0])
        out["known_p_value"] = float(rk.p_value[0])
        out.update(visibility(f.angle[0, ok], f.cov[0, ok], R_true, options.cube))
    return out


def visibility(angle: np.ndarray, cov: np.ndarray, R: np.ndarray, cube: CubeCorner) -> dict:
    """The linear model of the errors' effect on the line inversion, from the measured lines'
    covariances: the lines' shift ``s`` (:func:`line_shifts`, per arcsec of the pattern) split
    into what the pose and apex absorb (the bias, geodesic, per arcsec) and the rest, whose
    squared norm in the covariances' metric is the residual check's non-centrality (per
    arcsec^2); and the factor on the pose's sigma if the three errors were fitted too."""
    ideal = CubeCorner(cube.l, cube.n)
    a0 = lines_of_polygon(returned_polygon(R, ideal).vertices)[0]
    idx = np.argmin(np.abs(np.angle(np.exp(1j * (a0[None, :] - angle[:, None])))), axis=1)

    def lines(Rk: np.ndarray, t: np.ndarray) -> np.ndarray:
        a, o = lines_of_polygon(returned_polygon(Rk, ideal, t).vertices)
        return np.column_stack([np.angle(np.exp(1j * (a - a0))), o])[idx].ravel()

    jac = jacobian_of(lines, R, cube.l, translation=True)
    J = np.vstack([jac.d_rotvec, jac.d_translation]).T  # (2 m, 5)
    W = np.linalg.inv(_block(cov))
    mag = float(np.max(np.abs(cube.dihedral_errors_arcsec)))

    def shift(errs) -> np.ndarray:
        _, da, do = line_shifts(R, CubeCorner(cube.l, cube.n, dihedral_errors_arcsec=errs))
        return np.column_stack([da, do])[idx].ravel()

    y = shift(cube.dihedral_errors_arcsec) / mag
    C = np.linalg.inv(J.T @ W @ J)
    beta = C @ J.T @ W @ y
    r = y - J @ beta
    D = np.column_stack([shift(tuple(10.0 * e)) / 10.0 for e in np.eye(3)])
    Jf = np.hstack([J, D])
    Cf = np.linalg.inv(Jf.T @ W @ Jf)
    return {"bias_per_arcsec": float(np.linalg.norm(beta[:3]) * ARCSEC_PER_RAD),
            "noncentrality_per_arcsec2": float(r @ W @ r),
            "sigma_factor_errors_fitted": float(np.sqrt(np.trace(Cf[:3, :3])
                                                        / np.trace(C[:3, :3])))}


def _block(cov: np.ndarray) -> np.ndarray:
    """Block-diagonal matrix of (m, 2, 2) covariances, (2 m, 2 m)."""
    m = len(cov)
    out = np.zeros((2 * m, 2 * m))
    for i in range(m):
        out[2 * i:2 * i + 2, 2 * i:2 * i + 2] = cov[i]
    return out


def ideal_bound(label: dict, exr: Path) -> float:
    """Geodesic RMS of the ideal corner's free-apex bound for this image (arcsec)."""
    cx, cy = label["image_center_mm"]
    grid = PixelGrid(SIZE, SIZE, PIXEL_MM, float(cx), float(cy))
    system = OpticalSystem(**label_values(label)["optics"])
    jac = optics_image_jacobian(np.asarray(label["R"], float), grid, CubeCorner(L_MM, N),
                                system, translation=True)
    bright = lit_level(read_exr(exr)) * float(label["sensor"]["electrons_at_unit_irradiance"])
    noise = noise_terms(SensorParams(**label["sensor"]["parameters"]))
    return fisher_bound(jac, bright, **noise, free_translation=True).geodesic_rms * ARCSEC_PER_RAD


def main() -> None:
    """Render, solve, bound; print the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=4)
    ap.add_argument("--magnitudes", default="0,1,2,5,10,20", help="arcsec, comma-separated")
    ap.add_argument("--out", type=Path, help="keep the renders here (default: a temp dir)")
    args = ap.parse_args()
    mags = [float(v) for v in args.magnitudes.split(",")]
    rng = np.random.default_rng(np.random.SeedSequence([12, 2026, 3]))
    tmp = None if args.out else tempfile.TemporaryDirectory()
    out = args.out or Path(tmp.name)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for k in range(args.poses):
        ang = np.array([rng.uniform(0, 360), rng.uniform(5, 35), rng.uniform(-60, 60)])
        signs = rng.choice([-1.0, 1.0], 3)
        R = rotation_matrix(*np.deg2rad(ang))
        V = returned_polygon(R, CubeCorner(L_MM, N)).vertices
        c = np.round((V.min(0) + V.max(0)) / 2.0 / PIXEL_MM) * PIXEL_MM
        bound = None
        for mag in mags:
            errs = (mag * signs + 0.0).tolist()
            exr = out / f"p{k}_d{mag:g}.exr"
            num = [repr(float(v)) for v in (*ang, *c)]
            cmd = [sys.executable, "-m", "cornersim", "render", "--phi", num[0], "--theta",
                   num[1], "--gamma", num[2], "--l", repr(L_MM), "--pixel-size", repr(PIXEL_MM),
                   "--width", str(SIZE), "--height", str(SIZE), "--center-x", num[3],
                   "--center-y", num[4], "--sensor", "default", "--seed", str(k),
                   "--out", str(exr)]
            if mag:
                # "=": a leading minus would read as an option
                cmd.append("--dihedral-errors=" + ",".join(repr(e) for e in errs))
            subprocess.run(cmd, check=True, capture_output=True)
            label = json.loads(exr.with_suffix(".json").read_text())
            bound = bound or ideal_bound(label, exr)
            rows.append({"pose": k, "angles_deg": ang.tolist(), "dihedral_arcsec": errs,
                         "magnitude_arcsec": mag, "bound_arcsec": bound, "R": R,
                         "png": exr.with_suffix(".png"), "exr": exr})
    p = subprocess.run([sys.executable, "-m", "solver", "solve", *[str(r["png"]) for r in rows]],
                       capture_output=True, text=True)
    recs = [json.loads(line) for line in p.stdout.splitlines() if line.strip()]
    for row, rec in zip(rows, recs, strict=True):
        row["status"], row["note"] = rec["status"], rec["note"] or rec["error"]
        row["flagged"] = bool(rec["note"] and NOTE in rec["note"])
        if rec["status"] != "ok":
            continue
        R_est = np.array(rec["rotation"])
        row["err_arcsec"] = float(geodesic_error(row["R"], R_est) * ARCSEC_PER_RAD)
        row["err_over_bound"] = row["err_arcsec"] / row["bound_arcsec"]
        err = angle_errors(angles_from_rotation(row["R"]),
                           np.deg2rad([rec["phi_deg"], rec["theta_deg"], rec["gamma_deg"]]))
        z = {a: float(err[a] * ARCSEC_PER_RAD / rec["sigma_arcsec"][a]) for a in err}
        row["z"] = z
        row["max_abs_z"] = max(abs(v) for v in z.values())
        ip = in_process(row["png"], row["R"], known=row["magnitude_arcsec"] > 0)
        row["in_process_vs_cli_arcsec"] = float(geodesic_error(ip.pop("R"), R_est)
                                                * ARCSEC_PER_RAD)
        row.update({key: ip[key] for key in ("chi2", "dof", "p_value")})
        row["chi2_over_dof"] = ip["chi2"] / ip["dof"]
        if "known_err_arcsec" in ip:
            row["known_err_over_bound"] = ip["known_err_arcsec"] / row["bound_arcsec"]
            row["known_chi2_over_dof"] = ip["known_chi2"] / ip["dof"]
            row["known_p_value"] = ip["known_p_value"]
            for key in ("bias_per_arcsec", "noncentrality_per_arcsec2",
                        "sigma_factor_errors_fitted"):
                row[f"linear_{key}"] = ip[key]
        nf = in_process(row["exr"], row["R"], known=row["magnitude_arcsec"] > 0)
        row["bias_over_bound"] = nf["err_arcsec"] / row["bound_arcsec"]
        if "known_err_arcsec" in nf:
            row["known_bias_over_bound"] = nf["known_err_arcsec"] / row["bound_arcsec"]
        row["silently_biased"] = bool(row["err_over_bound"] > 3.0 and not row["flagged"])

    def summary(mag: float) -> dict:
        g = [r for r in rows if r["magnitude_arcsec"] == mag and "err_arcsec" in r]
        keys = ("err_over_bound", "bias_over_bound", "chi2_over_dof", "max_abs_z",
                "known_err_over_bound", "known_bias_over_bound", "known_chi2_over_dof",
                "linear_bias_per_arcsec", "linear_noncentrality_per_arcsec2",
                "linear_sigma_factor_errors_fitted")
        s = {"rows": len(g), "flagged": sum(r["flagged"] for r in g),
             "silently_biased": sum(r["silently_biased"] for r in g)}
        for key in keys:
            v = [r[key] for r in g if key in r]
            if v:
                s[f"{key}_range"] = [float(min(v)), float(max(v))]
        return s

    result = {"images": "cornersim render --dihedral-errors (Mitsuba, default diffraction "
                        "optics) + default 12-bit sensor", "l_mm": L_MM, "pixel_mm": PIXEL_MM,
              "frame_px": SIZE, "by_magnitude": {f"{m:g}": summary(m) for m in mags},
              "rows": [{k: v for k, v in r.items() if k not in ("R", "png", "exr")}
                       for r in rows]}
    print(json.dumps(result, indent=1))
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
