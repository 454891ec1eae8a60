"""The generalised forward model (every cut, hollow, apex offset, wedge, mount, chamfers)
against the independent ray trace of solver.raytrace_cube."""

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.errors import ApertureError, SolverError
from solver.forward import returned_polygon, returned_polygon_batch
from solver.forward_cut import face_constraints, radial_limits, returned_region
from solver.forward_geometry import entrance_geometry
from solver.forward_lines import dark_lines, returned_mask
from solver.raytrace_cube import trace_cube

#: Model against traced light path, mm (positions) and rad (directions). Both are float64
#: computations on ~10 mm lengths (rounding ~1e-14 mm); the bisection resolves the traced
#: boundary to ~1e-15 mm, so 1e-9 leaves room only for a wrong model.
TOL_MM = 1e-9
TOL_RAD = 1e-9

T_APEX = np.array([0.2, -0.1, 0.5])  # apex position: its z must not matter

CUBES = {
    "triangle": CubeCorner(),
    "round": CubeCorner(cut="round"),
    "round_small_hollow": CubeCorner(cut="round", diameter_mm=12.0, hollow=True),
    "hex": CubeCorner(cut="hex"),
    "round_offset": CubeCorner(cut="round", apex_offset_mm=(1.0, 0.5)),
    "hex_offset": CubeCorner(cut="hex", diameter_mm=14.0, apex_offset_mm=(-1.0, 0.7)),
    "triangle_wedge_border": CubeCorner(wedge_arcsec=1800, wedge_azimuth_deg=70,
                                        entrance_chamfer_mm=0.3, n=1.6),
    "hex_wedge_mount": CubeCorner(cut="hex", wedge_arcsec=600, wedge_azimuth_deg=40,
                                  mount_diameter_mm=15.0, mount_center_mm=(0.5, 0.2),
                                  mount_height_mm=4.0),
    "round_everything": CubeCorner(cut="round", wedge_arcsec=3000, apex_offset_mm=(0.3, -0.8),
                                   entrance_chamfer_mm=0.3, mount_diameter_mm=13.0,
                                   mount_height_mm=2.0),
}


def random_poses(seed, count, theta_max_deg):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    return np.stack([rng.uniform(0, 360, count), theta_max_deg * np.sqrt(rng.uniform(0, 1, count)),
                     rng.uniform(-60, 60, count)], -1)


POSES = [tuple(p) for p in random_poses(11, 6, 45.0)] + [(0.0, 0.0, 0.0), (40.0, 35.0, 0.0)]
#: The default run checks three random poses and the two fixed ones; the rest run as slow.
POSE_PARAMS = [pytest.param(p, marks=() if i in (0, 1, 2, 6, 7) else pytest.mark.slow,
                            id="phi{:.0f}_th{:.0f}_g{:.0f}".format(*p))
               for i, p in enumerate(POSES)]


def _returned(R, cube, pts):
    return trace_cube(R, cube, pts, T_APEX).returned


def _bisect(R, cube, points, directions, delta):
    """Traced lit-to-dark transition along points + s directions, s in [-delta, delta]."""
    lo = np.full(len(points), -delta)
    hi = np.full(len(points), delta)
    assert np.all(_returned(R, cube, points + lo[:, None] * directions)), "bracket start dark"
    assert not np.any(_returned(R, cube, points + hi[:, None] * directions)), "bracket end lit"
    for _ in range(48):  # delta <= 0.05 mm: 0.05 / 2^48 ~ 2e-16 mm, below rounding
        mid = 0.5 * (lo + hi)
        lit = _returned(R, cube, points + mid[:, None] * directions)
        lo, hi = np.where(lit, mid, lo), np.where(lit, hi, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("pose", POSE_PARAMS)
@pytest.mark.parametrize("name", list(CUBES))
def test_boundary_matches_ray_trace(name, pose):
    cube = CUBES[name]
    R = rotation_matrix(*np.deg2rad(pose))
    try:
        region = returned_region(R, cube, T_APEX[:2])
    except ApertureError:
        pts = np.random.default_rng(1).uniform(-20, 20, (20000, 2))
        assert not _returned(R, cube, pts).any()
        return
    # The corners and every 16th point of the polyline: bisect the traced boundary along the
    # ray from the centre of symmetry (the region is star-shaped about it).
    pts = np.concatenate([region.corners, region.boundary[::16]])
    rays = pts - region.centroid
    reach = np.linalg.norm(rays, axis=1)
    offsets = _bisect(R, cube, pts, rays / reach[:, None], delta=min(0.05, 0.05 * reach.min()))
    np.testing.assert_allclose(offsets, 0.0, atol=TOL_MM)
    # Between its points the polyline stays within its stated tolerance of the traced boundary
    # (0 for a polygon: then a corner missed would put an edge's midpoint off the boundary).
    b = region.boundary
    mids = 0.5 * (b + np.roll(b, -1, axis=0))
    chords = np.roll(b, -1, axis=0) - b
    pick = slice(None) if region.straight else slice(None, None, 16)
    mids, chords = mids[pick], chords[pick]
    rays = mids - region.centroid
    reach = np.linalg.norm(rays, axis=1)
    offsets = _bisect(R, cube, mids, rays / reach[:, None], delta=min(0.05, 0.05 * reach.min()))
    # The radial offset, projected on the chord's normal: the distance from the chord.
    normal = np.stack([chords[:, 1], -chords[:, 0]], -1) / np.linalg.norm(chords, axis=1)[:, None]
    distance = np.abs(offsets * np.sum(normal * rays / reach[:, None], axis=1))
    assert np.all(distance <= region.tolerance_mm + TOL_MM)
    # The exact model says the same as the trace at random points.
    w = np.random.default_rng(2).uniform(-16, 16, (5000, 2)) + region.centroid
    np.testing.assert_array_equal(returned_mask(R, cube, w, T_APEX[:2]), _returned(R, cube, w))


@pytest.mark.parametrize("name", ["round", "hex", "round_offset", "triangle_wedge_border",
                                  "round_everything", "round_small_hollow"])
def test_returned_rays_are_inverted_through_the_centroid(name):
    cube = CUBES[name]
    tested = 0
    for pose in POSES[:5] + [POSES[-2]]:
        R = rotation_matrix(*np.deg2rad(pose))
        try:
            region = returned_region(R, cube, T_APEX[:2])
        except ApertureError:
            continue
        tested += 1
        pts = np.random.default_rng(7).uniform(-14, 14, (8000, 2)) + region.centroid
        result = trace_cube(R, cube, pts, T_APEX)
        ret = result.returned
        assert ret.sum() > 20
        # Ideal faces: retroreflection exact (a wedge refracts the way out as the way in).
        up = np.broadcast_to([0.0, 0.0, 1.0], result.exit_direction[ret].shape)
        np.testing.assert_allclose(result.exit_direction[ret], up, atol=TOL_RAD)
        np.testing.assert_allclose(result.exit_point[ret, :2], 2 * region.centroid - pts[ret],
                                   atol=TOL_MM)
    assert tested >= 3


def test_walls_bind_only_when_the_axis_misses_the_apex():
    # With the cut's axis through the apex the walls never bind (docs: the real path's
    # distance from the axis is at most the unfolded line's); with an offset they do.
    for name, expect in (("round", False), ("hex", False), ("round_offset", True),
                         ("hex_offset", True)):
        cube = CUBES[name]
        bound = False
        for pose in random_poses(3, 12, 30.0):
            R = rotation_matrix(*np.deg2rad(pose))
            geo = entrance_geometry(R, cube)
            con = face_constraints(geo, cube)
            ang = np.linspace(0, 2 * np.pi, 720, endpoint=False)
            lim = radial_limits(geo, cube, con, np.stack([np.cos(ang), np.sin(ang)], -1))
            n_face = 2 * len(con.o) + 2 * len(con.rho)
            if con.walls:
                bound |= bool(np.any(lim[:, n_face:].min(1) < lim[:, :n_face].min(1) - 1e-6))
        assert bound == expect, name


@pytest.mark.parametrize("pose", POSE_PARAMS)
@pytest.mark.parametrize("cube", [CubeCorner(chamfer_mm=0.4),
                                  CubeCorner(cut="round", hollow=True, chamfer_mm=0.25),
                                  CubeCorner(cut="hex", chamfer_mm=0.3, wedge_arcsec=2000,
                                             apex_offset_mm=(0.4, 0.2), diameter_mm=15.0)],
                         ids=["triangle", "round_hollow", "hex_wedge_offset"])
def test_dark_lines_match_ray_trace(cube, pose):
    R = rotation_matrix(*np.deg2rad(pose))
    try:
        region = returned_region(R, cube, T_APEX[:2])
    except ApertureError:
        pts = np.random.default_rng(1).uniform(-20, 20, (20000, 2))
        assert not _returned(R, cube, pts).any()
        return
    lines = dark_lines(R, cube, T_APEX[:2])
    assert len(lines) == 3
    for line in lines:
        # Every band's centre line passes through the centroid (the image of B).
        assert line.normal @ region.centroid == pytest.approx(line.offset, abs=1e-12)
        along = np.array([-line.normal[1], line.normal[0]])
        # Points on the centre line, 10 % to 60 % of the way to the boundary on both sides.
        reach = np.max(np.abs((region.boundary - region.centroid) @ along))
        s = np.array([-0.6, -0.35, -0.1, 0.1, 0.35, 0.6]) * reach
        centre = region.centroid + s[:, None] * along
        inside = returned_region_contains(region, centre, margin=3 * line.half_width + 0.05)
        centre = centre[inside]
        if len(centre) < 2:  # a sliver of a region (hollow corner near its cut-off tilt)
            assert region.area < 2.0
            continue
        assert not _returned(R, cube, centre).any()  # the centre line is dark
        for sign in (1.0, -1.0):
            nrm = np.broadcast_to(sign * line.normal, centre.shape)
            edge = centre + nrm * line.half_width  # the band's edge, by the model
            other = [ln for ln in lines if ln.edge != line.edge]
            clear = np.all([np.abs(edge @ o.normal - o.offset) > o.half_width + 0.05
                            for o in other], axis=0)
            if not clear.any():
                continue
            # Lit outside the edge, dark inside: bisect the traced transition.
            found = _bisect(R, cube, edge[clear], -nrm[clear],
                            delta=min(0.02, 0.5 * line.half_width))
            np.testing.assert_allclose(found, 0.0, atol=TOL_MM)


def returned_region_contains(region, pts, margin):
    """Points at least ``margin`` inside the region's boundary (distance to the polyline)."""
    b = region.boundary
    a, c = b, np.roll(b, -1, axis=0)
    ab = c - a
    t = np.clip(np.einsum("nki,ki->nk", pts[:, None] - a, ab) / np.sum(ab * ab, 1), 0, 1)
    dist = np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=2).min(1)
    return dist > margin


def test_triangle_default_equals_the_seed_polygon():
    for pose in random_poses(9, 15, 55.0):
        R = rotation_matrix(*np.deg2rad(pose))
        try:
            poly = returned_polygon(R)
        except ApertureError:
            with pytest.raises(ApertureError):
                returned_region(R)
            continue
        region = returned_region(R)
        assert region.straight and region.tolerance_mm == 0.0
        assert len(region.corners) == poly.n_edges
        # Same polygon, reached two independent ways (slab formulas vs radial bisection).
        d = np.linalg.norm(poly.vertices[:, None] - region.corners[None], axis=2).min(1)
        np.testing.assert_allclose(d, 0.0, atol=1e-11)
        assert region.area == pytest.approx(poly.area, rel=1e-12)


def test_normal_incidence_shapes():
    R = np.eye(3)
    # The largest hexagonal cut is the triangle's returned hexagon, area sqrt(3) l^2.
    hexagon = returned_region(R, CubeCorner(cut="hex"))
    assert len(hexagon.corners) == 6
    assert hexagon.area == pytest.approx(np.sqrt(3) * 12.1**2, rel=1e-12)
    seed = returned_polygon(R).vertices
    np.testing.assert_allclose(np.sort(hexagon.corners, 0), np.sort(seed, 0), atol=1e-12)
    # The round cut returns its whole disc at normal incidence, the chords within tolerance.
    disc = returned_region(R, CubeCorner(cut="round", diameter_mm=10.0))
    assert not disc.straight and len(disc.corners) == 0
    assert 0 < disc.tolerance_mm < 1e-4
    np.testing.assert_allclose(np.linalg.norm(disc.boundary, axis=1), 5.0, rtol=1e-14)
    # The inscribed polyline's area is below the disc's, by at most perimeter * tolerance.
    disc_area = np.pi * 25
    assert 0 < disc_area - disc.area < 2 * np.pi * 5 * disc.tolerance_mm
    # Its tolerance bounds the sagitta of its chords, r (1 - cos(pi / N)), by at most 2 %.
    sagitta = 5 * (1 - np.cos(np.pi / 2048))
    assert sagitta <= disc.tolerance_mm <= 1.02 * sagitta * (1 + 1e-9)


@pytest.mark.parametrize("cube", [CubeCorner(cut="hex"), CubeCorner(cut="hex", diameter_mm=12.0),
                                  CubeCorner(hollow=True, entrance_chamfer_mm=0.3),
                                  CubeCorner(cut="hex", hollow=True, diameter_mm=14.0,
                                             entrance_chamfer_mm=0.2)],
                         ids=["hex", "hex12", "hollow_border", "hex_hollow_border"])
def test_batch_of_slab_corners_equals_the_region(cube):
    poses = random_poses(21, 60, 40.0)
    R = rotation_matrix(*np.deg2rad(poses).T)
    batch = returned_polygon_batch(R, cube.l, cube.n, T_APEX[:2], cube=cube)
    checked = 0
    for i in range(0, 60, 4):
        try:
            region = returned_region(R[i], cube, T_APEX[:2])
        except ApertureError:
            assert not batch.valid[i]
            continue
        checked += 1
        v = batch.vertices[i][batch.active[i]]
        assert len(v) == len(region.corners)
        d = np.linalg.norm(v[:, None] - region.corners[None], axis=2).min(1)
        np.testing.assert_allclose(d, 0.0, atol=1e-11)
        assert batch.area[i] == pytest.approx(region.area, rel=1e-12)
    assert checked >= 5


def test_batch_refuses_curved_corners():
    with pytest.raises(SolverError, match="returned_region"):
        returned_polygon_batch(np.eye(3), 12.1, 1.51, cube=CubeCorner(cut="round"))
