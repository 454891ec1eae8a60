"""Beam cells wider than a pixel (``RenderParams.cell_px``): the optics' supersampled render.

:func:`cornersim.pipeline.optics_grid` renders the returned light ``k x k`` finer with
``cell_px = k``: the level-0 cells are the camera's own (the same rays as the ideal render at
the camera's pitch), and each footprint is splatted with its exact overlap onto the fine pixels
(:mod:`cornersim.render.splat`). Inside a face sequence the footprints tile the image exactly
whatever their size, and edge cells are split along their lines as before, so

* the fine image summed over each camera pixel is the camera's image, to float32 rounding
  (each value ~6e-8 relative; 1e-6 is 8 ulps at level 1, while a lost or doubled leaf moves
  at least 1e-3 of a pixel's power), when corner cells are subdivided as often as the
  camera's (``CORNER_LEVELS_WIDE = CORNER_LEVELS``);
* its edges sit where the exact coverage of the forward model's polygon puts them, within
  the renderer's float32-geometry bound (tests/test_render_fidelity.py), on the fine grid, and
  with the extra corner levels for wide cells no pixel is off by more than the fidelity
  test's bound of the level (without them, measured 1.4e-3 and 2.2e-3 at the two poses).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cornersim.errors import CornersimError
from cornersim.render import RenderParams, render
from tests.render_fixtures import edge_offsets, ideal, render_normalised

#: Edge offset bound, mm: twice the float32-geometry floor of the edges (3.5e-6 mm), the
#: bound tests/test_render_fidelity.py states as 1.5e-4 px at 0.05 mm.
EDGE_BOUND_MM = 7.5e-6
#: Any pixel's error, fraction of the level (tests/test_render_fidelity.py's PIXEL_BOUND).
PIXEL_BOUND = 1e-3
#: Binned fine image against the camera's: float32 rounding (module docstring).
BINNED_TOL = 1e-6


def _camera(pose, **kw) -> RenderParams:
    base = dict(phi_deg=pose[0], theta_deg=pose[1], gamma_deg=pose[2], width=96, height=96,
                pixel_mm=0.2)
    base.update(kw)
    return RenderParams(**base)


def _fine(cam: RenderParams, k: int) -> RenderParams:
    return dataclasses.replace(cam, pixel_mm=cam.pixel_mm / k, width=cam.width * k,
                               height=cam.height * k, cell_px=k)


@pytest.mark.parametrize(("pose", "k", "extra"), [
    ((10.0, 20.0, 0.0), 3, {}),
    ((75.0, 15.0, -30.0), 4, {}),
    ((47.44, 10.25, 17.03), 3, {"spp": 4}),
    ((120.0, 10.0, 20.0), 2, {"beam_radius_mm": 6.0, "beam_center": (1.0, -2.0)}),
])
def test_the_fine_render_summed_over_camera_pixels_is_the_camera_render(monkeypatch, pose, k,
                                                                       extra):
    from cornersim.render import refine

    monkeypatch.setattr(refine, "CORNER_LEVELS_WIDE", refine.CORNER_LEVELS)
    cam = _camera(pose, **extra)
    coarse, _ = render(cam)
    fine, _ = render(_fine(cam, k))
    binned = fine.astype(np.float64).reshape(cam.height, k, cam.width, k).mean(axis=(1, 3))
    assert coarse.max() > 0.5
    assert np.abs(binned - coarse).max() < BINNED_TOL
    assert fine.min() >= 0.0


@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (200.0, 35.0, -40.0)])
def test_wide_cells_put_the_edges_where_the_polygon_is(pose):
    # Camera 0.1 mm, 256 px (the whole polygon in the frame), rendered 3 x finer; the ghost
    # is left out (round_trips 1) so that the image is the primary's coverage alone.
    k = 3
    cam = _camera(pose, width=256, height=256, pixel_mm=0.1, round_trips=1)
    fine = _fine(cam, k)
    img, _ = render_normalised(fine)
    cov, poly, grid = ideal(fine)
    offsets = edge_offsets(img, cov, poly, grid) * fine.pixel_mm
    assert offsets.size >= 3 and np.all(np.abs(offsets) < EDGE_BOUND_MM), offsets
    assert np.abs(img - cov).max() < PIXEL_BOUND


def test_wide_cells_need_the_specular_integrator():
    with pytest.raises(CornersimError, match="cell_px"):
        _camera((10.0, 20.0, 0.0), integrator="path", cell_px=2).validate()
