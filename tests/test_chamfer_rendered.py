"""A rendered chamfered corner (real Mitsuba through ``cornersim render --chamfer``) solved by
the real CLI with all three methods, each within a tolerance derived from its own bound.

The bounds are computed here from first principles: the Cramér–Rao bound of the chamfered
image (the polygon less its three dark bands as strips, box pixels, the label's sensor noise)
with the apex free (how ``lsq`` solves by default) and known (how ``paper`` solves), the bound
of the pose from the three fitted band angles alone (``edge-lines --lines bands``) and the
first-order error of the seed's construction from the measured edges' covariances
(``edge-lines --lines polygon``). The render carries the chamfer as the entrance face's border
too (the render's default), which every method must model (tests/test_entrance_border.py).
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from cornersim.bounds import lit_level, noise_terms
from cornersim.sensor import SensorParams
from solver.cli import main
from solver.conventions import RAD_PER_ARCSEC, rotation_matrix
from solver.crb import fisher_bound, jacobian_of
from solver.edge_lines.band_image import chamfered_coverage
from solver.edge_lines.band_solve import measure_bands_array
from solver.edge_lines.model import line_angle_bound
from solver.edge_lines.polygon import construction_covariance
from solver.image_io import read_exr, read_image
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.sidecar import cube_of, label_values
from solver.solve import SolveOptions, measure_array

ANGLES = (250.0, 6.0, 40.0)
#: Tolerance in units of each method's own bound: an error of 5 of its RMS is a 1e-3-level
#: event even for the ratios measured on 20 renders (docs/solver.md, rendered table: lsq 1.5,
#: the band lines 0.9, the construction 0.9 of their own bounds, away from the one
#: ill-conditioned pose) and the render is seeded, so the test is deterministic; a real bias
#: of several bounds still fails it.
K = 5.0
#: The seed's double bisection stops at 1-arcsec brackets (noise-free error up to 0.42" on the
#: 20 renders) and uses two distances and one angle: RMS 4.1 times the image bound there.
PAPER_FLOOR_ARCSEC, PAPER_RATIO = 1.0, 4.1


def _solve(png, capsys, *args):
    assert main(["solve", str(png), *args]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.slow  # one render (~5 s) and four solves
def test_rendered_chamfer_solves_with_every_method_within_its_bound(tmp_path, capsys):
    exr = tmp_path / "ch.exr"
    subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", str(ANGLES[0]),
                    "--theta", str(ANGLES[1]), "--gamma", str(ANGLES[2]), "--l", "3",
                    "--chamfer", "0.1", "--pixel-size", "0.03", "--width", "192", "--height",
                    "192", "--center-x", "-0.03", "--center-y", "-0.09", "--optics", "ideal",
                    "--sensor", "default", "--seed", "3", "--out", str(exr)],
                   check=True, capture_output=True, timeout=300)
    png = exr.with_suffix(".png")
    label = json.loads(exr.with_suffix(".json").read_text())
    values = label_values(label)
    cube = cube_of(values)
    assert cube.chamfer_mm == cube.entrance_chamfer_mm == 0.1
    R = rotation_matrix(*np.deg2rad(ANGLES))
    grid = PixelGrid(192, 192, 0.03, -0.03, -0.09)

    jac = jacobian_of(lambda Rk, t: chamfered_coverage(Rk, cube, grid, t), R, cube.l,
                      translation=True)
    bright = lit_level(read_exr(exr)) * label["sensor"]["electrons_at_unit_irradiance"]
    noise = noise_terms(SensorParams(**label["sensor"]["parameters"]))
    crb = {f: fisher_bound(jac, bright, **noise, free_translation=f).geodesic_rms
           / RAD_PER_ARCSEC for f in (True, False)}
    opts = SolveOptions(0.03, -0.03, -0.09, cube)
    img = read_image(png).pixels
    bands = measure_bands_array(img, opts, 1.0).bands
    band_bound = line_angle_bound(R, cube.n, np.diag([b.cov[0, 0] for b in bands]))
    m = measure_array(img, opts, 1.0)
    assert m.n_edges == 6
    cons_bound = line_angle_bound(R, cube.n, construction_covariance(
        m.line_angles, m.line_offsets, m.line_covs))

    tol = {"lsq": K * crb[True],
           "paper": PAPER_FLOOR_ARCSEC + K * PAPER_RATIO * crb[False],
           "bands": K * band_bound / RAD_PER_ARCSEC,
           "polygon": K * cons_bound / RAD_PER_ARCSEC}
    runs = {"lsq": [], "paper": ["--method", "paper"],
            "bands": ["--method", "edge-lines", "--lines", "bands"],
            "polygon": ["--method", "edge-lines", "--lines", "polygon"]}
    for key, args in runs.items():
        rec = _solve(png, capsys, *args)
        assert rec["status"] == "ok", (key, rec)
        err = geodesic_error(R, np.array(rec["rotation"])) / RAD_PER_ARCSEC
        with capsys.disabled():
            print(f"{key}: error {err:.3f} arcsec, tolerance {tol[key]:.3f}")
        assert err < tol[key], (key, err, tol[key])
    # The bounds' order: the whole image (apex known) is the tightest; a free apex loosens it;
    # three band angles alone hold far less than the image (docs/solver.md: ~27x at l = 12.1).
    assert crb[False] < crb[True] < band_bound / RAD_PER_ARCSEC
