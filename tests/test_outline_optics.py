"""The outline fit through diffraction-limited incoherent optics (solver.outline.optics).

Test images are made without solver.outline's optics model, by the route of
tests/_imagefit_images.py: the exact coverage (solver.raster.coverage) of the hex cut's
returned region (straight edges: an exact polygon) on a grid 8 x finer than the pixels, FFT,
the analytic in-focus OTF of a circular pupil, inverse FFT, 8 x 8 binning; plus the first
ghost return ``g (H  (H + s))`` clipped by benchmarks/bench_independent_otf.py's
Sutherland-Hodgman (not solver.outline.optics.convex_intersection). In focus: the systems
here have ``defocus=False``. tests/test_outline_renders.py solves Mitsuba renders through the
default optics (defocus included).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from benchmarks.bench_independent_otf import clip_convex
from solver.conventions import rotation_matrix
from solver.crb_cut import crb_cut
from solver.cube_corner import CubeCorner
from solver.forward_cut import returned_region
from solver.imagefit.ghost import first_ghost
from solver.optics import OpticalSystem
from solver.outline.optics import OpticsFrame, convex_intersection
from solver.pixel_grid import PixelGrid
from solver.solve import SolveOptions, solve_array
from tests._imagefit_images import diffraction_image

ARCSEC = np.pi / 180 / 3600
HEX = CubeCorner(2.0, cut="hex", diameter_mm=2.4)
GRID = PixelGrid(96, 96, 0.04, 0.1, 0.0)
POSE_DEG = (30.0, 12.0, 5.0)
T_XY = (0.012, -0.007)
FOCUS = OpticalSystem(defocus=False)  # NA sin 0.5 deg, 632.8 nm, incoherent
BRIGHT_E, READ_E = 1.0e4, 5.0


@functools.lru_cache(maxsize=2)
def _independent(angles_deg=POSE_DEG, t_xy=T_XY):
    R = rotation_matrix(*np.deg2rad(angles_deg))
    reg = returned_region(R, HEX, t_xy)
    assert reg.straight
    H = reg.boundary
    gh = first_ghost(R, HEX)
    G = clip_convex(H, H + gh.shift)
    img = diffraction_image(H, GRID, FOCUS.na, fft_size=2048, fine=8)
    img = img + gh.level * diffraction_image(G, GRID, FOCUS.na, fft_size=2048, fine=8)
    img.setflags(write=False)
    return R, img


def test_convex_intersection_is_sutherland_hodgman():
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    H = returned_region(R, HEX, T_XY).boundary
    s = first_ghost(R, HEX).shift
    mine, ref = convex_intersection(H, H + s), clip_convex(H, H + s)

    def area(p):
        return 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])

    assert area(mine) > 0.1 * area(H)
    np.testing.assert_allclose(area(mine), area(ref), rtol=1e-12)


def test_sub_grid_coverage_is_the_closed_form_everywhere():
    # rect_coverage computes the closed form near the boundary only and fills the rest;
    # strips_loss covers each strip's piece on the pixels it reaches only. Against the closed
    # form on every pixel (solver.outline.model): equal to rounding (measured 1e-12), for a
    # round chamfered cut's region less its three bands (exact inclusion-exclusion: three
    # strips through one point).
    from solver.outline.model import parts_coverage, polygon_coverage_at, region_parts
    from solver.outline.optics import _rect_pixels, rect_coverage, strips_loss

    cube = CubeCorner(2.0, cut="round", diameter_mm=2.4, chamfer_mm=0.06)
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    boundary, strips = region_parts(R, np.array(T_XY), cube)
    assert len(strips) == 3
    fine = PixelGrid(96 * 5, 96 * 5, 0.008, 0.1, 0.0)
    uv = fine.world_to_pixel(boundary)
    rect = (*(np.floor(uv.min(axis=0)).astype(int) - 1), *(np.ceil(uv.max(axis=0)).astype(int) + 1))
    pix = _rect_pixels(fine, rect[0], rect[2], rect[1], rect[3])
    np.testing.assert_allclose(rect_coverage(boundary, pix, rect),
                               polygon_coverage_at(boundary, pix), atol=1e-9)
    fast = np.clip(rect_coverage(boundary, pix, rect) - strips_loss(boundary, strips, pix, rect),
                   0, 1)
    np.testing.assert_allclose(fast, parts_coverage(boundary, strips, pix), atol=1e-9)


def test_model_image_is_the_independent_image():
    # Both are the coverage through the same OTF, pixel-integrated; they differ by the
    # periodic windows' wrap-around (a smooth ~2e-5 of the level) and the sampling of the
    # box-filtered edges on the sub-grids: the model's is 5 x (the renderer's rule, 2 x the
    # band's Nyquist, cornersim.optics: its edges within ~1e-3 px), the independent one 8 x.
    # Measured (of the bright level): 1.0e-3 max, 6.0e-5 RMS; the independent grid at 4 x:
    # 1.8e-3, 1.1e-4; at 10 x: 1.06e-3, 6.0e-5 (what is left is the model's 5 x). Allowed
    # 2e-3 and 1.2e-4: a 1e-3 px edge error at the edge slope ~1 / px (PSF sigma 0.42 px).
    R, img = _independent()
    frame = OpticsFrame(GRID, HEX, FOCUS, R, np.array(T_XY))
    assert frame.k == 5
    model = frame.unit_image(R, np.array(T_XY))
    diff = model - img
    assert np.max(np.abs(diff)) < 2e-3, np.max(np.abs(diff))
    assert np.sqrt(np.mean(diff ** 2)) < 1.2e-4
    # The blur is in it: the geometric coverage differs by ~0.2 of the level at the edges.
    assert np.max(np.abs(model - np.clip(np.round(model), 0, 1))) > 0.1


def test_apex_shift_is_the_spectrum_phase():
    # An apex step moves the region, its ghost and the depth map rigidly: the image of the
    # moved apex equals the phase-shifted spectrum of the first, to the FFT's round-off for a
    # step of whole sub-pixels (the sub-grid's samples move with it; other steps differ by
    # the sub-grid's sampling of the edges, ~1e-3 of the level: the test above).
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    frame = OpticsFrame(GRID, HEX, OpticalSystem(), R, np.array(T_XY))  # with defocus
    t0, dt = np.array(T_XY), np.array([3.0, -5.0]) * GRID.pixel_mm / frame.k
    moved = frame.unit_image(R, t0 + dt)
    shifted = frame.image(frame.spectrum(R, t0), dt)
    np.testing.assert_allclose(shifted, moved, atol=1e-9)
    # The analytic apex derivative against a central difference of the shift.
    h = 1e-5
    spec = frame.spectrum(R, t0)
    num = (frame.image(spec, (h, 0.0)) - frame.image(spec, (-h, 0.0))) / (2 * h)
    np.testing.assert_allclose(frame.image(spec, derivative=0), num, atol=1e-4 * np.abs(num).max())


def _sensor(img, rng):
    e = rng.poisson(BRIGHT_E * img + 100.0) + rng.normal(0.0, READ_E, img.shape)
    return np.clip(np.rint(e), 0, 65535).astype(np.uint16)


@pytest.mark.slow  # ~9 s: the geometric start and the optics' fit
def test_noisy_independent_image_solves_within_the_bound():
    # One noise draw of the independent image, through the whole solve (lsq, free apex, the
    # optics given): each angle's error within 4 sigma of the optics' bound (z ~ N(0, 1):
    # |z| > 4 has probability 6e-5 per angle), and the fit's own sigma the bound's to the
    # levels' estimated spreads (0.8-1.25: the spreads are measured on ~1000 pixels each,
    # where the light's tails add ~0.5 % of the level's variation).
    R, img = _independent()
    bound = crb_cut(R, GRID, BRIGHT_E, HEX, dark_e=100.0, read_noise_e=READ_E,
                    quant_step_e=1.0, t_xy=T_XY, free_translation=True, system=FOCUS)
    rng = np.random.default_rng(np.random.SeedSequence([12, 5]))
    rec = solve_array(_sensor(img, rng), SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=HEX,
                                                      optics=FOCUS))
    assert rec["status"] == "ok", rec
    err = np.array([rec["phi_deg"] - POSE_DEG[0], rec["theta_deg"] - POSE_DEG[1],
                    np.mod(rec["gamma_deg"] - POSE_DEG[2] + 30, 60) - 30]) * 3600 * ARCSEC
    z = err / bound.sigma
    assert np.all(np.abs(z) < 4.0), (z, bound.sigma / ARCSEC)
    sig = np.array([rec["sigma_arcsec"][k] for k in ("phi", "theta", "gamma")]) * ARCSEC
    assert np.all((sig / bound.sigma > 0.8) & (sig / bound.sigma < 1.25)), sig / bound.sigma


@pytest.mark.slow  # ~11 s: two solves
def test_the_geometric_fit_of_the_same_image_is_biased():
    # Why the optics must be in the model: the same noise-free image fitted as a geometric one
    # (no optics) is off by many bounds (the blur and its tails move the fitted outline).
    R, img = _independent()
    bound = crb_cut(R, GRID, BRIGHT_E, HEX, dark_e=100.0, read_noise_e=READ_E,
                    quant_step_e=1.0, t_xy=T_XY, free_translation=True, system=FOCUS)
    geo = solve_array(100.0 + BRIGHT_E * img, SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=HEX))
    opt = solve_array(100.0 + BRIGHT_E * img, SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=HEX,
                                                           optics=FOCUS))
    def z(rec):
        return np.abs(np.array([rec["phi_deg"] - POSE_DEG[0],
                                rec["theta_deg"] - POSE_DEG[1]]) * 3600 * ARCSEC
                      / bound.sigma[:2])
    assert np.max(z(geo)) > 5.0, z(geo)
    assert np.max(z(opt)) < 0.5, z(opt)


def test_coherent_light_is_refused_with_its_cause():
    R, img = _independent()
    rec = solve_array(img, SolveOptions(GRID.pixel_mm, 0.1, 0.0, cube=HEX,
                                        optics=OpticalSystem(illumination="coherent")))
    assert rec["status"] == "error" and rec["phi_deg"] is None
    assert "incoherent light only" in rec["error"]
    with pytest.raises(Exception, match="incoherent light only"):
        crb_cut(R, GRID, BRIGHT_E, HEX, system=OpticalSystem(illumination="coherent"))
