"""Metrology-level fidelity of the specular render: edge positions to ~1e-4 px.

The orientation solver reaches ~1e-4 px on ideal images, and with the apex on the axis
1 arcsec of tilt moves the centroid by only ~2e-5 mm, so renderer biases of 1e-4 px matter.

Error budget of an edge's offset (see docs/renderer.md, "Accuracy"): the mesh vertices are
float32, ~1e-6 mm from the exact ones at ~20 mm (half an ulp), and the returned polygon's
edges are those of the entrance triangle and of its point reflection, so they sit up to a
few 1e-6 mm (measured: <= 3.5e-6 mm) from the exact forward model. At 0.05 mm that is
<= 7e-5 px; the bound is twice that. The old renderer stepped every ray 1e-6 of the scene
size (~3e-5 mm) past each hit and lost the rays whose next hit was nearer (along the
tetrahedron's edges): every edge sat 3e-4 to 5e-4 px inside at this pitch, and it fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from cornersim.render import RenderParams
from tests.render_fixtures import (
    edge_offsets,
    ideal,
    primary_level,
    render_normalised,
    render_with_integrator,
)

#: Bound on every edge's offset (px) at 0.05 mm pitch: twice the float32-geometry floor.
EDGE_BOUND_PX = 1.5e-4
#: Bound on any pixel's error (fraction of the level), vertices included, at the default
#: refinement. The old renderer's sampled edge cells reached 3e-3 to 5e-3 at these poses.
PIXEL_BOUND = 1e-3

POSES = [(47.44, 10.25, 17.03), (10.0, 20.0, 0.0), (200.0, 35.0, -40.0)]


def _params(pose, **kw) -> RenderParams:
    base = dict(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], width=512, height=512,
                pixel_mm=0.05, round_trips=1)
    base.update(kw)
    return RenderParams(**base)


@pytest.mark.parametrize("pose", POSES)
def test_edges_unbiased_to_1e4_px(pose):
    p = _params(pose)
    img, _ = render_normalised(p)
    cov, poly, grid = ideal(p)
    offsets = edge_offsets(img, cov, poly, grid)
    assert np.all(np.abs(offsets) < EDGE_BOUND_PX), offsets
    # No pixel anywhere (corners included) is off by more than PIXEL_BOUND of the level.
    assert np.abs(img - cov).max() < PIXEL_BOUND


def test_orientation_from_noise_free_render_within_0_2_arcsec():
    # The solver on the rendered image against the truth; the old renderer's edge bias gave
    # 0.4 to 0.8 arcsec here, this one ~0.03.
    from solver.cube_corner import CubeCorner
    from solver.metrics import geodesic_error
    from solver.solve import SolveOptions, solve_array

    p = _params(POSES[0])
    img, _ = render_normalised(p)
    rec = solve_array(img, SolveOptions(pixel_mm=p.pixel_mm, cube=CubeCorner(p.l, p.index())))
    assert rec["status"] == "ok", rec
    err = float(geodesic_error(p.rotation(), np.array(rec["rotation"]))) * 180 * 3600 / np.pi
    assert err < 0.2, err


def test_mesh_intersection_agrees_with_the_planes():
    # intersect="mesh" finds the internal hits with scene.ray_intersect (stepped origins, the
    # planes where the step overshoots); it must give the same edges within the same bound.
    p = _params(POSES[0])
    level = primary_level(p)
    a = render_with_integrator(p) / level
    b = render_with_integrator(p, intersect="mesh") / level
    cov, poly, grid = ideal(p)
    for img in (a, b):
        assert np.all(np.abs(edge_offsets(img, cov, poly, grid)) < EDGE_BOUND_PX)
    assert np.abs(a - b).max() < PIXEL_BOUND
    assert abs(a.sum() / b.sum() - 1.0) < 1e-6


@pytest.mark.parametrize("refine", [1, 4, 32])
def test_edges_unbiased_at_every_refinement(refine):
    # The split of edge cells is exact for straight edges, so the edge offsets do not depend
    # on the refinement; only corner pixels get better with it.
    p = _params(POSES[1], width=256, height=256, pixel_mm=0.1, refine=refine)
    img, _ = render_normalised(p)
    cov, poly, grid = ideal(p)
    assert np.all(np.abs(edge_offsets(img, cov, poly, grid)) < EDGE_BOUND_PX)
