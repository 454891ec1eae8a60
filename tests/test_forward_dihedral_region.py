"""How far the forward model's returned region is off with dihedral-angle errors.

:func:`solver.forward_cut.returned_region` unfolds the path through ideal (mutually
orthogonal) back faces: with dihedral errors ``delta`` the real faces, their traces on the
entrance face and the exit points move by ~``l delta``, and the model does not follow them
(docs/cube_corners.md, "Dihedral errors and the region"). This pins the size of that error
against the independent ray trace :func:`solver.raytrace_cube.trace_cube`: the traced
boundary (bisected in entry space, then taken to its exit point, where the image is formed)
lies within 1.5-4 ``l delta_max`` of the model's boundary, linear in the errors from 10 to
600 arcsec. A model that followed the perturbed faces would fail the lower limit (and
should then replace this test by an exact one).
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import ARCSEC, CubeCorner
from solver.forward_cut import returned_region
from solver.raytrace_cube import trace_cube

#: Measured (docs/cube_corners.md): 2.04-3.32 l delta_max over three poses and five error
#: sets; the limits leave room for other poses without admitting zero or a 2x larger error.
RATIO_LO, RATIO_HI = 1.5, 4.0


def _traced_boundary(R, cube, region, n=240, delta=0.3):
    """Exit points of the traced boundary along rays from the centroid through the point
    reflections of ``n`` model boundary points (entry space; the region is star-shaped)."""
    c = region.centroid
    b = region.boundary[np.linspace(0, len(region.boundary) - 1, n).astype(int)]
    u = c - b
    reach = np.linalg.norm(u, axis=1)
    u /= reach[:, None]
    lo, hi = reach - delta, reach + delta

    def lit(s):
        return trace_cube(R, cube, c + s[:, None] * u).returned

    assert lit(lo).all() and not lit(hi).any()  # the bracket holds the boundary
    for _ in range(50):  # 0.6 mm / 2^50: 5e-16 mm
        mid = 0.5 * (lo + hi)
        ok = lit(mid)
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    tr = trace_cube(R, cube, c + lo[:, None] * u)
    assert tr.returned.all()
    return tr.exit_point[:, :2]


def _distance_to_polygon(pts, poly):
    """Unsigned distance of points (n, 2) to a closed polygon's boundary (k, 2)."""
    d = np.full(len(pts), np.inf)
    for p0, p1 in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        v = p1 - p0
        t = np.clip(((pts - p0) @ v) / (v @ v), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(pts - (p0 + t[:, None] * v), axis=1))
    return d


@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (75.0, 5.0, -30.0)])
def test_region_error_is_a_few_l_delta(pose):
    R = rotation_matrix(*np.deg2rad(pose))
    l = 12.1  # noqa: E741 - the conventions' name
    exact = CubeCorner(l)
    ratios = []
    for errs in [(10.0, 0.0, 0.0), (60.0, -40.0, 20.0), (600.0, -300.0, 450.0)]:
        cube = CubeCorner(l, dihedral_errors_arcsec=errs)
        region = returned_region(R, cube)
        # The model ignores the errors: the same region as the ideal corner's.
        np.testing.assert_allclose(region.boundary, returned_region(R, exact).boundary,
                                   atol=1e-12)
        err = float(np.max(_distance_to_polygon(_traced_boundary(R, cube, region),
                                                region.boundary)))
        ratios.append(err / (l * max(map(abs, errs)) * ARCSEC))
    assert all(RATIO_LO < r < RATIO_HI for r in ratios), ratios
    # Zero errors: the traced boundary is the model's (to the bisection and rounding).
    region = returned_region(R, exact)
    assert np.max(_distance_to_polygon(_traced_boundary(R, exact, region),
                                       region.boundary)) < 1e-9
