"""solver.dihedral_lines: the edge lines' shift from known dihedral errors, and its removal."""

from __future__ import annotations

import numpy as np
import pytest

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.dihedral_lines import corrected_lines, line_shifts
from solver.forward_dihedral_region import order_polygons
from solver.invert import invert_lines
from solver.invert.features import LineFeatures
from solver.measure import measure_polygon
from solver.metrics import geodesic_error
from solver.outline.optics import convex_intersection
from solver.pixel_grid import PixelGrid
from solver.raster import coverage
from solver.solve import features_of

POSE = np.deg2rad([110.0, 18.0, 25.0])
PIXEL_MM = 0.03


def test_no_errors_no_shift():
    R = rotation_matrix(*POSE)
    ang, d_ang, d_off = line_shifts(R, CubeCorner(3.0), (0.01, -0.02))
    assert len(ang) == 6
    assert np.all(d_ang == 0.0) and np.all(d_off == 0.0)


def test_shift_is_the_size_of_the_errors_and_linear_in_them():
    # First order: a line turns by ~delta and moves by ~l delta (docs/cube_corners.md §6).
    R = rotation_matrix(*POSE)
    errs = np.array([20.0, -15.0, 10.0])
    _, a1, o1 = line_shifts(R, CubeCorner(3.0, dihedral_errors_arcsec=tuple(errs)))
    _, a2, o2 = line_shifts(R, CubeCorner(3.0, dihedral_errors_arcsec=tuple(2 * errs)))
    delta = 20.0 / ARCSEC_PER_RAD
    assert 0.1 * delta < np.max(np.abs(a1)) < 5.0 * delta
    assert 0.01 * 3.0 * delta < np.max(np.abs(o1)) < 5.0 * 3.0 * delta
    # Doubling the errors doubles the shift up to the second order, whose size relative to the
    # first is ~delta (the normals' first order is within 20 delta_max^2 of the exact,
    # docs/cube_corners.md §6): within 20 delta_max relative (2e-3; measured 3e-4).
    tol = 20.0 * delta
    assert np.max(np.abs(a2 - 2 * a1)) < tol * 2 * np.max(np.abs(a1))
    assert np.max(np.abs(o2 - 2 * o1)) < tol * 2 * np.max(np.abs(o1))


@pytest.mark.parametrize("errs", [(60.0, -45.0, 30.0), (-40.0, -40.0, 40.0)])
def test_correction_removes_the_bias_of_an_exact_image(errs):
    """The exact region (the union of the six face orders' images, exact pixel coverage, no
    noise) measured by the box-pixel edge fit: solved as ideal it is biased (48" and 133");
    with the lines corrected for the known errors at that biased solution, the bias drops
    below 10 % of it (measured 5.5 % and 2.1 %). What is left is the edge fit's weighting of
    an edge split in two pieces (it fits the edge's pixels away from the corners, the
    total-least-squares line of :func:`line_shifts` weighs the whole length) and the slits'
    notches at the outline: up to 11" on single short lines here."""
    R = rotation_matrix(*POSE)
    cube = CubeCorner(3.0, dihedral_errors_arcsec=errs)
    grid = PixelGrid(256, 256, PIXEL_MM, 0.0, 0.0)
    pieces = [im for _, _, im, _ in order_polygons(R, cube)]
    img = sum(coverage(p, 256, 256, PIXEL_MM) for p in pieces)
    for i, p in enumerate(pieces):  # the union: the seams' overlaps counted once
        for q in pieces[i + 1:]:
            both = convex_intersection(p, q)
            if len(both) >= 3:
                img = img - coverage(both, 256, 256, PIXEL_MM)
    assert -1e-9 < img.min() and img.max() < 1.0 + 1e-9  # no triple overlaps left over
    m = measure_polygon(np.rint(4000.0 * img), grid, quantization_step=1.0)
    f = features_of([m])
    ideal = CubeCorner(3.0)
    r = invert_lines(f, ideal, None, scale_mm=PIXEL_MM, misfit_check=False)
    biased = float(geodesic_error(R, r.R[0]) * ARCSEC_PER_RAD)
    ang, off = corrected_lines(f.angle[0], f.offset[0], r.R[0], cube, r.t_xy[0])
    rc = invert_lines(LineFeatures.from_arrays(ang[None], off[None], f.cov, f.valid), ideal,
                      None, scale_mm=PIXEL_MM, misfit_check=False)
    corrected = float(geodesic_error(R, rc.R[0]) * ARCSEC_PER_RAD)
    assert biased > 20.0  # the premise: the errors bias the ideal solve (~1-3" per arcsec)
    assert corrected < 0.1 * biased


@pytest.mark.slow
def test_a_rendered_corner_with_known_errors_solves_unbiased(tmp_path):
    # A render with dihedral errors (20, -15, 10) arcsec through the default optics, solved by
    # the CLI with the label's corner (its errors known): the lines are corrected for them
    # before the last inversion, so the answer is within 3 of the ideal corner's free-apex
    # bound (a 3-dof error exceeds 3 sigma with probability 3 %) and carries no misfit note.
    # Solved as the ideal corner (errors unknown), the same image is 5.9 bounds off and
    # flagged (benchmarks/study_dihedral_detection.py: up to 8.5 bounds unflagged).
    import json
    import subprocess
    import sys

    from cornersim.bounds import lit_level, noise_terms
    from cornersim.sensor import SensorParams
    from solver.crb import fisher_bound
    from solver.crb_optics import optics_image_jacobian
    from solver.image_io import read_exr, read_image
    from solver.optics import OpticalSystem
    from solver.sidecar import label_values
    from solver.solve import SolveOptions, solve_array

    exr = tmp_path / "d.exr"
    subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", "110", "--theta", "18",
                    "--gamma", "25", "--l", "3", "--pixel-size", str(PIXEL_MM), "--width", "256",
                    "--height", "256", "--dihedral-errors", "20,-15,10", "--sensor", "default",
                    "--out", str(exr)], check=True, capture_output=True, timeout=300)
    png = exr.with_suffix(".png")
    out = subprocess.run([sys.executable, "-m", "solver", "solve", str(png)],
                         capture_output=True, text=True, timeout=300)
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    assert rec["status"] == "ok" and not rec["note"], rec
    label = json.loads(exr.with_suffix(".json").read_text())
    R = np.asarray(label["R"], float)
    system = OpticalSystem(**label_values(label)["optics"])
    grid = PixelGrid(256, 256, PIXEL_MM, *label["image_center_mm"])
    jac = optics_image_jacobian(R, grid, CubeCorner(3.0), system, translation=True)
    bright = lit_level(read_exr(exr)) * float(label["sensor"]["electrons_at_unit_irradiance"])
    bound = fisher_bound(jac, bright, **noise_terms(SensorParams(**label["sensor"]["parameters"])),
                         free_translation=True).geodesic_rms
    err = geodesic_error(R, np.array(rec["rotation"]))
    print(f"known dihedral errors: {err / bound:.2f} x the bound")
    assert err < 3.0 * bound
    # The same image solved as the ideal corner: biased and flagged.
    img = read_image(str(png))
    ideal = SolveOptions(PIXEL_MM, *label["image_center_mm"], CubeCorner(3.0), optics=system)
    rec0 = solve_array(img.pixels, ideal, quantization_step=img.quantization_step)
    assert geodesic_error(R, np.array(rec0["rotation"])) > 3.0 * bound
    assert "do not fit within their noise" in rec0["note"]
