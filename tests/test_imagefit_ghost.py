"""The first ghost return (solver.imagefit.ghost) against a ray trace and the renderer."""

import numpy as np
import pytest

from cornersim.render import coatings
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner, edge_directions
from solver.forward import returned_polygon
from solver.imagefit.ghost import first_ghost, fresnel_unpolarised
from solver.imagefit.lines import ghost_part, lines_of_polygon
from solver.imagefit.polygon_ft import polygon_ft, polygon_ft_grad, polygon_ft_lattice
from solver.raytrace import _refract

POSES = [(10.0, 20.0, 0.0), (250.0, 8.0, 40.0), (40.0, 30.0, 10.0)]


def _ghost_trace(R, cube, xy):
    """Trace rays through the glass with two internal reflections at the entrance face.

    A plain tetrahedron trace (nearest face ahead, mirror at the back faces) in which the
    first two arrivals at the entrance face are reflected instead of refracted out; independent
    of the point-reflection argument. Returns the exit xy (NaN where the ray did not make
    three full corner reflections or did not leave along +z).
    """
    e = edge_directions() @ R.T
    tri = cube.l * np.sqrt(3.0) * e
    N = R[:, 2]
    n_rays = len(xy)
    origin = np.column_stack([xy, np.full(n_rays, 4.0 * cube.l)])
    d = np.tile([0.0, 0.0, -1.0], (n_rays, 1))
    s = ((tri[0] - origin) @ N) / (d @ N)
    p = origin + s[:, None] * d
    a, b, c = tri
    nt = np.cross(b - a, c - a)
    ok = np.ones(n_rays, bool)
    for q0, q1 in ((a, b), (b, c), (c, a)):
        ok &= np.sum(np.cross(q1 - q0, p - q0) * nt, -1) >= 0
    d, _ = _refract(d, N, 1.0 / cube.n)
    normals = np.vstack([-e, N[None, :]])
    offsets = np.concatenate([np.zeros(3), [N @ tri[0]]])
    trips = np.zeros(n_rays, int)  # arrivals at the entrance face so far
    backs = np.zeros(n_rays, int)  # back faces since the last arrival
    alive = ok.copy()
    exit_xy = np.full((n_rays, 2), np.nan)
    rows = np.arange(n_rays)
    for _ in range(16):
        rate = d @ normals.T
        dist = (offsets[None, :] - p @ normals.T) / np.where(rate > 0, rate, 1.0)
        dist = np.where(rate > 0, np.maximum(dist, 0.0), np.inf)
        face = np.argmin(dist, 1)
        p = np.where(alive[:, None], p + dist[rows, face][:, None] * d, p)
        at_face = alive & (face == 3)
        alive &= ~(at_face & (backs != 3))  # not a full corner reflection: no ghost
        at_face &= alive
        trips += at_face
        done = at_face & (trips == 3)
        out, _ = _refract(d, -N, cube.n)
        along_z = np.all(np.isfinite(out), 1) & (np.nan_to_num(out[:, 2]) > 1.0 - 1e-12)
        exit_xy[done & along_z] = p[done & along_z, :2]
        alive &= ~done
        backs = np.where(at_face, 0, backs + (alive & (face < 3)))
        nrm = normals[face]
        d = np.where(alive[:, None], d - 2.0 * np.sum(d * nrm, -1)[:, None] * nrm, d)
    return exit_xy


@pytest.mark.parametrize("pose", POSES)
def test_ghost_shift_matches_a_ray_trace(pose):
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad(pose))
    poly = returned_polygon(R, cube)
    gh = first_ghost(R, cube)
    ang, off = lines_of_polygon(poly.vertices)
    part = ghost_part(ang, off, gh.shift)
    assert part is not None
    gv = part[0]
    # Entry points whose ghost exit lies well inside / outside the predicted region.
    rng = np.random.default_rng(20261220)
    B2 = 2.0 * poly.vertices.mean(0)  # H is symmetric about B: its vertex mean is B
    q = np.concatenate([gv.mean(0) + rng.uniform(-0.5, 0.5, (4000, 2)) * np.ptp(gv, 0),
                        gv + 1e-3 * (gv - gv.mean(0))])
    entry = B2 + gh.shift - q  # Q = 2B - P + s
    exit_xy = _ghost_trace(R, cube, entry)
    ga, go = lines_of_polygon(gv)
    depth = np.max(q @ np.stack([np.cos(ga), np.sin(ga)]) - go, 1)
    came = np.all(np.isfinite(exit_xy), 1)
    # Inside by more than 1e-6 mm: must come back as a ghost, exactly where predicted (the
    # trace's round-off on a 12 mm part is ~1e-14 mm; 1e-9 mm leaves room for its sums).
    inside = depth < -1e-6
    assert inside.sum() > 1000
    assert came[inside].all()
    np.testing.assert_allclose(exit_xy[inside], q[inside], rtol=0, atol=1e-9)
    # Outside by more than 1e-6 mm: no ghost (the region is exactly H ∩ (H + s)).
    assert (depth > 1e-6).sum() > 100
    assert not came[depth > 1e-6].any()


@pytest.mark.parametrize("pose", POSES)
def test_ghost_level_is_the_fresnel_product(pose):
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad(pose))
    gh = first_ghost(R, cube)
    # The renderer's Fresnel law (an independent copy) at the internal face angle.
    d_body = R.T @ np.array([0.0, 0.0, -1.0])
    cos_out = abs(d_body[2])
    cos_in = np.sqrt(1.0 - (1.0 - cos_out**2) / cube.n**2)
    r_face = float(coatings.fresnel_dielectric(np.array(cos_in), 1.0 / cube.n))
    r_back = fresnel_unpolarised(np.array([0.6, 0.8, 0.9]), 1.0 / cube.n)
    r_ref = coatings.fresnel_dielectric(np.array([0.6, 0.8, 0.9]), 1.0 / cube.n)
    np.testing.assert_allclose(r_back, r_ref, rtol=1e-14)
    if pose[1] <= 10.0:  # every back face totally reflecting: g = R^2 exactly
        assert gh.level == pytest.approx(r_face**2, rel=1e-12)
    # Normal incidence: ((n - 1) / (n + 1))^2 squared = 0.171 % for n = 1.51.
    g0 = first_ghost(np.eye(3), cube).level
    assert g0 == pytest.approx(((cube.n - 1) / (cube.n + 1)) ** 4, rel=1e-12)


def test_lattice_transform_agrees_with_the_direct_one():
    v = np.array([[0.3, -1.0], [2.1, -0.6], [2.6, 0.9], [0.2, 1.7], [-1.9, 0.8], [-1.5, -0.9]])
    KX, KY = np.meshgrid(np.arange(-90, 91), np.arange(-80, 81))
    kx, ky = KX.ravel(), KY.ravel()
    Lx, Ly = 9.3, 8.1
    F0, d0 = polygon_ft_grad(v, kx / Lx, ky / Ly)
    F1, d1 = polygon_ft_lattice(v, kx, ky, Lx, Ly)
    # Both are double-precision sums of O(area) terms: agreement to ~1e-13 of the area.
    area = abs(polygon_ft(v, 0.0, 0.0))
    np.testing.assert_allclose(F1, F0, rtol=0, atol=1e-12 * area)
    np.testing.assert_allclose(d1, d0, rtol=0, atol=1e-12 * np.max(np.abs(d0)))


def test_ghost_part_derivatives_by_finite_differences():
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad(POSES[0]))
    ang, off = lines_of_polygon(returned_polygon(R, cube).vertices)
    s = first_ghost(R, cube).shift
    v, dv = ghost_part(ang, off, s)
    h = 1e-7
    for j in range(2 * len(ang)):
        a2, o2 = ang.copy(), off.copy()
        (a2 if j % 2 == 0 else o2)[j // 2] += h
        v2, _ = ghost_part(a2, o2, s)
        # Central-free forward difference: O(h * curvature) ~ 1e-6 of the mm-scale vertices.
        np.testing.assert_allclose((v2 - v) / h, dv[:, :, j], rtol=0, atol=1e-5)


def _image_with_ghost(vertices, ghost_vertices, weight, grid, coherent, n=2048, fine=4):
    """Independent route (tests/_imagefit_images.py) for a polygon plus its ghost.

    Incoherent: coverage ``1_H + g 1_G`` through the OTF. Coherent: the field
    ``1_H + c 1_G`` (complex ``c``: the ghost interferes) through the ATF, ``|E|^2``.
    """
    import scipy.fft as sfft

    from solver.raster import coverage
    from tests._imagefit_images import atf_circular, otf_circular

    W, H, p = grid.width, grid.height, grid.pixel_mm
    pf = p / fine
    ctr = (grid.center_x, grid.center_y)
    obj = np.zeros((n, n), complex)
    obj[:H * fine, :W * fine] = (coverage(vertices, W * fine, H * fine, pf, ctr)
                                 + weight * coverage(ghost_vertices, W * fine, H * fine, pf, ctr))
    fx = sfft.fftfreq(n, pf)[None, :]
    fy = sfft.fftfreq(n, pf)[:, None]
    box = np.sinc(fx * pf) * np.sinc(fy * pf)
    if coherent:
        field = sfft.ifft2(sfft.fft2(obj) * atf_circular(fx, fy, NA) / box)
        img = np.real(sfft.ifft2(sfft.fft2(np.abs(field) ** 2) * box))
    else:
        img = np.real(sfft.ifft2(sfft.fft2(obj) * otf_circular(fx, fy, NA)))
    img = img[:H * fine, :W * fine]
    return img.reshape(H, fine, W, fine).mean(axis=(1, 3))


NA = 0.0087
A_LEVEL, B_LEVEL = 1000.0, 100.0


@pytest.fixture(scope="module")
def small_part():
    """A 2 mm cube at (10, 20, 0) deg on 0.02 mm pixels: the ghost covers ~1/3 of the hexagon."""
    from solver.pixel_grid import PixelGrid

    cube = CubeCorner(l=2.0)
    R = rotation_matrix(*np.deg2rad(POSES[0]))
    v = returned_polygon(R, cube).vertices
    gh = first_ghost(R, cube)
    ang, off = lines_of_polygon(v)
    gv = ghost_part(ang, off, gh.shift)[0]
    c = v.mean(0)
    grid = PixelGrid(200, 176, 0.02, float(c[0]), float(c[1]))
    return v, gv, gh, grid


def _line_error_px(m, v):
    from tests.test_imagefit_fit import line_error_px

    return float(np.max(line_error_px(m, v)))


@pytest.mark.slow
@pytest.mark.parametrize("coherent", [False, True])
def test_fit_with_the_ghost_removes_its_bias(small_part, coherent):
    from solver.imagefit.fit import measure_polygon_optics
    from tests._imagefit_images import transfer

    v, gv, gh, grid = small_part
    # Coherent: the ghost interferes with a phase the pose does not give precisely.
    c_true = np.sqrt(gh.level) * np.exp(2.0j) if coherent else gh.level
    img = B_LEVEL + A_LEVEL * _image_with_ghost(v, gv, c_true, grid, coherent)
    tf, fc = transfer(NA, coherent)
    kw = dict(coherent=coherent, pad_px=128)
    with_ghost = measure_polygon_optics(img, grid, tf, fc, ghost_shift=gh.shift,
                                        ghost_level=gh.level, **kw)
    without = measure_polygon_optics(img, grid, tf, fc, **kw)
    err, err0 = _line_error_px(with_ghost, v), _line_error_px(without, v)
    # Floors: the two routes' wrap-around (periods 9.1 and 10.2 mm here; docs/imagefit.md):
    # incoherent ~1e-4 px (measured 9.5e-5), coherent ~3e-3 px (its amplitude tails fall off
    # as 1 / x; measured 4.2e-4).
    assert err < (3e-3 if coherent else 2e-4), err
    # Without the ghost the lines are biased far beyond that (measured 2.0e-3 and 1.8e-2 px).
    assert err0 > 5.0 * err, (err0, err)
    if coherent:
        # The ghost's amplitude is recovered: u = Re c, v = (Im c)^2 for the in-focus (real)
        # fields; the ghost covers ~1/3 of the hexagon, so both are well determined.
        u, v = with_ghost.ghost
        assert abs(u - c_true.real) < 0.02 * abs(c_true), (u, c_true)
        # v's image is |E_G|^2 ~ 1 over the ghost: its floor is the coherent wrap-around,
        # ~1e-3 of the level (measured error 3.7e-4 against (Im c)^2 = 1.4e-3).
        assert abs(v - c_true.imag**2) < 1e-3, (v, c_true)
    else:
        assert with_ghost.ghost == pytest.approx(gh.level)
