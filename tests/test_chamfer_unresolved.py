"""A chamfered hexagon through the optics whose short pair the optics do not resolve: the pair
is marked unresolved (:func:`solver.edge_lines.band_light._flag_unresolved`) and, for the
seed's methods, completed from the band lines
(:func:`solver.edge_lines.hidden_edges.complete_measurement`).

Pose: 6 of ``benchmarks/bench_edge_lines_rendered.py --optics diffraction --l 4 --pixel-size
0.02``, (294.1, 28.5, 34.9) deg, l = 4 mm, chamfer and entrance border 0.1 mm: its short
edges are 6.2 px long, under the fit's 7.3 px (2 lambda / NA at NA = sin 0.5 deg, 632.8 nm),
and a band crosses each. On its render the optical fit kept the pair as free lines, 16 deg
off and 8.0 px long at 0.42 px standard error, and every method refused the image as a
misfit. The measurements here are the forward model's exact lines (no image).
"""

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_light import _flag_unresolved
from solver.edge_lines.bands import BandFit, BandMeasurement
from solver.edge_lines.hidden_edges import complete_measurement
from solver.forward import returned_polygon, returned_polygon_batch
from solver.forward_lines import dark_lines
from solver.imagefit.result import OpticsPolygonMeasurement, _centroid
from solver.measure.measurement import EdgeFit, _vertices
from solver.optics import OpticalSystem
from solver.pixel_grid import PixelGrid

CUBE = CubeCorner(l=4.0, chamfer_mm=0.1, entrance_chamfer_mm=0.1)
POSE_6_DEG = (294.12, 28.54, 34.89)
PIXEL_MM = 0.02
SYSTEM = OpticalSystem(na=float(np.sin(np.deg2rad(0.5))), wavelength_nm=632.8)


def _measurement(R, swing_deg=0.0, resolved=None):
    """The six exact bordered lines as an optical fit's measurement, the short pair turned by
    ``swing_deg`` about its midpoints (as the fit's free lines came out), with the bands."""
    b = returned_polygon_batch(R, CUBE.l, CUBE.n, cube=CUBE)
    a = np.mod(b.line_angle[0], 2 * np.pi)
    order = np.argsort(a)
    a, o = a[order], b.line_offset[0][order]
    v = _vertices(a, o)
    lengths = np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1)
    short = int(np.argmin(lengths[:3] + lengths[3:]))
    for i in (short, short + 3):  # turn the line about the edge's midpoint
        mid = 0.5 * (v[i] + v[i - 1])
        a[i] += np.deg2rad(swing_deg)
        o[i] = np.cos(a[i]) * mid[0] + np.sin(a[i]) * mid[1]
    cov = np.diag([1e-10, 1e-12])
    edges = [EdgeFit(float(a[i]), float(o[i]), cov, np.zeros(2), 10.0, 10, 1.0)
             for i in range(6)]
    bands = [BandFit(float(np.mod(d.normal_angle, np.pi)),
                     float(d.offset if d.normal_angle < np.pi else -d.offset), d.half_width,
                     np.diag([1e-12, 1e-12, 1e-12]), 1.0, 1.0, 100, 1.0)
             for d in dark_lines(R, CUBE)]
    bm = BandMeasurement(sorted(bands, key=lambda x: x.angle), np.zeros(2), np.zeros((3, 2)),
                         PixelGrid(10, 10, PIXEL_MM), 0.0, 1.0, 0.0)
    m = OpticsPolygonMeasurement(
        edges=edges, vertices=_vertices(a, o), centroid=_centroid(a, o), bright=1.0, dark=0.0,
        noise_bright=0.01, noise_dark=0.01, line_cov_full=np.eye(12), chi2=1.0, dof=1,
        iterations=1, region=(0, 0, 10, 10), resolved=resolved or (True,) * 6, bands=bm)
    return m, short, b


def test_a_short_pair_the_fit_lengthened_is_marked_unresolved_by_the_pose_polygon():
    R = rotation_matrix(*np.deg2rad(POSE_6_DEG))
    m, short, _ = _measurement(R, swing_deg=-30.0)
    lengths = np.linalg.norm(m.vertices - np.roll(m.vertices, 1, axis=0), axis=1) / PIXEL_MM
    limit = 2.0 * 2.0 / SYSTEM.cutoff / PIXEL_MM  # 7.25 px
    # The pair turned 30 deg about its midpoints is 8.6 px long, over the limit (the
    # render's: 16 deg off and 8.0 px long, its lines moved out too)...
    assert lengths[short] > limit
    assert _flag_unresolved(m, SYSTEM, PIXEL_MM) is m
    # ... but the pose's own polygon (6.2 px) tells it: the pair is marked, nothing else.
    flagged = _flag_unresolved(m, SYSTEM, PIXEL_MM, returned_polygon(R, CUBE).vertices)
    assert flagged.resolved == tuple(i not in (short, short + 3) for i in range(6))


def test_a_resolved_hexagon_is_left_alone():
    # theta 15 deg: every edge of the hexagon is tens of pixels long.
    R = rotation_matrix(*np.deg2rad((294.12, 15.0, 34.89)))
    m, _, _ = _measurement(R)
    assert _flag_unresolved(m, SYSTEM, PIXEL_MM, returned_polygon(R, CUBE).vertices) is m


def test_an_unresolved_pair_is_completed_from_the_band_lines():
    # The free short lines 30 deg off and marked unresolved: the completion rebuilds them
    # from the four resolved edges and the bands, exactly on exact lines (the completion's
    # construction is exact to 1e-12 on forward-model lines, tests/test_edge_lines_hidden.py).
    R = rotation_matrix(*np.deg2rad(POSE_6_DEG))
    _, short, _ = _measurement(R)
    m, _, b = _measurement(R, swing_deg=-30.0,
                           resolved=tuple(i not in (short, short + 3) for i in range(6)))
    m6, note = complete_measurement(m, CUBE, PIXEL_MM)
    assert "not resolved by the optics" in note
    a = np.mod(b.line_angle[0], 2 * np.pi)
    order = np.argsort(a)
    d_ang = np.angle(np.exp(1j * (m6.line_angles - a[order])))
    assert np.max(np.abs(d_ang)) < 1e-9
    assert np.max(np.abs(m6.line_offsets - b.line_offset[0][order])) < 1e-9
