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
