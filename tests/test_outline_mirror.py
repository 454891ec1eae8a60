"""The tilt sign's mirror pose of a cut corner (solver.outline.solve): through the optics the
reported pose is the one fitted, not the other pose's fit mapped across.

A round cut's outline is the same at ``(phi, theta, gamma)`` and at its mirror ``(phi + 180,
theta, gamma + 60)`` with another apex (:func:`solver.outline.solve.mirror_apex`); the record
reports the one with the smaller apex offset. Through the optics the two images differ: the
first ghost ``g (H ∩ (H + s))`` lies on the other side of the region (``s`` reverses with the
tilt). The image here is the outline's own optics model (:mod:`solver.outline.optics`, ghost
and defocus in it) at the true pose, so the fit's only error is its convergence.
"""

from __future__ import annotations

import numpy as np

from solver.conventions import angles_from_rotation, rotation_matrix
from solver.crb_cut import crb_cut
from solver.cube_corner import CubeCorner
from solver.optics import OpticalSystem
from solver.outline.fit import outline_image
from solver.outline.model import pose_rotation
from solver.outline.optics import OpticsFrame
from solver.outline.solve import fit_image, mirror_apex, reported_start
from solver.pixel_grid import PixelGrid
from solver.solve import SolveOptions, solve_array

ROUND = CubeCorner(2.0, cut="round", diameter_mm=2.0)
GRID = PixelGrid(128, 128, 0.02)
POSE_DEG = (20.0, 10.0, 7.0)
#: |t| = 0.094 mm: issue 12's apex offsets up to 0.1 mm.
T_XY = np.array([0.08, -0.05])
SYSTEM = OpticalSystem()  # the render's default: incoherent, NA sin 0.5 deg, defocus
A_LEVEL, B_LEVEL = 0.9, 0.003
BRIGHT_E, READ_E, GAIN = 1.0e4, 5.0, 3.0
#: The noise-free model image's apex error, in bounds: what the fit's convergence leaves
#: (steps below 1e-8 l = 2e-8 mm, 1e-3 of the bound's 2.1e-5 mm) far under it. The mirror
#: pose's fit mapped across was 2.1 bounds off (4.5e-5 mm, x) before the optics' fit started
#: at the reported pose.
APEX_BOUNDS = 0.05


def _params(R, t) -> np.ndarray:
    """``(x, y, gamma, t_x, t_y)`` of a pose."""
    phi, theta, gamma = angles_from_rotation(R)
    return np.array([theta * np.cos(phi), theta * np.sin(phi), gamma, *t])


def test_reported_start_is_the_pose_with_the_smaller_apex_offset():
    # The mirror of the mirror is the pose rolled by 120 deg (the corner's own symmetry), with
    # the same tilt vector and apex: mirror_apex's centroid shifts are exact inverses.
    p = _params(rotation_matrix(*np.deg2rad(POSE_DEG)), T_XY)
    assert np.array_equal(reported_start(p, ROUND), p)
    Rm, tm = mirror_apex(pose_rotation(*p[:3]), ROUND, T_XY)
    assert np.linalg.norm(tm) > 2.0 * np.linalg.norm(T_XY)  # 0.30 mm against 0.094 mm
    back = reported_start(_params(Rm, tm), ROUND)
    assert np.allclose(back[[0, 1, 3, 4]], p[[0, 1, 3, 4]], rtol=0, atol=1e-12)
    roll = np.mod(back[2] - p[2] + np.pi / 3, 2 * np.pi / 3) - np.pi / 3
    assert abs(roll) < 1e-12


def test_off_axis_round_cut_through_the_optics_reports_its_fitted_apex():
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    img = A_LEVEL * OpticsFrame(GRID, ROUND, SYSTEM, R, T_XY).unit_image(R, T_XY) + B_LEVEL
    # The path under test is taken: the geometric fit lands on the mirror side (phi + 180).
    geo, _ = fit_image(img, GRID, SolveOptions(pixel_mm=GRID.pixel_mm, cube=ROUND), 0.0)
    assert np.cos(np.arctan2(geo.params[1], geo.params[0]) - np.deg2rad(POSE_DEG[0])) < -0.99
    assert outline_image(img, GRID).bright > 0.5 * A_LEVEL
    rec = solve_array(img, SolveOptions(pixel_mm=GRID.pixel_mm, cube=ROUND, optics=SYSTEM))
    assert rec["status"] == "ok", rec
    bound = crb_cut(R, GRID, BRIGHT_E, ROUND, read_noise_e=READ_E, quant_step_e=GAIN,
                    t_xy=T_XY, free_translation=True, system=SYSTEM)
    d = np.array(rec["apex_mm"]) - T_XY
    assert np.all(np.abs(d) < APEX_BOUNDS * bound.sigma_t), (d, bound.sigma_t)
    # The angles were right either way (0.02 arcsec, a few thousandths of their bounds).
    err = np.deg2rad([rec["phi_deg"] - POSE_DEG[0], rec["theta_deg"] - POSE_DEG[1]])
    assert np.all(np.abs(err) < APEX_BOUNDS * bound.sigma[:2]), (err, bound.sigma)
