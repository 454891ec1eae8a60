"""The exact forward model against an independent ray trace and against known answers."""

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.errors import ApertureError
from solver.forward import refracted_direction_body, returned_polygon, returned_polygon_batch
from solver.raytrace import trace

DEG = np.pi / 180.0

#: Agreement demanded between the model and the traced light path, mm. Both are float64
#: computations on ~10 mm lengths (rounding ~1e-14 mm); the bisection below resolves the
#: traced boundary to ~1e-15 mm, so 1e-9 mm leaves room only for a wrong model.
TRACE_TOL_MM = 1e-9


def random_poses(seed: int, count: int, theta_max_deg: float):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    phi = rng.uniform(0, 360, count)
    theta = theta_max_deg * np.sqrt(rng.uniform(0, 1, count))  # denser at large tilt
    gamma = rng.uniform(-60, 60, count)
    return np.stack([phi, theta, gamma], -1)


POSES = [tuple(p) for p in random_poses(2024, 24, 60.0)] + [(40.0, 35.0, 0.0), (10.0, 20.0, 0.0),
                                                            (0.0, 0.0, 0.0), (250.0, 50.0, 33.0)]


def _returned(R, cube, pts):
    return trace(R, cube, pts).returned()


def _boundary_offsets(R, cube, points, directions, delta):
    """Bisect the traced returned/not-returned transition along points + s * directions."""
    lo = np.full(len(points), -delta)
    hi = np.full(len(points), delta)
    assert np.all(_returned(R, cube, points + lo[:, None] * directions)), "bracket start outside"
    assert not np.any(_returned(R, cube, points + hi[:, None] * directions)), "bracket end inside"
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = _returned(R, cube, points + mid[:, None] * directions)
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("pose", POSES, ids=lambda p: "phi{:.0f}_th{:.0f}_g{:.0f}".format(*p))
def test_edges_and_vertices_match_ray_trace(pose):
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad(pose))
    try:
        poly = returned_polygon(R, cube)
    except ApertureError:
        # Then the trace must find no returned light anywhere on the entrance face.
        pts = np.random.default_rng(1).uniform(-20, 20, (20000, 2))
        assert not _returned(R, cube, pts).any()
        return
    normals = np.stack([np.cos(poly.edge_normal_angles), np.sin(poly.edge_normal_angles)], -1)
    # Points at 1/4, 1/2, 3/4 along every edge; bisect the traced boundary along the normal.
    start = np.roll(poly.vertices, 1, axis=0)
    points, dirs = [], []
    for f in (0.25, 0.5, 0.75):
        points.append(start + f * (poly.vertices - start))
        dirs.append(normals)
    points, dirs = np.concatenate(points), np.concatenate(dirs)
    width = np.min(2 * poly.edge_distances)
    offsets = _boundary_offsets(R, cube, points, dirs, delta=min(0.2, 0.2 * width))
    np.testing.assert_allclose(offsets, 0.0, atol=TRACE_TOL_MM)

    # Vertices: bisect along the ray from the centroid through each vertex.
    rays = poly.vertices - poly.centroid
    reach = np.linalg.norm(rays, axis=-1)
    dirs = rays / reach[:, None]
    offsets = _boundary_offsets(R, cube, poly.vertices, dirs, delta=0.1 * reach.min())
    np.testing.assert_allclose(offsets, 0.0, atol=TRACE_TOL_MM)


@pytest.mark.parametrize("pose", POSES[:8] + POSES[-4:-1])
def test_returned_rays_are_inverted_through_the_centroid(pose):
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad(pose))
    poly = returned_polygon(R, cube)
    rng = np.random.default_rng(7)
    pts = rng.uniform(-18, 18, (20000, 2))
    result = trace(R, cube, pts)
    ret = result.returned()
    assert ret.sum() > 100
    # Retroreflection: parallel to +z to rounding, three reflections on three distinct faces.
    up = np.broadcast_to([0.0, 0.0, 1.0], result.exit_direction[ret].shape)
    np.testing.assert_allclose(result.exit_direction[ret], up, atol=1e-12)
    assert np.all(result.n_reflections[ret] == 3)
    assert np.all(np.sort(result.faces[ret, :3], axis=1) == [0, 1, 2])
    # Exit point is the entry point reflected through the centroid (the image of the apex ray).
    np.testing.assert_allclose(result.exit_point[ret, :2], 2 * poly.centroid - pts[ret],
                               atol=TRACE_TOL_MM)
    # Returned exactly where the model says: inside the polygon (away from its boundary).
    normals = np.stack([np.cos(poly.edge_normal_angles), np.sin(poly.edge_normal_angles)], -1)
    signed = np.max((pts - poly.centroid) @ normals.T - poly.edge_distances, axis=1)
    clear = np.abs(signed) > TRACE_TOL_MM
    np.testing.assert_array_equal(ret[clear], signed[clear] < 0)
    # Rays that enter but do not come back leave in other directions.
    other = result.entered & ~ret & np.all(np.isfinite(result.exit_direction), axis=1)
    assert np.all(result.exit_direction[other, 2] < 1 - 1e-6)


def test_worked_example(worked_example):
    # CONVENTIONS.md: centroid to 6 decimals, normals to 4, distances to 6.
    we = worked_example
    poly = returned_polygon(rotation_matrix(*we.angles_rad), CubeCorner(we.l_mm, we.n))
    assert poly.n_edges == 6
    np.testing.assert_allclose(poly.centroid, we.centroid_mm, atol=we.mm_atol)
    angles = np.sort(np.rad2deg(poly.edge_normal_angles))
    np.testing.assert_allclose(angles, we.normal_deg, atol=we.deg_atol)
    order = np.argsort(poly.edge_normal_angles)
    np.testing.assert_allclose(poly.edge_distances[order][:3], we.distances_mm, atol=we.mm_atol)
    # Central symmetry: opposite edges at the same distance.
    np.testing.assert_allclose(poly.edge_distances[order][3:], poly.edge_distances[order][:3],
                               atol=1e-12)


def test_normal_incidence_is_the_regular_hexagon():
    # At theta = 0 the aperture is the triangle overlapped with its inversion: a regular hexagon
    # of apothem d = l / sqrt 2, area sqrt(3) l^2 = 2/3 of the entrance face.
    cube = CubeCorner(l=10.0, n=1.5)
    poly = returned_polygon(rotation_matrix(0.0, 0.0, 0.0), cube)
    assert poly.n_edges == 6
    np.testing.assert_allclose(poly.centroid, 0.0, atol=1e-14)
    np.testing.assert_allclose(poly.edge_distances, 10 / np.sqrt(2), rtol=1e-14)
    np.testing.assert_allclose(np.rad2deg(poly.edge_normal_angles), 30 + 60 * np.arange(6),
                               atol=1e-12)
    assert poly.area == pytest.approx(np.sqrt(3) * 100, rel=1e-14)
    triangle = 3 * np.sqrt(3) * (10 / np.sqrt(2)) ** 2
    assert poly.area / triangle == pytest.approx(2 / 3, rel=1e-14)


def test_parallelogram_at_large_tilt():
    poly = returned_polygon(rotation_matrix(40 * DEG, 35 * DEG, 0.0))
    assert poly.n_edges == 4
    v = poly.vertices
    np.testing.assert_allclose(v[0] - v[1], v[3] - v[2], atol=1e-12)  # opposite sides parallel


def test_aperture_vanishes_with_clear_error():
    with pytest.raises(ApertureError, match="no returned light"):
        returned_polygon(rotation_matrix(90 * DEG, 62 * DEG, 0.0))


def test_batch_equals_single_and_area_scales_with_cos_theta():
    poses = random_poses(5, 200, 45.0)
    R = rotation_matrix(*np.deg2rad(poses).T)
    batch = returned_polygon_batch(R, 12.1, 1.51)
    for i in range(0, 200, 37):
        single = returned_polygon(R[i])
        np.testing.assert_allclose(single.centroid, batch.centroid[i], atol=1e-14)
        np.testing.assert_allclose(single.vertices,
                                   batch.vertices[i][batch.active[i]], atol=1e-13)
    # Independent of the vertices: the body-frame hexagon is the entrance triangle (an
    # equilateral triangle of height s = h0 + h1 + h2 = 3 d) less three equilateral corners of
    # heights s - 2 h_k, so its area is (s^2 - sum (s - 2 h_k)^2) / sqrt 3; the image area is
    # that times det M = cos theta.
    h = batch.half_width
    s = np.sum(h, axis=1, keepdims=True)
    body_area = (s[:, 0] ** 2 - np.sum((s - 2 * h) ** 2, axis=1)) / np.sqrt(3)
    hexagon = batch.active.all(axis=1)
    assert hexagon.sum() > 100
    cos_t = np.cos(np.deg2rad(poses[:, 1]))
    np.testing.assert_allclose(batch.area[hexagon], body_area[hexagon] * cos_t[hexagon],
                               rtol=1e-12)
    np.testing.assert_allclose(s, 3 * 12.1 / np.sqrt(2), rtol=1e-14)


def test_apex_position_translates_the_image():
    R = rotation_matrix(*np.deg2rad([123.0, 27.0, -12.0]))
    a = returned_polygon(R)
    b = returned_polygon(R, t_xy=(0.7, -1.3))
    np.testing.assert_allclose(b.vertices - a.vertices, [[0.7, -1.3]] * a.n_edges, atol=1e-13)


def test_refraction_obeys_snell():
    R = rotation_matrix(*np.deg2rad([30.0, 40.0, 10.0]))
    d = refracted_direction_body(R, 1.51)
    # Angle of refraction against the entrance normal: sin(theta) = n sin(theta_n).
    sin_tn = np.hypot(d[0], d[1])
    assert 1.51 * sin_tn == pytest.approx(np.sin(40 * DEG), rel=1e-14)
    assert d[2] < 0 and np.linalg.norm(d) == pytest.approx(1.0, rel=1e-15)


def test_centroid_is_where_the_apex_ray_comes_back():
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad([200.0, 25.0, 40.0]))
    poly = returned_polygon(R, cube)
    result = trace(R, cube, poly.centroid[None, :])
    np.testing.assert_allclose(result.exit_point[0, :2], poly.centroid, atol=TRACE_TOL_MM)
