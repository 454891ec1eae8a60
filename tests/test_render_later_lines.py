"""Edge cells whose centre accepts an early leaf are split along the later leaves' edges too.

A last-level cell is split along the nearest line where its centre ray's path changes. Up to
the last accepted leaf every line counts; a line after it can still make a later leaf accepted
on its far side: the primary beyond the hexagon edge of a cell that accepts only the glint
(theta below half the acceptance), the ghost beyond the ghost's edge of a cell that accepts
only the primary (any tilt, with the default three round trips). Main ignored those lines:
0.14 of the level in a pixel at theta = 0 (these renders), 1.7e-3 of the primary level (0.14
of the ghost's) on the ghost's edges at 5 and 20 deg with n = 2.

The references are exact coverages of the forward model's polygons (``solver.raster.coverage``):
the glint's entrance triangle, the returned hexagon H and, for the ghost of three round trips,
H cap (H + s) (tests/test_render_paths.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from cornersim.render import RenderParams, render
from cornersim.render.coatings import fresnel_dielectric
from solver.forward import refracted_direction_body, returned_polygon
from solver.raster import coverage
from tests.render_fixtures import primary_level

#: Largest pixel error (fraction of the primary level) at theta = 0: the cells at polygon
#: vertices keep a sampling error of at most 5e-4 of the level after two corner splits
#: (docs/renderer.md), every other pixel is split exactly (float32 geometry: ~1e-5).
#: Main reached 0.14 on the hexagon's edges.
VERTEX_BOUND = 5e-4
#: Median error on the ghost's edges, fraction of the primary level. The split cells there
#: also cut the primary in two pieces, each placed at its own ray's float32 exit point: the
#: pieces overlap or part by up to the float32 geometry's few 1e-6 mm (docs/renderer.md,
#: 6e-5 px at 0.05 mm, so 6e-5 of the level in a pixel); twice that, as
#: tests/test_render_fidelity.py's EDGE_BOUND_PX. Main's missed ghost edges (n = 2) reach
#: 1.7e-3 of the primary level.
GHOST_EDGE_BOUND = 1.5e-4


def _params(theta: float, round_trips: int, phi: float = 0.0, **kw) -> RenderParams:
    return RenderParams(phi_deg=phi, theta_deg=theta, gamma_deg=0.0, l=2.0, width=96,
                        height=96, pixel_mm=0.05, round_trips=round_trips, **kw)


def _ccw(v: np.ndarray) -> np.ndarray:
    x, y = v[:, 0], v[:, 1]
    return v if (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() > 0 else v[::-1]


def _clip(poly: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Intersection of two ccw convex polygons (Sutherland-Hodgman)."""
    out = poly
    for k in range(len(other)):
        a, b = other[k - 1], other[k]
        side = (b[0] - a[0]) * (out[:, 1] - a[1]) - (b[1] - a[1]) * (out[:, 0] - a[0])
        pts = []
        for i in range(len(out)):
            j = (i + 1) % len(out)
            if side[i] >= 0:
                pts.append(out[i])
            if (side[i] >= 0) != (side[j] >= 0):
                t = side[i] / (side[i] - side[j])
                pts.append(out[i] + t * (out[j] - out[i]))
        out = np.array(pts)
    return out


def _cov(p: RenderParams, vertices: np.ndarray) -> np.ndarray:
    return coverage(_ccw(np.asarray(vertices, float)), p.width, p.height, p.pixel_mm, p.center)


@pytest.mark.parametrize("round_trips", [1, 3])
def test_glint_cells_are_split_along_the_hexagon(round_trips):
    # theta = 0: the glint (R0 over the entrance triangle) is accepted, and every trip returns
    # on the axis over the same hexagon H (the trips' point reflections are all +-identity).
    # Trip k's level is T^2 R0^(k-1): T into and out of the glass, R0 at each internal
    # reflection on the entrance face, TIR on the back faces (54.7 deg > 41.5 deg).
    p = _params(0.0, round_trips)
    img, _ = render(p)
    n = p.index()
    r0 = ((n - 1.0) / (n + 1.0)) ** 2
    level = primary_level(p)
    assert level == pytest.approx((1.0 - r0) ** 2, rel=1e-9)
    hexagon = returned_polygon(p.rotation(), p.corner()).vertices
    tri = (p.rotation() @ p.corner().entrance_vertices().T).T[:, :2]
    trips = sum(level * r0 ** k for k in range(round_trips))
    model = r0 * _cov(p, tri) + trips * _cov(p, hexagon)
    assert np.abs(img - model).max() < VERTEX_BOUND * level


@pytest.mark.parametrize("theta", [5.0, 20.0])
def test_primary_cells_are_split_along_the_ghost(theta):
    # The ghost of three round trips (level T^2 R^2, R the entrance reflectance at theta)
    # lies on H cap (H + s). n = 2 makes it 1.2e-2 of the primary (R = 1/9; TIR on the
    # back faces still, 54.7 deg > 30 deg). Pixels on its edges hold straight boundaries
    # only: split exactly, but for the cells that two lines cross. Those are not only at the
    # polygons' vertices: a primary line and a ghost line also cross in the entry plane,
    # and the pixel that such a cell's pieces land in is anywhere on the edges; both keep
    # the vertices' sampling error, VERTEX_BOUND. The render of one round trip is taken
    # off: its float32 level is 2e-5 off the closed form's, and the same in both renders.
    p = _params(theta, 3, phi=10.0, n=2.0)
    img, _ = render(p)
    one, _ = render(_params(theta, 1, phi=10.0, n=2.0))
    R = p.rotation()
    r = fresnel_dielectric(np.cos(np.deg2rad(theta)), p.index())
    ghost_level = (1.0 - r) ** 2 * r * r
    hexagon = _ccw(returned_polygon(R, p.corner()).vertices)
    d = refracted_direction_body(R, p.index())
    b = p.l * d / d[2]
    s = (R @ (2.0 * (b - np.array([-b[0], -b[1], p.l]))))[:2]
    ghost = _clip(hexagon, hexagon + s)
    cov = _cov(p, ghost)
    model = one.astype(np.float64) + ghost_level * cov
    edge = (cov > 1e-6) & (cov < 1.0 - 1e-6)
    assert edge.sum() > 100  # the ghost's edges cross this many pixels
    err = np.abs(img - model) / primary_level(p)
    assert err.max() < VERTEX_BOUND, err.max()
    # Away from the cells of two lines, the pieces' float32 exit points set the floor.
    assert np.median(err[edge]) < GHOST_EDGE_BOUND
