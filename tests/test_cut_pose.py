"""The pose of a polygon cut by the image border (solver.cut_pose): exact lines, known answers."""

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.cut_pose import cut_pose, reproduces
from solver.forward import returned_polygon
from solver.imagefit.frame_cut import frame_cut
from solver.imagefit.lines import lines_of_polygon
from solver.invert import LineFeatures, invert_lines
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid

#: Pose 19 of benchmarks/bench_lsq_rendered_offaxis.py (--frames cut): l = 3 mm, the apex
#: 0.088 mm off the axis, a 256^2 frame of 0.03 mm pixels whose bottom border leaves three
#: of the parallelogram's lines in the frame.
CUBE = CubeCorner(3.0)
R19 = rotation_matrix(*np.deg2rad((120.07980915, 34.04184245, -5.17014429)))
T19 = np.array([-0.03109915219112425, -0.08278316140283834])
GRID19 = PixelGrid(256, 256, 0.03, -0.39, 3.75)


def _shown_lines():
    ang, off = lines_of_polygon(returned_polygon(R19, CUBE, T19).vertices)
    cut = frame_cut(ang, off, GRID19, 5 * GRID19.pixel_mm)
    return ang[cut.visible], off[cut.visible]


def test_three_exact_lines_are_fitted_by_a_wrong_pose_that_does_not_reproduce_them():
    # Six numbers for five unknowns: the plain free-apex inversion of the three exact lines
    # converges to a pose 81 deg off (its residual is zero to round-off); its forward polygon
    # does not show those lines in the frame, the true pose's does.
    ang, off = _shown_lines()
    assert len(ang) == 3
    feats = LineFeatures.from_arrays(ang[None], off[None], None, None)
    r = invert_lines(feats, CUBE, None, scale_mm=0.03, partial=True, apex_max_mm=0.1)
    assert bool(r.ok[0]) and np.rad2deg(geodesic_error(R19, r.R[0])) > 45.0
    assert not reproduces(r.R[0], r.t_xy[0], ang, off, CUBE, GRID19)
    assert reproduces(R19, T19, ang, off, CUBE, GRID19)
    # cut_pose keeps only a pose that reproduces them: the true one, to round-off.
    best = cut_pose(feats, CUBE, GRID19, (None,), 0.1)
    assert geodesic_error(R19, best.R[0]) < 1e-9
    np.testing.assert_allclose(best.t_xy[0], T19, atol=1e-9)


def test_reproduces_refuses_a_pose_that_shows_an_unmeasured_long_edge():
    # The whole parallelogram in a large frame: all four lines show. Given only three of them,
    # the true pose shows a long fourth edge that was not measured: refused. Given all four:
    # accepted; one of them moved by 5 px (past the 3 px tolerance): refused.
    big = PixelGrid(512, 512, 0.03, *returned_polygon(R19, CUBE, T19).vertices.mean(0))
    ang, off = lines_of_polygon(returned_polygon(R19, CUBE, T19).vertices)
    assert frame_cut(ang, off, big, 0.0) is None
    assert reproduces(R19, T19, ang, off, CUBE, big)
    assert not reproduces(R19, T19, ang[:3], off[:3], CUBE, big)
    moved = off.copy()
    moved[0] += 5 * big.pixel_mm
    assert not reproduces(R19, T19, ang, moved, CUBE, big)
