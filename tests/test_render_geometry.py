"""The rendered image against the exact forward model rasterised with exact pixel coverage."""

from __future__ import annotations

import numpy as np
import pytest

from cornersim.render import DEFAULT_REFINE, RenderParams
from tests.render_fixtures import edge_offsets, ideal, render_normalised

#: Edge-cell refinement of the geometry renders (the default, see docs/renderer.md).
REFINE = DEFAULT_REFINE


def _random_poses(count: int) -> list[tuple[float, float, float]]:
    rng = np.random.default_rng(np.random.SeedSequence(20240603))
    poses = []
    while len(poses) < count:
        phi, theta, gamma = rng.uniform(0, 360), rng.uniform(0, 50), rng.uniform(-60, 60)
        params = RenderParams(phi_deg=phi, theta_deg=theta, gamma_deg=gamma)
        try:
            _, poly, _ = ideal(_small(params))
        except Exception:  # noqa: BLE001 - aperture vanished; draw again
            continue
        if poly.area > 4.0:  # mm^2: keep poses with a measurable image
            poses.append((phi, theta, gamma))
    return poses


def _small(p: RenderParams, **kw) -> RenderParams:
    base = dict(phi_deg=p.phi_deg, theta_deg=p.theta_deg, gamma_deg=p.gamma_deg,
                width=160, height=160, pixel_mm=0.16, round_trips=1, refine=REFINE)
    base.update(kw)
    return RenderParams(**base)


@pytest.mark.parametrize("pose", _random_poses(5) + [(10.0, 20.0, 0.0), (0.0, 0.3, 0.0)])
def test_geometry_matches_exact_coverage(pose):
    # round_trips=1 renders the primary image alone, which is what the forward model
    # describes (ghosts are tested in test_render_radiometry). The image is divided by its
    # closed-form level, so it should equal the coverage of the ideal polygon.
    p = _small(RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2]))
    if p.theta_deg < 0.5 * p.acceptance_deg:
        p = _small(p, ar_coating=True)  # no glint: the primary image alone
    img, _ = render_normalised(p)
    cov, poly, grid = ideal(p)
    # Area: the only error left is the sampling of cells that straddle an edge, 1/16 of a
    # pixel; over a perimeter of ~300 px it averages far below 0.05 % of ~4000 px^2.
    assert abs(img.sum() / cov.sum() - 1.0) < 5e-4
    # Centroid within 0.005 px.
    v, u = np.mgrid[0:p.height, 0:p.width] + 0.5
    c_img = np.array([(img * u).sum(), (img * v).sum()]) / img.sum()
    c_cov = np.array([(cov * u).sum(), (cov * v).sum()]) / cov.sum()
    assert np.all(np.abs(c_img - c_cov) < 5e-3), (c_img, c_cov)
    c_model = grid.world_to_pixel(poly.centroid)
    assert np.all(np.abs(c_cov - c_model) < 1e-3)  # the rasteriser's own rounding (~2e-4 px)
    # Each edge's offset within 0.005 px.
    offsets = edge_offsets(img, cov, poly, grid)
    assert np.all(np.abs(offsets) < 5e-3), offsets


def test_edge_offset_measurement_sees_a_shift():
    # The edge measurement itself: a polygon grown by 0.1 px all round reads +0.1 px.
    p = _small(RenderParams(phi_deg=10.0, theta_deg=20.0))
    cov, poly, grid = ideal(p)
    from solver.raster import coverage

    c = poly.vertices.mean(axis=0)
    grown = []
    # Move every edge line outwards by 0.1 px and rebuild the vertices.
    V = poly.vertices
    lines = []
    for k in range(V.shape[0]):
        a, b = V[k - 1], V[k]
        t = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([t[1], -t[0]])
        lines.append((nrm, nrm @ a + 0.1 * p.pixel_mm))
    for k in range(len(lines)):
        (n1, d1), (n2, d2) = lines[k], lines[(k + 1) % len(lines)]
        grown.append(np.linalg.solve(np.stack([n1, n2]), [d1, d2]))
    assert np.linalg.norm(np.mean(grown, axis=0) - c) < 1.0
    img = coverage(np.array(grown), p.width, p.height, p.pixel_mm)
    # The band's ends cut pixels: ~5 % uncertainty on the edge length.
    np.testing.assert_allclose(edge_offsets(img, cov, poly, grid), 0.1, rtol=0.06)
