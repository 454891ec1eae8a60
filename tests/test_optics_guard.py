"""The diffraction optics image the light beyond the frame (cornersim.pipeline.window).

A camera's lens images the whole field: the pixels near a border that cuts the returned polygon
also receive the blurred light of its part beyond the border. The render covers the frame
extended by the guard margin (:func:`cornersim.pipeline.window.guard_mm`) where light lies, and the
image is cropped to the frame. Real Mitsuba renders, small images.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cornersim.optics import form_image, padding_mm, supersampling_factor
from cornersim.pipeline import SampleSpec, optics_grid, render_stage, run_sample
from cornersim.pipeline.window import (
    GUARD_TOL,
    Window,
    glass_box_xy,
    guard_mm,
    optics_window,
)
from cornersim.render import RenderParams
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.optics import OpticalSystem, defocus_map
from solver.optics.edge import esf_exact
from solver.pixel_grid import PixelGrid

PIXEL = 0.05
L_MM = 4.0
SIDE = 20
POSE = (10.0, 20.0, 0.0)
IN_FOCUS = OpticalSystem(defocus=False)


def _on_grid(v: float) -> float:
    """The nearest multiple of the pixel pitch: frames of even sizes whose centres lie on it
    share the pixel grid."""
    return round(v / PIXEL) * PIXEL


def _frames(l_mm: float = L_MM) -> tuple[RenderParams, RenderParams, int, int]:
    """A SIDE x SIDE px frame inside the returned polygon (all four borders cut it; at the
    default l the polygon reaches beyond the guard on the left and the right) and a frame on
    the same grid holding the whole glass; the row and column of the small frame's top-left
    pixel in the large one."""
    base = RenderParams(phi_deg=POSE[0], theta_deg=POSE[1], gamma_deg=POSE[2], l=l_mm,
                        pixel_mm=PIXEL, width=SIDE, height=SIDE)
    c = returned_polygon(base.rotation(), CubeCorner(l_mm, base.index())).centroid
    cut = dataclasses.replace(base, center=(_on_grid(c[0]), _on_grid(c[1])))
    x0, x1, y0, y1 = glass_box_xy(base)
    w = 2 * math.ceil((x1 - x0) / (2 * PIXEL)) + 8
    h = 2 * math.ceil((y1 - y0) / (2 * PIXEL)) + 8
    big = dataclasses.replace(base, width=w, height=h,
                              center=(_on_grid(0.5 * (x0 + x1)), _on_grid(0.5 * (y0 + y1))))
    c0 = round((cut.center[0] - big.center[0]) / PIXEL) + (w - SIDE) // 2
    r0 = round((big.center[1] - cut.center[1]) / PIXEL) + (h - SIDE) // 2
    return cut, big, r0, c0


def test_the_guard_leaves_out_at_most_its_tolerance_of_an_edge():
    # 1 - ESF(x) beyond the guard (the exact edge spread, solver.optics.edge) is at most the
    # tolerance, to the asymptote's relative correction (4 pi NA x / lambda)^(-3/2) ~ 1e-4,
    # in focus and at 6 mm defocus; and within 10 % of it in focus (no wasted margin).
    for system, z in ((OpticalSystem(), 0.0), (OpticalSystem(), 6.0),
                      (OpticalSystem(illumination="coherent"), 0.0),
                      (OpticalSystem(illumination="coherent"), 6.0)):
        m = guard_mm(system, GUARD_TOL, z)
        x = np.linspace(m, m + 2.0, 2001)
        miss = np.abs(1.0 - esf_exact(x, system, z))
        assert miss.max() <= GUARD_TOL * (1.0 + 2e-4), (system.illumination, z)
        if z == 0.0:
            assert miss.max() > 0.9 * GUARD_TOL
    # Incoherent: lambda / (pi^3 NA tol), 2.34 mm at the defaults; coherent: padding_mm's.
    s = OpticalSystem()
    assert guard_mm(s) == pytest.approx(s.wavelength_mm / (math.pi**3 * s.na * 1e-3), rel=1e-12)
    coherent = OpticalSystem(illumination="coherent")
    assert guard_mm(coherent, depth_mm=2.0) == padding_mm(coherent, depth_mm=2.0)


def test_a_cut_frame_is_the_crop_of_a_frame_holding_the_whole_polygon():
    cut, big, r0, c0 = _frames()
    small = run_sample(SampleSpec(render=cut, optics=IN_FOCUS)).irradiance.astype(np.float64)
    whole = run_sample(SampleSpec(render=big, optics=IN_FOCUS)).irradiance.astype(np.float64)
    want = whole[r0:r0 + SIDE, c0:c0 + SIDE]
    e_max = float(whole.max())
    assert want.min() > 0.5 * e_max  # every border of the small frame cuts the polygon
    # ... and the frame's window stops at the guard on two sides (the tail is in play).
    reach = math.ceil(guard_mm(IN_FOCUS) / PIXEL)
    window = optics_window(cut, IN_FOCUS)
    assert (window.left, window.right) == (reach, reach)
    # Tolerance: (a) the light beyond the guard, <= GUARD_TOL of E_max per side of the
    # rendered window, two sides at the frame's corners; (b) the wrap-around of either image,
    # at most E_max (1 - ESF(pad)) per side, four sides, pad the FFT margin (padding_mm:
    # 7.35 mm, 1 - ESF = lambda / (pi^3 NA pad) = 3.2e-4); (c) float32: the FFTs' round-off
    # ~3e-7 of the peak, and the cells' float32 positions (~5e-7 mm at 5 mm from the origin)
    # moving an edge by that, E_max * LSF(0) * 5e-7 mm < 2e-5 E_max (LSF(0) < 2 NA / lambda).
    pad = padding_mm(IN_FOCUS)
    wrap = 1.0 - float(esf_exact(np.array([pad]), IN_FOCUS)[0])
    tol = e_max * (2.0 * GUARD_TOL * (1.0 + 2e-4) + 2.0 * 4.0 * wrap + 2e-5 + 1e-6)
    np.testing.assert_allclose(small, want, rtol=0, atol=tol)
    # Without the light beyond (the frame alone, zero-padded) the border pixels are short by
    # up to half their level: the tolerance above is far below that.
    assert tol < 0.02 * e_max


def test_the_window_is_on_the_cameras_pixel_grid_and_as_small_as_the_glass_allows():
    cut, big, _, _ = _frames()
    k = supersampling_factor(IN_FOCUS, PIXEL)
    window = optics_window(cut, IN_FOCUS)
    reach = math.ceil(guard_mm(IN_FOCUS) / PIXEL)      # the guard in whole pixels: 47
    fine, kk = optics_grid(cut, IN_FOCUS)
    assert kk == k and (fine.width, fine.height) == window.shape(cut, k)[::-1]
    # The window's sub-pixel edges are the camera's extended: its top-left corner lies whole
    # pixels up and left of the frame's (to float64 round-off of a few mm).
    cam = PixelGrid(SIDE, SIDE, PIXEL, *cut.center)
    win = PixelGrid(fine.width, fine.height, fine.pixel_mm, *fine.center)
    np.testing.assert_allclose(win.pixel_to_world([0.0, 0.0]),
                               cam.pixel_to_world([-window.left, -window.top]), rtol=0,
                               atol=1e-12)
    # Each side reaches the guard, or covers the glass box and one pixel, by less than a pixel.
    bx0, bx1, by0, by1 = glass_box_xy(cut)
    (fx0, fy1), (fx1, fy0) = cam.pixel_to_world([[0.0, 0.0], [SIDE, SIDE]])
    for ext, beyond in ((window.left, fx0 - (bx0 - PIXEL)), (window.right, bx1 + PIXEL - fx1),
                        (window.top, by1 + PIXEL - fy1), (window.bottom, fy0 - (by0 - PIXEL))):
        assert ext == reach or 0 <= ext * PIXEL - beyond < PIXEL
        assert ext <= reach
    assert window.left == window.right == reach
    # A frame cut on one side only is extended on that side, up to the glass box and a pixel.
    top_cut = dataclasses.replace(big, height=big.height - 20,
                                  center=(big.center[0], big.center[1] - 10 * PIXEL))
    w = optics_window(top_cut, IN_FOCUS)
    y_top = top_cut.center[1] + 0.5 * top_cut.height * PIXEL
    assert (w.left, w.right, w.bottom) == (0, 0, 0)
    assert w.top == math.ceil((glass_box_xy(big)[3] + PIXEL - y_top) / PIXEL) < reach
    # A frame holding the whole glass adds nothing; nor do the ideal optics.
    assert not optics_window(big, IN_FOCUS) and optics_window(cut, None) == Window()


def test_a_frame_holding_the_whole_polygon_is_imaged_as_before():
    # No light beyond the frame: the render is the frame's own k x k finer grid and the image
    # its form_image, bit for bit (the composition before the guard existed).
    _, params, _, _ = _frames()
    assert not optics_window(params, OpticalSystem())
    system = OpticalSystem()                      # defocus on
    got = run_sample(SampleSpec(render=params, optics=system)).irradiance
    k = supersampling_factor(system, PIXEL)
    fine = dataclasses.replace(params, pixel_mm=PIXEL / k, width=params.width * k,
                               height=params.height * k, acceptance_deg=system.acceptance_deg,
                               cell_px=k)
    assert optics_grid(params, system) == (fine, k)
    irradiance, _ = render_stage(fine)
    grid = PixelGrid(params.width, params.height, PIXEL, *params.center)
    depth = defocus_map(grid, k, params.rotation(), params.corner(), params.t, 0.0,
                        dtype=np.float32)
    before = np.maximum(form_image(irradiance, system, PIXEL, k, depth), 0.0).astype(np.float32)
    assert got.tobytes() == before.tobytes()


def test_the_label_describes_the_camera_frame():
    cut, _, _, _ = _frames()
    label = run_sample(SampleSpec(render=dataclasses.replace(cut, width=8, height=6),
                                  optics=IN_FOCUS)).label
    assert (label["width"], label["height"]) == (8, 6)
    assert label["image_center_mm"] == list(cut.center) and label["pixel_mm"] == PIXEL


@pytest.mark.parametrize("pose", [(200.0, 30.0, -10.0), (301.355, 36.55, -15.27)])
def test_every_accepted_leaf_lies_in_the_glass_box_not_only_in_the_polygons(pose):
    # The render (five round trips: every leaf) at the optics' acceptance, on a frame holding
    # the whole glass: no lit pixel outside the glass box and one pixel (a footprint reaches
    # half a pixel beyond its exit point); but some outside the primary polygon's box and one
    # pixel at the first pose (a partial trip at hit 10, ~0.04 of the primary's level), which
    # is why the window is the glass's. (At the second a back face is seen from above.)
    from cornersim.render import render

    system = OpticalSystem()
    params = RenderParams(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], l=1.0,
                          pixel_mm=PIXEL, round_trips=5, acceptance_deg=system.acceptance_deg)
    x0, x1, y0, y1 = glass_box_xy(params)
    w = 2 * math.ceil((x1 - x0) / (2 * PIXEL)) + 8
    h = 2 * math.ceil((y1 - y0) / (2 * PIXEL)) + 8
    params = dataclasses.replace(params, width=w, height=h,
                                 center=(_on_grid(0.5 * (x0 + x1)), _on_grid(0.5 * (y0 + y1))))
    image, _ = render(params)
    xs, ys = PixelGrid(w, h, PIXEL, *params.center).pixel_centers()
    lit = image > 0

    def outside(box):
        in_x = (xs > box[0] - 1.5 * PIXEL) & (xs < box[1] + 1.5 * PIXEL)
        in_y = (ys > box[2] - 1.5 * PIXEL) & (ys < box[3] + 1.5 * PIXEL)
        return lit & ~(in_y[:, None] & in_x[None, :])

    assert lit.any() and not outside((x0, x1, y0, y1)).any()
    hv = returned_polygon(params.rotation(), CubeCorner(1.0, params.index())).vertices
    poly = (hv[:, 0].min(), hv[:, 0].max(), hv[:, 1].min(), hv[:, 1].max())
    if pose[0] == 200.0:
        assert np.max(image[outside(poly)], initial=0.0) > 1e-2 * image.max()


def test_coherent_classes_of_a_cut_frame_are_the_crop_of_the_whole_glass_frame():
    # Coherent light renders the path classes (primary, ghost, rest), each cropped alike; the
    # coherent guard (7.35 mm) reaches past this 1 mm corner's glass: nothing is left out.
    # Tolerance: the wrap-around of either image, the field's half-plane tail at pad
    # (padding_mm, 7.35 mm): |1 - E| <= lambda / (2 pi^2 NA pad) per side, four sides, in
    # intensity 2 |dE| |E| + |dE|^2 of E_max; float32 as above.
    from cornersim.pipeline import optics_stage, render_paths_stage

    system = OpticalSystem(illumination="coherent", defocus=False)
    cut, big, r0, c0 = _frames(1.0)
    images = []
    for p in (cut, big):
        fine, k = optics_grid(p, system)
        classes, _ = render_paths_stage(fine)
        images.append(optics_stage(classes, system, p, k).astype(np.float64))
    small, whole = images
    want = whole[r0:r0 + SIDE, c0:c0 + SIDE]
    e_max = float(whole.max())
    window = optics_window(cut, system)
    assert window and want[0].max() > 0.3 * e_max   # the frame cuts the polygon
    fc = system.na / system.wavelength_mm
    de = 4.0 * 1.0 / (2.0 * math.pi**2 * fc * padding_mm(system))
    tol = e_max * 2.0 * (2.0 * de + de * de) + 2e-5 * e_max
    np.testing.assert_allclose(small, want, rtol=0, atol=tol)
    assert tol < 0.03 * e_max
