"""Study: the bias of the solvers on polarised and broadband images, against tilt (issue 14).

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/study_sector_bias.py [--l 3] [--size 512]
[--tilts 10,20,30] [--cache DIR]``.

Noise-free renders (``cornersim.render``, uncoated TIR corner, n = 1.51 or N-BK7 for the
spectra) scaled to the default sensor's 10000 e- at irradiance 1, solved by

* ``default``: today's solver (single-level edge model, ``SolveOptions()``),
* ``single``: the single-level edge fit behind the sector pipeline's threshold and robust
  noise (:class:`solver.measure.sectors.SectorLevels` with ``single=True``), the baseline
  that isolates the level model,
* ``sector``: ``SolveOptions(sector_levels=True)``,
* ``spectrum`` (spectrum cases only): ``sector`` plus ``spectrum_nodes`` (the renderer's
  nodes' indices and weights, as a label's ``spectrum`` entry gives them),

each with ``lsq`` and the seed's method (``paper``). The error of a noise-free image is the
bias; the bound is the Cramér–Rao bound of the geodesic error (:func:`solver.crb.crb_image`,
the default sensor: 10000 e- times the image's 99.9th percentile level, read noise 2.5 e-,
0.38 DN/e-). One JSON line per image.
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

ARCSEC = 206264.806
CASES = {
    "unpolarized": dict(polarization="unpolarized"),
    "crossed": dict(polarization="linear:0", analyzer="linear:90"),
    "parallel": dict(polarization="linear:0", analyzer="linear:0"),
    "isolator": dict(polarization="linear:0", analyzer="pbs:0", waveplate="quarter:45"),
    "laser": dict(glass="N-BK7", spectrum="laser:632.8"),
    "led30": dict(glass="N-BK7", spectrum="led:632.8:30"),
}


def _render(case: str, theta: float, args, cache: str | None):
    from cornersim.render import RenderParams, render

    key = f"{case}_{theta:g}_{args.phi:g}_{args.gamma:g}_{args.l:g}_{args.size}"
    path = None if cache is None else os.path.join(cache, key + ".npz")
    if path and os.path.exists(path):
        z = np.load(path)
        return z["img"], float(z["n"])
    p = RenderParams(phi_deg=args.phi, theta_deg=theta, gamma_deg=args.gamma, l=args.l,
                     width=args.size, height=args.size, **CASES[case])
    img, label = render(p)
    n = float(label["n"])
    if path:
        np.savez(path, img=img, n=n)
    return img, n


def _nodes(case: str, theta: float, args) -> tuple | None:
    """``(indices, weights)`` of the render's spectrum rule (None without a spectrum)."""
    from cornersim.render import RenderParams
    from cornersim.render.spectral import check_spectrum, node_params, rules

    if "spectrum" not in CASES[case]:
        return None
    p = RenderParams(phi_deg=args.phi, theta_deg=theta, gamma_deg=args.gamma, l=args.l,
                     width=args.size, height=args.size, **CASES[case])
    lams, weights = rules(check_spectrum(p), p.spectrum_nodes)[0]
    return (tuple(float(node_params(p, lam).index()) for lam in lams),
            tuple(float(w) for w in weights))


def edge_spread(args) -> int:
    """Per tilt, the largest distance (pixels) between an edge's line at the wavelengths one
    standard deviation either side of the 30 nm (FWHM) LED's centre, N-BK7: the spread of
    the edge over the spectrum."""
    from cornersim.render.glass import get_glass
    from solver.conventions import rotation_matrix
    from solver.forward import returned_polygon_batch

    glass = get_glass("N-BK7")
    sig = 30.0 / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    n_lo, n_hi = (float(glass.index(632.8 + d)) for d in (-sig, sig))
    for theta in (float(t) for t in args.tilts.split(",")):
        R = rotation_matrix(*np.deg2rad([args.phi, theta, args.gamma]))
        a = returned_polygon_batch(R, args.l, n_lo)
        b = returned_polygon_batch(R, args.l, n_hi)
        d = np.abs(a.line_offset[0] - b.line_offset[0]) / 0.02
        print(json.dumps({"l_mm": args.l, "theta_deg": theta, "dn": n_lo - n_hi,
                          "edge_spread_px": float(np.nanmax(d))}))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run the study and print one JSON object per image and solver."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--l", type=float, default=3.0)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--phi", type=float, default=30.0)
    ap.add_argument("--gamma", type=float, default=10.0)
    ap.add_argument("--tilts", default="10,20,30")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--cache", default=None)
    ap.add_argument("--edge-spread", action="store_true",
                    help="print the edge spread of the 30 nm LED instead (no renders)")
    args = ap.parse_args(argv)
    if args.edge_spread:
        return edge_spread(args)

    from solver.conventions import rotation_matrix
    from solver.crb import crb_image
    from solver.cube_corner import CubeCorner
    from solver.errors import SolverError
    from solver.measure import measure_polygon
    from solver.measure.sectors import SectorLevels
    from solver.metrics import geodesic_error
    from solver.pixel_grid import PixelGrid
    from solver.solve import SolveOptions, measure_array, solve_measurement

    if args.cache:
        os.makedirs(args.cache, exist_ok=True)
    grid = PixelGrid(args.size, args.size, 0.02)
    for case in args.cases.split(","):
        for theta in (float(t) for t in args.tilts.split(",")):
            img, n = _render(case, theta, args, args.cache)
            cube = CubeCorner(l=args.l, n=n)
            R = rotation_matrix(*np.deg2rad([args.phi, theta, args.gamma]))
            e = img.astype(np.float64) * 10000.0
            level = float(np.percentile(img, 99.9))
            crb = crb_image(R, grid, 10000.0 * level, cube, read_noise_e=2.5,
                            quant_step_e=1 / 0.38).geodesic_rms * ARCSEC
            row = {"case": case, "theta_deg": theta, "n": n, "crb_arcsec": crb}
            nodes = _nodes(case, theta, args)
            for solver in ("default", "single", "sector") + (("spectrum",) if nodes else ()):
                for method in ("lsq", "paper"):
                    opts = SolveOptions(pixel_mm=0.02, cube=cube, method=method,
                                        sector_levels=solver in ("sector", "spectrum"),
                                        spectrum_nodes=nodes if solver == "spectrum" else None)
                    try:
                        if solver == "single":
                            m = measure_polygon(e, grid, sector_model=SectorLevels(single=True))
                        else:
                            m = measure_array(e, opts)
                        rec = solve_measurement(m, opts, case)
                        err = float(geodesic_error(R, np.array(rec["rotation"]))) * ARCSEC
                        row[f"{solver}_{method}"] = round(err, 3)
                    except SolverError as exc:
                        row[f"{solver}_{method}"] = f"error: {exc}"[:60]
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
