"""Path classes of the returned light (cornersim.render.paths, render_paths): which leaves make
each class, their constant optical path lengths, and the per-class images.

Judges: an independent float64 ray trace with internal reflections at the entrance face
(tests/_path_trace.py) for the OPL and the ghost's region; the render of one round trip and the
closed-form levels for the class images.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cornersim.render import RenderParams, render, render_paths
from cornersim.render.coatings import fresnel_dielectric
from cornersim.render.paths import (
    class_opl_mm,
    class_phases_rad,
    class_slots,
    ghost_opd_mm,
    ghost_phase_rad,
    path_opl_mm,
)
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import refracted_direction_body, returned_polygon
from solver.raster import coverage
from tests._path_trace import trace_opl
from tests.render_fixtures import primary_level

# (pose deg, l mm, n, apex position mm): tilts from 3 to 25 deg, three glasses, apex off z = 0.
CASES = [((10.0, 8.0, 0.0), 2.0, 1.51, (0.0, 0.0, 0.0)),
         ((200.0, 25.0, -30.0), 12.1, 1.7786, (0.3, -0.2, 5.0)),
         ((47.44, 3.0, 17.03), 5.0, 1.457, (0.0, 0.0, -3.0))]


def test_class_slots_partition_the_chain():
    assert class_slots("primary", 3) == (4,)
    assert class_slots("ghost", 3) == (12,)
    assert class_slots("ghost", 1) == ()
    rest = class_slots("rest", 3)
    # Hits 0-12, and slot 13: the diffuse chamfer strips' leaf (cornersim.render.diffuse).
    assert sorted(rest + (4, 12)) == list(range(14))
    with pytest.raises(ValueError, match="path class"):
        class_slots("glint", 3)


@pytest.mark.parametrize("case", CASES)
def test_opl_is_one_constant_per_class_and_matches_an_independent_trace(case):
    # Every ray that comes back along +z after 1 or 3 trips has the closed-form OPL: the
    # trace adds n times each glass segment and the signed air paths to z = 0 in float64,
    # ~20 roundings of ~1e-14 mm on paths of < 300 mm, so 1e-9 mm is ~1e4 times that and
    # 1e-6 of a wavelength; a wrong trip length or a missing air term is off by >> 1e-3 mm.
    pose, l, n, t = case  # noqa: E741 - the conventions' name
    R = rotation_matrix(*np.deg2rad(pose))
    cube = CubeCorner(l, n)
    rng = np.random.default_rng(np.random.SeedSequence(10))
    xy = rng.uniform(-1.5 * l, 1.5 * l, (20000, 2)) + np.asarray(t[:2])
    opl = {}
    for m in (1, 3):
        got, _, dout, back = trace_opl(R, cube, xy, t, m)
        ok = np.isfinite(got) & (np.abs(dout[:, 2] - 1.0) < 1e-12)
        assert ok.sum() > 50
        assert np.all(back[ok] == 3 * m)  # three back faces per trip
        np.testing.assert_allclose(got[ok], path_opl_mm(R, l, n, t[2], m), rtol=0, atol=1e-9)
        opl[m] = path_opl_mm(R, l, n, t[2], m)
    assert opl[3] - opl[1] == pytest.approx(ghost_opd_mm(R, l, n), abs=1e-9)
    # 4 n l cos(theta_t): two extra passes of the 2 l thick unfolded slab.
    d = refracted_direction_body(R, n)
    assert ghost_opd_mm(R, l, n) == pytest.approx(4.0 * n * l * -d[2], abs=1e-12)
    with pytest.raises(ValueError, match="odd"):
        path_opl_mm(R, l, n, t[2], 2)


def test_ghost_phase_is_k_times_the_excess_path():
    p = RenderParams(phi_deg=10.0, theta_deg=8.0, l=2.0)
    lam = 632.8e-6
    opd = ghost_opd_mm(p.rotation(), p.l, p.index())
    phi = ghost_phase_rad(p, lam)
    assert 0.0 <= phi < 2 * np.pi
    opl = class_opl_mm(p)
    assert opl["ghost"] - opl["primary"] == pytest.approx(opd, abs=1e-12)
    ph = class_phases_rad(p, lam)
    assert np.cos(ph["ghost"] - ph["primary"]) == pytest.approx(np.cos(phi), abs=1e-9)
    assert np.cos(phi) == pytest.approx(np.cos(2 * np.pi * opd / lam), abs=1e-9)
    assert np.sin(phi) == pytest.approx(np.sin(2 * np.pi * opd / lam), abs=1e-9)


def _ghost_shift_world(R, l, n):  # noqa: E741
    """s = 2 (B - B'): B = l d / d_z and B' its mirror through the face's foot (body)."""
    d = refracted_direction_body(R, n)
    B = l * d / d[2]
    s_body = 2.0 * (B - np.array([-B[0], -B[1], l]))
    return (R @ s_body)[:2]


def _inside(poly_xy, pts, margin):
    """Points at least ``margin`` inside (margin > 0) or outside (< 0) a ccw convex polygon."""
    v = np.asarray(poly_xy)
    dist = np.full(len(pts), np.inf)
    for k in range(len(v)):
        a, b = v[k - 1], v[k]
        tng = (b - a) / np.linalg.norm(b - a)
        dist = np.minimum(dist, (pts - a) @ np.array([-tng[1], tng[0]]))
    return dist >= margin


@pytest.mark.parametrize("case", CASES)
def test_ghost_leaves_on_the_hexagon_overlap_with_its_shift(case):
    # Exit points of the 3-trip rays lie in H cap (H + s), and the overlap's interior is all
    # reached (a dense beam's exit points come within 2 grid steps of any interior point).
    pose, l, n, t = case  # noqa: E741 - the conventions' name
    R = rotation_matrix(*np.deg2rad(pose))
    cube = CubeCorner(l, n)
    H = returned_polygon(R, cube, np.asarray(t[:2])).vertices
    s = _ghost_shift_world(R, l, n)
    g = np.linspace(-1.5 * l, 1.5 * l, 301)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + np.asarray(t[:2])
    _, q, dout, _ = trace_opl(R, cube, xy, t, 3)
    ok = np.isfinite(q[:, 0]) & (np.abs(dout[:, 2] - 1.0) < 1e-12)
    q = q[ok, :2]
    tol = 1e-9 * l
    assert np.all(_inside(H, q, -tol) & _inside(H + s, q, -tol))
    step = g[1] - g[0]
    probe = xy[_inside(H, xy, 3 * step) & _inside(H + s, xy, 3 * step)]
    if probe.size:
        from scipy.spatial import cKDTree

        near, _ = cKDTree(q).query(probe)
        assert near.max() < 2 * step


@pytest.fixture(scope="module")
def classes():
    p = RenderParams(phi_deg=10.0, theta_deg=8.0, gamma_deg=0.0, l=2.0, pixel_mm=0.04,
                     width=160, height=160)
    imgs, label = render_paths(p)
    total, label0 = render(p)
    return p, imgs, label, total, label0


def test_path_classes_sum_to_the_render(classes):
    p, imgs, label, total, label0 = classes
    assert label == label0
    assert set(imgs) == {"primary", "ghost", "rest"}
    assert all(a.dtype == np.float32 and a.shape == (160, 160) for a in imgs.values())
    # At 8 deg the glint and the even trips are outside the 0.5 deg stop.
    assert not imgs["rest"].any()
    s = imgs["primary"].astype(float) + imgs["ghost"] + imgs["rest"]
    # Each class is refined along its own edges: pixels at polygon vertices keep a sampling
    # error of at most 5e-4 of the level (docs/renderer.md), elsewhere float32 rounding.
    level = primary_level(p)
    assert np.max(np.abs(s - total)) < 5e-4 * level
    assert np.median(np.abs(s - total)) < 1e-7


def test_primary_class_is_the_one_round_trip_render(classes):
    p, imgs, *_ = classes
    one, _ = render(dataclasses.replace(p, round_trips=1))
    assert np.max(np.abs(imgs["primary"] - one)) < 5e-4 * primary_level(p)


def test_ghost_class_has_its_level_on_the_overlap_and_nothing_elsewhere(classes):
    p, imgs, *_ = classes
    R = p.rotation()
    H = returned_polygon(R, CubeCorner(p.l, p.index())).vertices
    s = _ghost_shift_world(R, p.l, p.index())
    both = np.minimum(coverage(H, 160, 160, p.pixel_mm, p.center),
                      coverage(H + s, 160, 160, p.pixel_mm, p.center))
    # T^2 from the outside, R^2 from the two internal reflections (the same reflectance by
    # reciprocity), TIR at every back face of all three trips at 8 deg.
    r = fresnel_dielectric(np.cos(np.deg2rad(p.theta_deg)), p.index())
    level = (1.0 - r) ** 2 * r * r
    ghost = imgs["ghost"]
    full, empty = both > 1.0 - 1e-9, both == 0.0
    assert full.sum() > 1000
    # The footprints sit at float32 exit points (~1e-6 mm off after three trips, 2.5e-5 of a
    # 0.04 mm pixel on each side of a footprint): 1e-4 of the level, pinned at 2e-4.
    np.testing.assert_allclose(ghost[full], level, rtol=2e-4)
    assert not ghost[empty].any()
