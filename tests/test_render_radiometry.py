"""Radiometry of the specular integrator: levels, TIR threshold, metal coatings, glint, ghost."""

from __future__ import annotations

import numpy as np
import pytest

from cornersim.render import RenderParams, render
from cornersim.render.coatings import fresnel_dielectric
from solver.cube_corner import edge_directions
from solver.forward import refracted_direction_body
from tests.render_fixtures import ideal, primary_level

SMALL = dict(width=128, height=128, pixel_mm=0.2)


def _interior(p: RenderParams, margin_px: int = 2) -> np.ndarray:
    cov, _, _ = ideal(p)
    inside = cov > 1.0 - 1e-9
    for _ in range(margin_px):  # erode: drop pixels next to an edge
        inside = inside & np.roll(inside, 1, 0) & np.roll(inside, -1, 0)
        inside = inside & np.roll(inside, 1, 1) & np.roll(inside, -1, 1)
    return inside


@pytest.mark.parametrize("coating", ["tir", "silver", "aluminium"])
@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (130.0, 8.0, 25.0), (250.0, 35.0, -40.0)])
def test_interior_level_and_noise(coating, pose):
    # Primary image only (round_trips=1): the interior equals T^2 times the three back-face
    # reflectances (1 under TIR), exactly; float32 accumulation of a few hundred terms
    # limits the agreement to ~1e-6, far inside the 0.1 % asked for.
    p = RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], coating=coating,
                     round_trips=1, **SMALL)
    img, _ = render(p)
    inner = _interior(p)
    level = primary_level(p)
    vals = img[inner].astype(np.float64)
    assert inner.sum() > 500
    assert abs(vals.mean() / level - 1.0) < 1e-3
    assert vals.std() / level < 1e-3


def test_tir_level_is_product_of_entrance_transmittances():
    p = RenderParams(phi_deg=10.0, theta_deg=20.0, gamma_deg=0.0, round_trips=1, **SMALL)
    img, _ = render(p)
    T = 1.0 - fresnel_dielectric(np.cos(np.deg2rad(20.0)), 1.51)
    assert abs(img[_interior(p)].mean() / T**2 - 1.0) < 1e-3


def test_metal_three_reflection_reflectance_at_normal_incidence_tilt():
    # At theta = 0 each back face is hit at arccos(1/sqrt 3) = 54.74 deg inside the glass.
    from cornersim.render.coatings import back_face_reflectance

    p = RenderParams(theta_deg=0.0, coating="silver", ar_coating=True, round_trips=1, **SMALL)
    img, _ = render(p)
    r = back_face_reflectance("silver", np.array(1 / np.sqrt(3)), 1.51, 632.8)
    assert abs(img[_interior(p)].mean() / r**3 - 1.0) < 1e-3
    assert 0.85 < r**3 < 0.95


def _tir_threshold(n: float) -> float:
    """Smallest tilt (deg) at which some azimuth/roll breaks TIR on a back face (closed form)."""
    from solver.conventions import rotation_matrix

    phis = np.deg2rad(np.arange(0.0, 120.0, 0.25))
    for theta in np.arange(0.0, 40.0, 0.02):
        R = rotation_matrix(phis, np.deg2rad(theta), 0.0)
        d = refracted_direction_body(R, n)
        cos_k = np.abs(d @ edge_directions().T)
        if np.any(np.sqrt(1 - cos_k**2) < 1.0 / n):
            return float(theta)
    return float("nan")


def test_tir_threshold_fused_silica_and_bk7():
    # Murphy & Goodrow (Appl. Opt. 2013): TIR holds at every azimuth up to ~17 deg for n = 1.46.
    t146, t151 = _tir_threshold(1.46), _tir_threshold(1.51)
    assert 16.0 < t146 < 18.0
    assert t151 > t146
    for n, thr in ((1.46, t146), (1.51, t151)):
        below, above = [], []
        for phi in (0.0, 30.0, 60.0, 90.0):
            for theta, acc in ((thr - 1.0, below), (thr + 4.0, above)):
                p = RenderParams(phi_deg=phi, theta_deg=theta, n=n, round_trips=1, **SMALL)
                img, _ = render(p)
                T = 1.0 - fresnel_dielectric(np.cos(np.deg2rad(theta)), n)
                acc.append(img[_interior(p)].mean() / T**2)
        assert np.allclose(below, 1.0, atol=1e-3), below
        assert min(above) < 0.9, above  # falls steeply once one face leaks


def test_level_vs_theta_matches_stock_path():
    # The level against tilt across the TIR threshold (n = 1.46), both integrators.
    # Path: 16 spp over > 1000 interior pixels, a binomial-like error of ~0.3 % on the mean.
    for phi in (0.0, 60.0):
        for theta in (10.0, 19.0, 25.0):
            base = dict(phi_deg=phi, theta_deg=theta, n=1.46, width=64, height=64,
                        pixel_mm=0.4, round_trips=1)
            a, _ = render(RenderParams(**base))
            b, _ = render(RenderParams(**base, integrator="path", spp=16))
            inner = _interior(RenderParams(**base), margin_px=1)
            mean_b = b[inner].mean()
            err = b[inner].std() / np.sqrt(inner.sum())
            assert abs(a[inner].mean() - mean_b) < 5 * err + 1e-4, (phi, theta)


def test_glint_only_within_half_acceptance_and_never_with_ar():
    # The uncoated face reflects R ~ 4 % back along +z only while the tilt is below half the
    # acceptance (the reflection is tilted by 2 theta). Look inside the projected entrance
    # triangle but outside the returned hexagon, where only the glint can land.
    acc = 0.5
    R0 = fresnel_dielectric(np.array(1.0), 1.51)
    for theta, expect in ((0.1, R0), (0.2, R0), (0.3, 0.0), (2.0, 0.0)):
        for ar in (False, True):
            p = RenderParams(theta_deg=theta, acceptance_deg=acc, ar_coating=ar, **SMALL)
            img, _ = render(p)
            cov, _, grid = ideal(p)
            x, y = grid.pixel_centers()
            X, Y = np.meshgrid(x, y)
            # Inside the projected entrance triangle (2 px margin) but outside the hexagon
            # (2 px margin): the triangle's corners, reached only by the glint.
            from cornersim.render.scene import cube_vertices_world

            V = cube_vertices_world(p.rotation(), np.zeros(3), p.l)[1:, :2]
            inside = np.ones(X.shape, bool)
            for k in range(3):
                a, b = V[k], V[(k + 1) % 3]
                nrm = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm(b - a)  # outward
                inside &= (X - a[0]) * nrm[0] + (Y - a[1]) * nrm[1] < -2 * p.pixel_mm
            ring = inside & (cov == 0)
            for shift, axis in ((2, 0), (-2, 0), (2, 1), (-2, 1)):
                ring &= np.roll(cov, shift, axis) == 0
            assert ring.sum() > 50
            want = 0.0 if ar else float(expect)
            np.testing.assert_allclose(img[ring], want, atol=1e-4)


def test_first_ghost_weight_and_position():
    # round_trips=3 adds the light that makes three trips to the apex: exit point 6B - P in
    # the entrance plane, weight T^2 R^2 (R the internal reflectance of the entrance face).
    # The primary level plus the ghost level where they overlap, the primary alone elsewhere.
    p1 = RenderParams(phi_deg=10.0, theta_deg=3.0, gamma_deg=0.0, round_trips=1, **SMALL)
    p3 = RenderParams(phi_deg=10.0, theta_deg=3.0, gamma_deg=0.0, round_trips=3, **SMALL)
    a, _ = render(p1)
    b, _ = render(p3)
    inner = _interior(p1)
    ghost = b[inner] - a[inner]
    R = fresnel_dielectric(np.cos(np.deg2rad(3.0)), 1.51)
    T = 1.0 - R
    level = T * T * R * R
    lit = ghost > 0.5 * level
    assert lit.sum() > 0.5 * inner.sum()  # at 3 deg the ghost covers most of the primary
    # Pixels cut by a ghost edge lie between 0 and the level; the fully covered ones (most)
    # carry the level exactly.
    close = np.abs(ghost[lit] / level - 1.0) < 2e-3
    assert close.mean() > 0.9
    # The two renders refine different cells (the ghost's edges are refined too); a pixel at
    # a polygon vertex may keep a sampling error of a few 1e-4 of the level (within the 0.1 %
    # radiometric tolerance).
    assert np.all(ghost <= level + 1e-3 * T * T)


@pytest.mark.slow
@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (200.0, 30.0, 15.0), (70.0, 12.0, -30.0)])
def test_cross_check_against_stock_path_high_spp(pose):
    # Poses beyond half the acceptance only: there every accepted path is retroreflected
    # (odd number of trips) and the stock path's gather from the camera with a stand-in
    # source disk is exactly equivalent to the collimated beam. For the glint-direction
    # paths (even trips, tilt below half the acceptance) the reversed paths enter along the
    # glint direction, not -z, so the path integrator images the double pass shifted by up
    # to 8 B; docs/renderer.md has the details.
    # Two independent path renders estimate each pixel's Monte-Carlo variance,
    # var ~ (b1 - b2)^2 / 2; the deterministic image must agree with their mean within
    # 4 standard errors for the interior level and the total returned flux, and the
    # per-pixel chi^2 must be consistent with pure noise.
    base = dict(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], width=96, height=96,
                pixel_mm=0.25)
    a, _ = render(RenderParams(**base))
    b1, _ = render(RenderParams(**base, integrator="path", spp=512, seed=1))
    b2, _ = render(RenderParams(**base, integrator="path", spp=512, seed=2))
    b = 0.5 * (b1.astype(np.float64) + b2)
    var = 0.5 * (b1.astype(np.float64) - b2) ** 2 / 2.0  # variance of the mean b
    inner = _interior(RenderParams(**base))
    se_level = np.sqrt(var[inner].sum()) / inner.sum()
    assert abs(b[inner].mean() - a[inner].mean()) < 4 * se_level + 1e-5
    se_flux = np.sqrt(var.sum())
    assert abs(b.sum() - a.sum()) < 4 * se_flux + 1e-3
    pooled = var[inner].mean()
    chi2 = np.mean((b[inner] - a[inner]) ** 2) / pooled
    assert 0.8 < chi2 < 1.25
