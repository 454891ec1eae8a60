"""The source-side depth of a tilted face (the slope term of solver.imagefit.defocus).

Reference: the same polygon cut into thin strips along the face's iso-depth lines, every strip
imaged exactly (analytic transform) through the OTF of its own centre depth
(``OpticalModel(strips=...)``): a direct per-point (source-side) defocus computation, the
physics of the renderer, with a midpoint-rule error ``(g dz)^2 / 24`` in depth per strip
(``dz`` = 0.02 mm: nothing at this scale). The model blends whole-polygon images at the depth
nodes on the image side, plus the first-order slope term.
"""

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.imagefit.defocus import face_defocus
from solver.imagefit.lines import lines_of_polygon
from solver.imagefit.model import OpticalModel
from solver.optics import OpticalSystem, apex_exit_world, optics_transfer
from solver.pixel_grid import PixelGrid

CUBE = CubeCorner(l=2.0)
PAD = 32
STRIP_MM = 0.02


def _scene(theta_deg: float, focus_mm: float):
    R = rotation_matrix(*np.deg2rad((35.0, theta_deg, 0.0)))
    system = OpticalSystem(focus_mm=focus_mm)
    B = apex_exit_world(R, CUBE)[:2]
    grid = PixelGrid(96, 96, 0.02, float(B[0]), float(B[1]))
    # A square 1.2 mm wide, turned 20 deg, centred on B: its edges cross the depth gradient
    # at different angles.
    c, s = np.cos(np.deg2rad(20.0)), np.sin(np.deg2rad(20.0))
    sq = 0.6 * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)
    verts = B + sq @ np.array([[c, s], [-s, c]])
    ang, off = lines_of_polygon(verts)
    order = np.argsort(np.mod(ang, 2 * np.pi))
    depth = face_defocus(ang[order], off[order], R, CUBE, system)
    return grid, system, ang[order], off[order], depth, B


def _strips(B, depth, system):
    """Iso-depth strips of STRIP_MM across the polygon (ccw rectangles) and their OTFs."""
    g = depth.gradient()
    e = g / np.hypot(*g)
    p = np.array([-e[1], e[0]])
    out = []
    for u in np.arange(-1.0, 1.0, STRIP_MM):
        a, b = B + u * e, B + (u + STRIP_MM) * e
        rect = np.array([a - 3 * p, b - 3 * p, b + 3 * p, a + 3 * p])
        mid = B + (u + 0.5 * STRIP_MM) * e
        out.append((rect, optics_transfer(system, float(depth.depth(*mid)))))
    return out


@pytest.mark.parametrize("theta_deg, focus_mm", [(45.0, 5.0), (40.0, -4.0)])
def test_slope_term_matches_the_source_side_depth(theta_deg, focus_mm):
    grid, system, ang, off, depth, B = _scene(theta_deg, focus_mm)
    region = (0, 0, grid.width, grid.height)
    model = OpticalModel(grid, region, None, system.cutoff, pad_px=PAD, defocus=depth)
    new = model.unit_image(ang, off)
    ref = OpticalModel(grid, region, None, system.cutoff, pad_px=PAD,
                       strips=_strips(B, depth, system)).unit_image(ang, off)
    model.slope_weights = [0.0 * w for w in model.slope_weights]
    old = model.unit_image(ang, off)  # the image-side blend alone
    rms_new = float(np.sqrt(np.mean((new - ref) ** 2)))
    rms_old = float(np.sqrt(np.mean((old - ref) ** 2)))
    print(f"rms |model - strips|: with the slope term {rms_new:.2e}, without {rms_old:.2e}")
    # Without the term the images differ by the bump of the wider deeper side of every edge,
    # |g| NA-sized (a few 1e-4 of the level at these tilts; measured rms 3.0e-4 and 2.0e-4):
    # the reference must see it.
    assert rms_old > 1e-4, rms_old
    # With it, what is left is the second-order term, ~|g| NA of the first (1-2 %), the depth
    # blend's 1e-5 tolerance and the strips' seams (measured 4.1 % and 4.3 %, the same with
    # strips half as wide): 10 % fails a term of the wrong sign, direction (g . f) or size.
    assert rms_new < 0.1 * rms_old, (rms_new, rms_old)

def test_slope_term_vanishes_without_tilt():
    # theta = 0: the depth gradient is zero, the term's transfer must vanish identically.
    grid, system, ang, off, depth, _ = _scene(0.0, 5.0)
    tf = depth.slope_transfer(25.0)
    f = np.linspace(0.0, system.cutoff, 17)
    assert np.all(tf(f, 0.5 * f) == 0.0)
