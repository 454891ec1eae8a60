"""The multi-trip ray trace (solver.raytrace_trips) and the renderer's light of later trips.

Judges: the one-trip trace (solver.raytrace_cube.trace_cube) for the first trip; energy
conservation of the Fresnel splits; the renderer's unpolarised Fresnel formula
(cornersim.render.coatings) for the reflectance convention; closed forms of the two-trip path
at the acute corner of (100, 35, -20) deg (docs/optics.md, "A bright spot at acute corners");
and (slow) the render of a window on that corner with one and three round trips.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import refracted_direction_body, returned_polygon
from solver.pixel_grid import PixelGrid
from solver.raytrace_cube import trace_cube
from solver.raytrace_trips import (
    ENTRANCE,
    beam_grid,
    path_label,
    reflectance,
    trace_trips,
    trip_image,
)

#: The pose of the bright spot, and the renderer's default acceptance half-angle (deg).
POSE_DEG = (100.0, 35.0, -20.0)
ACCEPT_DEG = 0.5
#: The two-trip path's entry region lies in this 8 x 8 px box (0.02 mm) near the acute corner
#: opposite the spot (a full-beam pass at one ray per 0.02 mm cell found its only three rays
#: at x in [-10.354, -10.334], y in [9.311, 9.331]; at 256^2 rays per cell the region spans
#: x in [-10.374, -10.326], y in [9.288, 9.338]).
ENTRY_BOX = PixelGrid(8, 8, 0.02, -10.35, 9.312)


def _corner_setup():
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    vertices = returned_polygon(R).vertices
    return R, vertices[3], PixelGrid(32, 32, 0.02, *vertices[3])  # the spot's acute corner


@pytest.mark.parametrize("cube", [CubeCorner(), CubeCorner(cut="round", chamfer_mm=0.3,
                                                           mount_diameter_mm=15.0,
                                                           mount_height_mm=1.0)])
def test_first_trip_is_the_one_trip_trace(cube):
    rng = np.random.default_rng(np.random.SeedSequence(20261224))
    for _ in range(4):
        R = rotation_matrix(*np.deg2rad([rng.uniform(0, 360), rng.uniform(0, 40),
                                         rng.uniform(-60, 60)]))
        xy = rng.uniform(-9.0, 9.0, (3000, 2))
        one = trace_cube(R, cube, xy)
        tr = trace_trips(R, cube, xy, hits=4)
        four = (tr.hit == 4) & (tr.surface == ENTRANCE)
        at = np.full(len(xy), -1)
        at[tr.ray[four]] = np.flatnonzero(four)
        ret = np.flatnonzero(one.returned)
        assert ret.size > 100 and np.all(at[ret] >= 0)
        # Same surfaces, same float64 steps: equal to rounding.
        np.testing.assert_allclose(tr.point[at[ret]], one.exit_point[ret], atol=1e-9)
        np.testing.assert_allclose(tr.direction[at[ret]], one.exit_direction[ret], atol=1e-12)
        assert np.all(tr.mount_ok[at[ret]])


def test_fresnel_splits_conserve_energy():
    # A lossless ideal corner: every entered ray's power is in its leaves or still inside.
    rng = np.random.default_rng(np.random.SeedSequence(7))
    R = rotation_matrix(*np.deg2rad([33.0, 38.0, 12.0]))
    xy = rng.uniform(-16.0, 16.0, (4000, 2))
    tr = trace_trips(R, CubeCorner(), xy, hits=12)
    entered = tr.history[:, 0] >= 0
    total = np.bincount(tr.ray, weights=tr.power, minlength=len(xy)) + tr.inside_power
    assert entered.sum() > 1000
    np.testing.assert_allclose(total[entered], 1.0, atol=1e-12)
    assert np.all(total[~entered] == 0.0)


def test_reflectance_is_the_renderers_unpolarised_mean():
    from cornersim.render.coatings import fresnel_dielectric

    c = np.linspace(1e-3, 1.0, 201)  # grazing (0) is 0 / 0 in the renderer's formula
    for n1, n2 in ((1.0, 1.51), (1.51, 1.0), (1.7786, 1.0)):
        # Complex amplitudes here, the real formula there: equal to float64 rounding.
        np.testing.assert_allclose(reflectance(c, n1, n2), fresnel_dielectric(c, n2 / n1),
                                   atol=1e-12)


def test_the_acute_corner_light_is_one_two_trip_path():
    R, B, win = _corner_setup()
    n = CubeCorner().n
    xy, ray_power = beam_grid(ENTRY_BOX, 32)
    tr = trace_trips(R, CubeCorner(), xy, hits=12)
    late = np.flatnonzero(tr.accepted(ACCEPT_DEG) & (tr.hit > 4))
    assert late.size > 2000
    # Back face 2 (partial reflection), a grazing total reflection at the entrance face, the
    # two other back faces (total), out through the entrance face: hit 5 of the chain.
    assert {path_label(tr, i) for i in late} == {"B2 E* B0* B1* [E]", "B2 E* B1* B0* [E]"}
    # Its direction: the three back faces make -I, the entrance reflection between face 2
    # and the others the mirror in the plane normal to m = F2 w (w the entrance normal), so
    # inside -(d - 2 (d . m) m), refracted out.
    d = refracted_direction_body(R, n)
    f2, w = CubeCorner().face_normals()[2], np.array([0.0, 0.0, 1.0])
    m = w - 2.0 * (w @ f2) * f2
    inner = -(d - 2.0 * (d @ m) * m)
    tang = inner - inner[2] * w
    out = R @ (n * tang + np.sqrt(1.0 - n * n * tang @ tang) * w)
    np.testing.assert_allclose(tr.direction[late], np.tile(out, (late.size, 1)), atol=1e-12)
    tilt = np.degrees(np.arccos(out[2]))
    assert 0.34 < tilt < 0.35 < ACCEPT_DEG  # accepted: 0.343 deg of the 0.5 deg stop
    # Its weight: in (1 - R_in), face 2's reflectance, three total reflections, out (1 - R).
    c_in = R[2, 2]
    c_b2 = abs(d @ f2)
    c_out = inner[2]
    level = ((1.0 - reflectance(c_in, 1.0, n)) * reflectance(c_b2, n, 1.0)
             * (1.0 - reflectance(c_out, n, 1.0)))
    np.testing.assert_allclose(tr.power[late], level, rtol=1e-12)
    # It lands on the spot's corner of the window (within 3 px of the vertex).
    uv = win.world_to_pixel(tr.point[late, :2])
    assert np.all(np.abs(uv - 16.0) < 3.0)
    extra = trip_image(tr, win, ray_power, ACCEPT_DEG, tr.hit > 4)
    # 2.94 pixel-levels: 0.31287 of a pixel's power at 256^2 rays per cell. The 32^2 grid's
    # sampling error of this total was 1.1e-4 (16^2: 8.4e-4); 5e-4 allows for it.
    assert abs(extra.sum() - 0.31287) < 5e-4


@pytest.mark.slow
def test_render_matches_the_trace_on_the_acute_corner():
    from cornersim.render import RenderParams, render

    R, B, win = _corner_setup()
    phi, theta, gamma = POSE_DEG
    imgs = {}
    for k in (1, 3):
        p = RenderParams(phi_deg=phi, theta_deg=theta, gamma_deg=gamma, width=32, height=32,
                         center=tuple(B), round_trips=k, spp=4)
        imgs[k] = np.asarray(render(p)[0], float)
    rendered = imgs[3] - imgs[1]
    xy, ray_power = beam_grid(ENTRY_BOX, 32)
    tr = trace_trips(R, CubeCorner(), xy, hits=12)
    traced = trip_image(tr, win, ray_power, ACCEPT_DEG, tr.hit > 4)
    level = 0.10635  # the primary's level at this pose (face 2 reflects 11.7 %)
    # Total: the 32^2 grid's sampling error was 1.1e-4 (against 256^2 rays per cell), the
    # render's float32 sums ~1e-5: 5e-4 is twice that bound's random-sign estimate; a lower
    # limit too (the render could lose the path).
    assert 0.30 < rendered.sum() and abs(rendered.sum() - traced.sum()) < 5e-4
    # Per pixel: the trace's sampling error was at most 2e-4; the renderer splats each beam
    # cell (side p / 2 at spp 4) as a square around its exit point, while this path maps it
    # by J = [[-0.236, -1.078], [-0.875, 0.235]] (not +-I): 9.5e-4 at spp 4 (7.5e-3 at spp 1,
    # 5.2e-4 at spp 16). 2 % of the level bounds the sum of both at spp 4.
    assert np.abs(rendered - traced).max() < 0.02 * level
