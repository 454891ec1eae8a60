"""Real cube corners in the renderer (cornersim/render/cuts.py) against the exact forward model.

The reference is :func:`solver.forward_cut.returned_region` (checked against the independent ray
trace in tests/test_forward_cuts.py), rasterised with exact pixel coverage
(:func:`solver.raster.coverage`; every region here is convex). Renders are primary-only
(``round_trips = 1``) and divided by their uniform level, so they should equal that coverage.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from cornersim.render import RenderParams, render
from cornersim.render.cuts import CURVED_AREA_TOL, curved_refine, cut_geometry
from solver.cube_corner import CubeCorner
from solver.forward_cut import returned_region
from solver.forward_lines import dark_lines
from solver.pixel_grid import PixelGrid
from solver.raster import coverage
from tests.render_fixtures import edge_offsets, primary_level

POSE = dict(phi_deg=30.0, theta_deg=8.0, gamma_deg=5.0)
#: Small images: l = 2 mm, 0.04 mm pixels, 96 x 96 px (a region of ~60 px across).
SMALL = dict(l=2.0, width=96, height=96, pixel_mm=0.04, round_trips=1)
#: Interior pixels: the ideal corner's own render differs from the closed-form level by up to
#: 2.7e-5 (median 3.9e-6) at POSE: float32 throughputs and cell powers. Twice that, rounded up.
INTERIOR_TOL = 1e-4


def _render(cube: CubeCorner, **kw):
    p = RenderParams(**{**POSE, **SMALL, **kw}, cube=cube)
    img, label = render(p)
    return img / primary_level(p), label, p


def _reference(p: RenderParams, n_directions: int = 16384):
    reg = returned_region(p.rotation(), p.corner(), np.asarray(p.t[:2]), n_directions)
    cov = coverage(reg.boundary, p.width, p.height, p.pixel_mm, p.center)
    return cov, reg


def _centroid(img):
    v, u = np.mgrid[0:img.shape[0], 0:img.shape[1]] + 0.5
    return np.array([(img * u).sum(), (img * v).sum()]) / img.sum()


def _check_straight(img, cov, reg, p):
    # Straight boundaries are split exactly: only the cells at the region's corners keep a
    # sampling error (1/16 of a last-level cell each), far below these bounds.
    assert abs(img.sum() / cov.sum() - 1.0) < 5e-4  # area within 0.05 %
    assert np.all(np.abs(_centroid(img) - _centroid(cov)) < 5e-3)  # centroid within 0.005 px
    # Each pixel: float32 weights and exit points (~1e-6), corner cells (< 1e-3 of a pixel).
    assert np.max(np.abs(img - cov)) < 2e-3
    # Each straight edge within 0.005 px (area difference in a band about it / its length).
    grid = PixelGrid(p.width, p.height, p.pixel_mm, *p.center)
    offsets = edge_offsets(img, cov, SimpleNamespace(vertices=reg.corners), grid)
    assert len(offsets) >= 4 and np.all(np.abs(offsets) < 5e-3), offsets


@pytest.mark.slow  # ~7-13 s each: a kernel compile per constraint set
@pytest.mark.parametrize("cube", [
    CubeCorner(2.0, cut="hex", diameter_mm=2.4),
    CubeCorner(2.0, cut="hex", diameter_mm=2.4, entrance_chamfer_mm=0.05),
    CubeCorner(2.0, entrance_chamfer_mm=0.08),
], ids=["hex", "hex-border", "triangle-border"])
def test_straight_cuts_match_the_forward_model(cube):
    img, label, p = _render(cube)
    cov, reg = _reference(p)
    assert reg.straight and label["returned_region"]["straight"]
    _check_straight(img, cov, reg, p)
    assert label["cube"]["cut"] == cube.cut
    assert label["cube"]["entrance_chamfer_mm"] == cube.entrance_chamfer_mm


def test_hollow_corner_is_the_solid_geometry_at_n_1():
    # Metal mirrors in air, an open aperture: the region is the forward model's at n = 1 and
    # the level is the three metal reflectances alone (no entrance-face transmission).
    img, label, p = _render(CubeCorner(2.0, hollow=True), coating="aluminium")
    assert p.index() == 1.0 and label["n"] == 1.0 and label["cube"]["hollow"]
    cov, reg = _reference(p)
    _check_straight(img, cov, reg, p)


def _check_curved(img, cov, reg, p):
    # Curved boundaries are split along their tangent in each cell: the area error per
    # boundary pixel must stay below CURVED_AREA_TOL, plus the reference polygon's own chord
    # error (its tolerance, as an area per pixel: tol * p / p^2).
    # A cell's footprint may spill its error into the next pixel: every pixel is bounded,
    # and pixels more than one pixel from the boundary are exact.
    boundary = (cov > 0) & (cov < 1)
    near = boundary.copy()
    for axis in (0, 1):
        for shift in (-1, 1):
            near |= np.roll(boundary, shift, axis)
    err = np.abs(img - cov)
    assert np.max(err) < CURVED_AREA_TOL + reg.tolerance_mm / p.pixel_mm
    # Away from the boundary only the level's float32 rounding is left (INTERIOR_TOL).
    assert np.max(err[~near]) < INTERIOR_TOL
    assert abs(img.sum() / cov.sum() - 1.0) < 5e-4
    assert np.all(np.abs(_centroid(img) - _centroid(cov)) < 5e-3)


@pytest.mark.slow  # ~15 s each
@pytest.mark.parametrize("kw", [
    dict(cut="round", diameter_mm=2.4),
    dict(mount_diameter_mm=2.0, mount_height_mm=0.5),
], ids=["round", "mount"])
def test_curved_boundaries_area_error_per_pixel(kw):
    cube = CubeCorner(2.0, **kw)
    img, label, p = _render(cube)
    cov, reg = _reference(p)
    assert not reg.straight
    assert label["refine"] > p.refine  # raised for the curve
    _check_curved(img, cov, reg, p)


def test_curved_refine_bound():
    # The bound of curved_refine falls as refine^-2; a straight corner keeps its refine.
    p = RenderParams(**POSE, **SMALL, cube=CubeCorner(2.0, cut="round", diameter_mm=2.4))
    geo = cut_geometry(p.corner(), p.rotation(), np.zeros(3))
    r = curved_refine(geo, 8.0, 0.04, 1, 2)
    assert r > 2 and r & (r - 1) == 0
    assert curved_refine(geo, 8.0, 0.04, 1, r) == r
    assert curved_refine(geo, 8.0, 0.04, 1, r // 2) == r  # the smallest that passes
    assert curved_refine(None, 8.0, 0.04, 1, 2) == 2


def test_chamfer_dark_lines():
    # Each chamfered edge darkens one band through the centroid (solver.forward_lines):
    # pixels wholly inside a band are dark, pixels a pixel clear of every band and inside the
    # region are at the full level.
    cube = CubeCorner(2.0, chamfer_mm=0.12, entrance_chamfer_mm=0.0)
    img, label, p = _render(cube)
    cov, reg = _reference(p)
    assert len(label["dark_lines"]) == 3
    v, u = np.mgrid[0:p.height, 0:p.width] + 0.5
    w = np.stack([p.center[0] + (u - p.width / 2) * p.pixel_mm,
                  p.center[1] - (v - p.height / 2) * p.pixel_mm], -1)
    half_diag = p.pixel_mm / np.sqrt(2)
    clear = cov == 1
    dark = np.zeros_like(clear)
    for d in dark_lines(p.rotation(), p.corner()):
        dist = np.abs(w @ d.normal - d.offset)
        dark |= (dist < d.half_width - half_diag) & (cov == 1)
        clear &= dist > d.half_width + half_diag
    assert dark.sum() > 20 and clear.sum() > 1000
    assert np.max(img[dark]) < 1e-6
    assert np.max(np.abs(img[clear] - 1.0)) < INTERIOR_TOL


def test_ideal_cube_keeps_the_default_render_bit_for_bit():
    p = RenderParams(**POSE, **SMALL)
    a, la = render(p)
    b, lb = render(RenderParams(**POSE, **SMALL, cube=CubeCorner(2.0)))
    assert np.array_equal(a, b)
    assert "cube" not in la and lb["cube"]["cut"] == "triangle"


def _star_coverage(reg, p: RenderParams) -> np.ndarray:
    """Exact coverage of a region star-shaped about its centroid (the image of B): the sum of
    the convex fan triangles (centroid, b_i, b_i+1), which tile it."""
    b = reg.boundary
    c = reg.centroid
    cov = np.zeros((p.height, p.width))
    for i in range(len(b)):
        tri = np.array([c, b[i], b[(i + 1) % len(b)]])
        u, w = tri[1] - tri[0], tri[2] - tri[0]
        if abs(u[0] * w[1] - u[1] * w[0]) > 0:
            cov += coverage(tri, p.width, p.height, p.pixel_mm, p.center)
    return cov


@pytest.mark.slow  # ~10 s each
@pytest.mark.parametrize("kw", [
    dict(cut="hex", diameter_mm=2.0, apex_offset_mm=(0.3, 0.1)),
    dict(cut="round", diameter_mm=2.0, apex_offset_mm=(0.3, 0.1)),
], ids=["hex", "round"])
def test_apex_offset_walls_bind(kw):
    # With the apex off the cut's axis the walls clip reflection points (docs/cube_corners.md
    # section 4): the region is no longer K n (2B - K) and need not be convex.
    pose = dict(phi_deg=200.0, theta_deg=5.0, gamma_deg=0.0)
    cube = CubeCorner(2.0, **kw)
    p = RenderParams(**{**SMALL, **pose}, cube=cube)
    img, label = render(p)
    img = img / primary_level(p)
    reg = returned_region(p.rotation(), p.corner(), None, 4096)
    cov = _star_coverage(reg, p)
    free = returned_region(p.rotation(), CubeCorner(2.0, cut=kw["cut"], diameter_mm=2.0))
    assert reg.area < free.area - 4 * p.pixel_mm ** 2  # the walls take a visible part
    assert abs(img.sum() / cov.sum() - 1.0) < 5e-4
    assert np.all(np.abs(_centroid(img) - _centroid(cov)) < 5e-3)
    # Straight walls split exactly; a curved wall to CURVED_AREA_TOL per pixel (plus the
    # reference's chord tolerance).
    bound = 2e-3 if kw["cut"] == "hex" else CURVED_AREA_TOL + reg.tolerance_mm / p.pixel_mm
    assert np.max(np.abs(img - cov)) < bound


def _traced_image(p: RenderParams, sub: int = 4
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The independent ray trace's image (solver.raytrace_cube): ``sub x sub`` beam rays per
    pixel, each returned ray within the acceptance binned at its exit point with its cell's
    area; the accepted rays' face orders (as 3-digit codes) for the sector check; and the
    mean of their exit points in pixel coordinates (binning would move each to its pixel's
    centre)."""
    from solver.raytrace_cube import trace_cube

    q = p.pixel_mm / sub
    n_u, n_v = p.width * sub, p.height * sub
    x = p.center[0] + (np.arange(n_u) + 0.5 - n_u / 2) * q
    y = p.center[1] - (np.arange(n_v) + 0.5 - n_v / 2) * q
    X, Y = np.meshgrid(x, y)
    tr = trace_cube(p.rotation(), p.corner(), np.column_stack([X.ravel(), Y.ravel()]), p.t)
    tilt = np.degrees(np.arccos(np.clip(tr.exit_direction[:, 2], -1, 1)))
    ok = tr.returned & (tilt <= p.acceptance_deg)
    e = tr.exit_point[ok]
    u = np.floor((e[:, 0] - p.center[0]) / p.pixel_mm + p.width / 2).astype(int)
    v = np.floor((p.center[1] - e[:, 1]) / p.pixel_mm + p.height / 2).astype(int)
    img = np.zeros((p.height, p.width))
    np.add.at(img, (v, u), 1.0 / sub ** 2)
    codes = tr.faces[ok, :3] @ np.array([100, 10, 1])
    mean_px = np.array([(e[:, 0] - p.center[0]) / p.pixel_mm + p.width / 2,
                        (p.center[1] - e[:, 1]) / p.pixel_mm + p.height / 2]).mean(axis=1)
    return img, np.unique(codes), mean_px


@pytest.mark.slow  # ~10 s each
@pytest.mark.parametrize("kw", [
    dict(dihedral_errors_arcsec=(20.0, -15.0, 8.0)),
    dict(dihedral_errors_arcsec=(600.0, -600.0, 0.0)),
    dict(wedge_arcsec=60.0, wedge_azimuth_deg=40.0),
], ids=["dihedral-small", "dihedral-large", "wedge"])
def test_dihedral_errors_and_wedge_match_the_ray_trace(kw):
    # The perturbed back faces and the wedged entrance face are the meshes' own planes. Each
    # sub-beam leaves in its own direction: with errors of arcseconds all six pass the 0.5 deg
    # stop; at 0.5 deg some do not (solver.forward_dihedral.sub_beams says which), and the
    # render keeps exactly the sectors whose rays the independent trace accepts.
    from solver.forward_dihedral import sub_beams, telecentric_image

    cube = CubeCorner(2.0, **kw)
    p = RenderParams(**{**POSE, **SMALL}, cube=cube)
    img, _ = render(p)
    img = img / primary_level(p)
    ref, codes, mean_px = _traced_image(p)
    _, accepted = telecentric_image(np.array([b.direction for b in sub_beams(p.rotation(),
                                                                             p.corner())]),
                                    0.0, p.acceptance_deg)
    assert len(codes) == int(accepted.sum())
    if kw.get("dihedral_errors_arcsec", (0,))[0] > 100:
        assert len(codes) == 4  # two sub-beams at 0.71 deg, four at 0.38 deg
    # The trace bins 16 rays per pixel: its area is exact to about one ray per boundary
    # pixel, |error| <= perimeter (~250 px) x 1/16 px^2 x 1/2 on average, i.e. < 0.5 % of a
    # region of >= 1500 px^2 (the error is random-signed, so far less in practice).
    assert ref.sum() > 1500 * 0.3
    assert abs(img.sum() / ref.sum() - 1.0) < 5e-3
    # Centroid: the trace's mean exit point; its sampling error is about (boundary rays /
    # all rays) x 1/8 px, ~ 1e-3 px.
    assert np.all(np.abs(_centroid(img) - mean_px) < 5e-3)


def _clip(poly: np.ndarray, a: np.ndarray, c: float) -> np.ndarray:
    """The convex polygon ``poly`` (k, 2) cut to the half-plane ``a . x <= c``."""
    out = []
    for i in range(len(poly)):
        p0, p1 = poly[i], poly[(i + 1) % len(poly)]
        s0, s1 = a @ p0 - c, a @ p1 - c
        if s0 <= 0:
            out.append(p0)
        if s0 * s1 < 0:
            out.append(p0 + (s0 / (s0 - s1)) * (p1 - p0))
    return np.array(out)


def test_dark_line_centres_within_5e_3_px():  # the same render as test_chamfer_dark_lines
    # Each band's centre in the render against the forward model's (dark_lines): the first
    # moment across the band of the missing light, over pixels wholly inside the region, away
    # from the other bands and from the band's ends (where the bevel's kink leaves the path,
    # within ~w of the boundary). The same statistic of the exact coverage of the band
    # (strip n region, convex) takes the pixels' own discretisation out.
    cube = CubeCorner(2.0, chamfer_mm=0.12, entrance_chamfer_mm=0.0)
    img, label, p = _render(cube)
    cov, reg = _reference(p)
    poly = reg.boundary
    v, u = np.mgrid[0:p.height, 0:p.width] + 0.5
    w = np.stack([p.center[0] + (u - p.width / 2) * p.pixel_mm,
                  p.center[1] - (v - p.height / 2) * p.pixel_mm], -1)
    # Distance of each pixel centre inside the convex region from its boundary, mm.
    inner = np.full(img.shape, np.inf)
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        nrm = np.array([b[1] - a[1], a[0] - b[0]]) / np.linalg.norm(b - a)
        inner = np.minimum(inner, a @ nrm - w @ nrm)
    lines = dark_lines(p.rotation(), p.corner())
    px = p.pixel_mm
    for d in lines:
        dist = w @ d.normal - d.offset
        sel = (np.abs(dist) < d.half_width + 2 * px) & (inner > 3 * cube.chamfer_mm + 2 * px)
        for o in lines:
            if o is not d:
                sel &= np.abs(w @ o.normal - o.offset) > o.half_width + 2 * px
        strip = _clip(_clip(poly, d.normal, d.offset + d.half_width), -d.normal,
                      -(d.offset - d.half_width))
        ref = coverage(strip, p.width, p.height, p.pixel_mm, p.center)
        miss = 1.0 - img
        assert sel.sum() > 50
        c_img = (miss[sel] * dist[sel]).sum() / miss[sel].sum() / px
        c_ref = (ref[sel] * dist[sel]).sum() / ref[sel].sum() / px
        assert abs(c_img - c_ref) < 5e-3, (d.edge, c_img, c_ref)
        # The band's width too: the missing area per unit length.
        assert abs(miss[sel].sum() / ref[sel].sum() - 1.0) < 1e-3
