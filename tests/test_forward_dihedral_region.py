"""The returned region with dihedral-angle errors against the independent ray trace.

Straight cuts (triangle, hex; no mount) take the exact model of
:mod:`solver.forward_dihedral_region`: each face order's entry set is a convex polygon and its
exit map affine, the region the outer boundary of the six images. Checked here against
:func:`solver.raytrace_cube.trace_cube`, which shares no formula with it: (1) the entry
polygons say which rays return, and by which order, exactly as the trace does; (2) the affine
exit map puts each returned ray where the trace does; (3) the outline covers every image and
bridges only the slits the seams open (dark lines ~``l delta`` wide). Round cuts and mounts
keep the ideal-face model (an ellipse's image is not a polygon): their error, 1.7-2.6
``l delta_max``, is pinned (docs/cube_corners.md, "Dihedral errors and the region").
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import ARCSEC, CubeCorner
from solver.forward_cut import returned_region
from solver.forward_dihedral_region import dihedral_region, order_polygons
from solver.forward_geometry import entrance_geometry
from solver.raytrace_cube import trace_cube

#: Float64 on ~10 mm paths: the exact model and the trace agree to rounding (~1e-14 mm);
#: 1e-9 mm leaves room only for a wrong model.
TOL_MM = 1e-9
POSES = [(10.0, 20.0, 0.0), (200.0, 35.0, 15.0), (75.0, 5.0, -30.0)]
CUBES = {
    "triangle_600": CubeCorner(12.1, dihedral_errors_arcsec=(600.0, -300.0, 450.0)),
    "triangle_10": CubeCorner(12.1, dihedral_errors_arcsec=(10.0, 0.0, 0.0)),
    "hex_border_wedge": CubeCorner(12.1, cut="hex", diameter_mm=14.0, entrance_chamfer_mm=0.3,
                                   wedge_arcsec=300.0, dihedral_errors_arcsec=(60.0, -40.0, 20.0)),
    "hollow": CubeCorner(12.1, hollow=True, dihedral_errors_arcsec=(100.0, 0.0, -50.0)),
}
T_APEX = np.array([0.2, -0.1, 0.5])


def _inside(poly, pts):
    e = np.roll(poly, -1, axis=0) - poly
    cross = (e[None, :, 0] * (pts[:, None, 1] - poly[None, :, 1])
             - e[None, :, 1] * (pts[:, None, 0] - poly[None, :, 0]))
    return np.all(cross > 0, axis=1) | np.all(cross < 0, axis=1)


def _in_polygon(poly, pts):
    """Even-odd test for any simple polygon (the outline need not be convex)."""
    x, y = pts[:, 0:1], pts[:, 1:2]
    a, b = poly, np.roll(poly, -1, axis=0)
    crosses = (a[None, :, 1] > y) != (b[None, :, 1] > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = a[None, :, 0] + (y - a[None, :, 1]) * (b[None, :, 0] - a[None, :, 0]) / (
            b[None, :, 1] - a[None, :, 1])
    return np.sum(crosses & (x < xc), axis=1) % 2 == 1


def _distance_to_polygon(pts, poly):
    """Unsigned distance of points (n, 2) to a closed polygon's boundary (k, 2)."""
    d = np.full(len(pts), np.inf)
    for p0, p1 in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        v = p1 - p0
        t = np.clip(((pts - p0) @ v) / (v @ v), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(pts - (p0 + t[:, None] * v), axis=1))
    return d


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("name", list(CUBES))
def test_exact_region_matches_the_trace(name, pose):
    cube = CUBES[name]
    R = rotation_matrix(*np.deg2rad(pose))
    pieces = order_polygons(R, cube, T_APEX[:2])
    assert len(pieces) == 6
    geo = entrance_geometry(R, cube, T_APEX[:2])
    w = np.random.default_rng(5).uniform(-16.0, 16.0, (20000, 2)) + geo.centroid
    tr = trace_cube(R, cube, w, T_APEX)
    P = geo.to_body(w)
    which = np.full(len(w), -1)
    for k, (order, poly, img, _) in enumerate(pieces):
        inside = _inside(poly, P)
        assert not np.any(inside & (which >= 0))  # the six entry sets do not overlap
        which[inside] = k
        # (2) the affine exit map (fitted exactly through the polygon's vertex pairs)
        A = np.linalg.lstsq(np.c_[poly, np.ones(len(poly))], img, rcond=None)[0]
        got = np.c_[P[inside], np.ones(inside.sum())] @ A
        np.testing.assert_allclose(got, tr.exit_point[inside, :2], atol=TOL_MM)
        np.testing.assert_array_equal(tr.faces[inside, :3], np.broadcast_to(order, (
            inside.sum(), 3)))
    # (1) returned exactly where an order's polygon holds the entry point
    np.testing.assert_array_equal(which >= 0, tr.returned)
    assert tr.returned.sum() > 300
    # (3) the outline holds every image and its corners lie on them; what it adds is the
    # slits' mouths, within 3 l delta_max of an image
    region = returned_region(R, cube, T_APEX[:2])
    assert np.all(_in_polygon(region.boundary, tr.exit_point[tr.returned, :2]))
    imgs = [img for _, _, img, _ in pieces]
    assert np.min([_distance_to_polygon(region.corners, g) for g in imgs], axis=0).max() < 1e-7
    # image points: in the outline but in none of the six images
    in_images = np.any([_inside(g, w) for g in imgs], axis=0)
    assert np.all(_in_polygon(region.boundary, w[in_images]))
    in_outline = _in_polygon(region.boundary, w)
    extra = w[in_outline & ~in_images]
    delta = max(map(abs, cube.dihedral_errors_arcsec)) * ARCSEC
    if len(extra):
        gap = np.min([_distance_to_polygon(extra, g) for g in imgs], axis=0)
        assert gap.max() < 3.0 * cube.l * delta
        # Six half-slits at most, each within 3 l delta of an image and no longer than the
        # region's largest radius: their share of the outline's area, plus 4 sigma of the
        # random points' count.
        r_max = np.max(np.linalg.norm(region.boundary - region.centroid, axis=1))
        expect = in_outline.sum() * 6 * r_max * 3.0 * cube.l * delta / region.area
        assert len(extra) <= expect + 4.0 * np.sqrt(expect) + 3


def test_zero_errors_take_the_ideal_model_and_the_limit_is_continuous():
    # Without errors returned_region is the unfolded model; at 0.01 arcsec the exact one is
    # within a few l delta (1e-6 mm) of it.
    R = rotation_matrix(*np.deg2rad(POSES[0]))
    ideal = returned_region(R, CubeCorner(12.1))
    tiny = dihedral_region(R, CubeCorner(12.1, dihedral_errors_arcsec=(0.01, 0.0, 0.0)))
    assert np.max(_distance_to_polygon(tiny.corners, ideal.corners)) < 1e-5
    assert abs(tiny.area / ideal.area - 1.0) < 1e-6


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


@pytest.mark.parametrize("kw", [dict(cut="round"),
                                dict(mount_diameter_mm=15.0, mount_height_mm=2.0)])
def test_curved_corners_keep_the_ideal_faces_error(kw):
    # Measured 1.66-2.60 l delta_max (three poses, 10-600 arcsec); a model that followed the
    # faces would fail the lower limit and should replace this test by an exact one.
    ratios = []
    for pose in POSES[:2]:
        R = rotation_matrix(*np.deg2rad(pose))
        for errs in [(10.0, 0.0, 0.0), (600.0, -300.0, 450.0)]:
            cube = CubeCorner(12.1, dihedral_errors_arcsec=errs, **kw)
            region = returned_region(R, cube)
            err = _distance_to_polygon(_traced_boundary(R, cube, region),
                                       region.boundary).max()
            ratios.append(err / (cube.l * max(map(abs, errs)) * ARCSEC))
    assert all(1.3 < r < 4.0 for r in ratios), ratios
