"""A hexagon's short edges hidden by the dark bands, completed from the band lines
(:mod:`solver.edge_lines.hidden_edges`), so that the seed's methods (``--method paper`` and
``edge-lines --lines polygon``) solve the images where the bands cross the short edges.

Poses: 9 and 17 of benchmarks/bench_edge_lines_rendered.py (l = 12.1 mm, chamfer 0.1 mm,
the entrance face's border 0.1 mm, 0.03 mm pixels): their short edges are 21.5 px long and a
band crosses each near its middle, so every column of their pixel bands meets the band and
the measurement keeps four edges. Images: the exact coverage of the polygon less the bands
(:func:`solver.edge_lines.band_image.chamfered_coverage`), noise-free, 12-bit levels.
"""

import numpy as np
import pytest

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import chamfered_coverage
from solver.edge_lines.hidden_edges import complete_hexagon
from solver.errors import SolverError
from solver.forward import returned_polygon, returned_polygon_batch
from solver.forward_lines import dark_lines
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.solve import SolveOptions, solve_array

PIXEL_MM = 0.03
CUBE = CubeCorner(l=12.1, chamfer_mm=0.1, entrance_chamfer_mm=0.1)
HIDDEN_DEG = ([116.16, 27.99, -30.21], [179.27, 34.45, -54.24])  # benchmark poses 9, 17
#: A 42-px short pair whose outline the band splits (7 contour edges), so that one edge of
#: the pair has no fit and the pair is dropped: not the columns alone hide a short pair.
SPLIT_DEG = [26.04319879765169, 28.85180341593297, 22.034769600363404]
PARALLELOGRAM_DEG = [116.16, 30.5, -30.21]  # pose 9 tilted past the hexagon's end (29.7 deg)
ARCSEC = np.pi / 180 / 3600


def _lines(angles_deg, cube=CUBE):
    """The six bordered lines (sorted by normal azimuth), which are edges, the centroid and
    the bands' centre lines."""
    R = rotation_matrix(*np.deg2rad(angles_deg))
    b = returned_polygon_batch(R, cube.l, cube.n, cube=cube)
    a = np.mod(b.line_angle[0], 2 * np.pi)
    o = np.argsort(a)
    bands = dark_lines(R, cube)
    return (a[o], b.line_offset[0][o], b.active[0][o], b.centroid[0],
            np.array([d.normal_angle for d in bands]), np.array([d.offset for d in bands]))


def _complete(angles_deg, drop, cube=CUBE, covs=None, band_covs=None):
    a, o, _, c, ba, bo = _lines(angles_deg, cube)
    keep = [i for i in range(6) if i not in drop]
    covs = np.tile(np.eye(2) * 1e-10, (4, 1, 1)) if covs is None else covs
    band_covs = np.tile(np.eye(3) * 1e-10, (3, 1, 1)) if band_covs is None else band_covs
    return a, o, complete_hexagon(a[keep], o[keep], covs, c, ba, bo, band_covs, cube, PIXEL_MM)


def _shortest_pair(angles_deg, cube=CUBE):
    """Indices (sorted) and lengths (pixels) of the hexagon's two shortest edges."""
    R = rotation_matrix(*np.deg2rad(angles_deg))
    b = returned_polygon_batch(R, cube.l, cube.n, cube=cube)
    o = np.argsort(np.mod(b.line_angle[0], 2 * np.pi))
    v = b.vertices[0][o]
    length = np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1) / PIXEL_MM
    pair = sorted(int(i) for i in np.argsort(length)[:2])
    return pair, length[pair]


@pytest.mark.parametrize("angles", HIDDEN_DEG)
@pytest.mark.parametrize("border", [0.1, 0.0])
def test_completion_of_exact_lines_is_exact(angles, border):
    # The construction is exact geometry (the bands' lines pass through the triangles'
    # vertices, the border moved out and back): the hidden pair comes back to rounding.
    cube = CubeCorner(l=12.1, chamfer_mm=0.1, entrance_chamfer_mm=border)
    drop, lengths = _shortest_pair(angles, cube)
    a, o, h = _complete(angles, drop, cube)
    assert sorted(h.completed) == drop
    assert np.max(np.abs(np.angle(np.exp(1j * (h.angles - a))))) < 1e-12
    assert np.max(np.abs(h.offsets - o)) < 1e-12  # mm
    assert np.allclose(np.sort(h.lengths_px), np.sort(lengths), rtol=0, atol=1e-9)
    assert np.all(lengths < 26)  # the short edges (21.5 px bordered, 25.2 px unbordered)


def test_completed_covariance_is_the_spread_of_completions():
    # First-order propagation against 200 completions of perturbed lines (edges: 1e-4 rad,
    # 1e-3 mm; bands: 1e-4 rad, 1e-3 mm, the fits' order on renders): the sample variance of
    # 200 draws is within 3 x sqrt(2 / 200) = 30 % of the true one.
    angles = HIDDEN_DEG[0]
    drop, _ = _shortest_pair(angles)
    a, o, _, c, ba, bo = _lines(angles)
    keep = [i for i in range(6) if i not in drop]
    covs = np.tile(np.diag([1e-8, 1e-6]), (4, 1, 1))
    band_covs = np.tile(np.diag([1e-8, 1e-6, 1e-8]), (3, 1, 1))
    h = complete_hexagon(a[keep], o[keep], covs, c, ba, bo, band_covs, CUBE, PIXEL_MM)
    rng = np.random.default_rng(np.random.SeedSequence(1217))
    draws = []
    for _ in range(200):
        da = rng.normal(0, 1e-4, 4)
        do = rng.normal(0, 1e-3, 4)
        dba, dbo = rng.normal(0, 1e-4, 3), rng.normal(0, 1e-3, 3)
        g = complete_hexagon(a[keep] + da, o[keep] + do, covs, c, ba + dba, bo + dbo,
                             band_covs, CUBE, PIXEL_MM)
        draws.append([g.angles[k] for k in h.completed] + [g.offsets[k] for k in h.completed])
    var = np.var(np.array(draws), axis=0, ddof=1)
    want = np.array([h.covs[k][0, 0] for k in h.completed]
                    + [h.covs[k][1, 1] for k in h.completed])
    assert np.all(np.abs(var / want - 1) < 0.30), var / want


def test_a_true_parallelogram_is_refused():
    # Tilted past the hexagon's end, the polygon has four edges and no hidden ones: the
    # completed lines do not cut it.
    a, o, active, c, ba, bo = _lines(PARALLELOGRAM_DEG)
    keep = np.flatnonzero(active)
    assert len(keep) == 4
    with pytest.raises(SolverError, match="parallelogram"):
        complete_hexagon(a[keep], o[keep], np.tile(np.eye(2) * 1e-10, (4, 1, 1)), c, ba, bo,
                         np.tile(np.eye(3) * 1e-10, (3, 1, 1)), CUBE, PIXEL_MM)


def test_a_long_pair_missing_is_refused():
    # The bands hide only the shortest pair; with a long pair missing instead (not what the
    # bands do), the completion comes back longer than the measured short edges: refused.
    a, o, _, c, ba, bo = _lines(HIDDEN_DEG[0])
    short, _ = _shortest_pair(HIDDEN_DEG[0])
    long_pair = [(short[0] + 1) % 6, (short[0] + 4) % 6]
    keep = [i for i in range(6) if i not in long_pair]
    with pytest.raises(SolverError, match="not shorter than the measured"):
        complete_hexagon(a[keep], o[keep], np.tile(np.eye(2) * 1e-10, (4, 1, 1)), c, ba, bo,
                         np.tile(np.eye(3) * 1e-10, (3, 1, 1)), CUBE, PIXEL_MM)


def _image(angles_deg):
    R = rotation_matrix(*np.deg2rad(angles_deg))
    poly = returned_polygon(R, CUBE)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    c = np.round((lo + hi) / 2.0 / PIXEL_MM) * PIXEL_MM
    W = int(np.ceil((hi[0] - lo[0]) / PIXEL_MM)) + 40
    H = int(np.ceil((hi[1] - lo[1]) / PIXEL_MM)) + 40
    grid = PixelGrid(W, H, PIXEL_MM, float(c[0]), float(c[1]))
    img = np.rint(64 + 3000 * chamfered_coverage(R, CUBE, grid)).astype(np.uint16)
    return R, grid, img


# Noise-free floors: the seed's bisection stops at 1 arcsec brackets, which leaves at most
# 0.53" of pose error on the exact lines of 1717 random hexagons (theta 5-40 deg); the edge
# and band fits on exact coverage are within 1e-7 rad of their lines here (lsq's pose is
# 0.003" off), which the construction's gain at these poses (< 4" per microradian, docs/solver.md)
# keeps under 0.4".
FLOOR_ARCSEC = {"paper": 0.53 + 0.3, "edge-lines": 0.4}


@pytest.mark.parametrize("angles", [*HIDDEN_DEG, SPLIT_DEG])
@pytest.mark.parametrize("method", ["paper", "edge-lines"])
def test_seed_methods_solve_hexagons_whose_short_edges_the_bands_hide(angles, method):
    R, grid, img = _image(angles)
    opts = SolveOptions(pixel_mm=PIXEL_MM, center_x=grid.center_x, center_y=grid.center_y,
                        cube=CUBE, method=method, lines="polygon")
    r = solve_array(img, opts)
    assert r["status"] == "ok", r["error"]
    assert "hidden by the dark bands" in r["note"]
    assert r["edges_used"] == 4
    assert geodesic_error(R, np.array(r["rotation"])) < FLOOR_ARCSEC[method] * ARCSEC


@pytest.mark.parametrize("method", ["paper", "edge-lines"])
def test_seed_methods_still_refuse_a_true_parallelogram(method):
    _, grid, img = _image(PARALLELOGRAM_DEG)
    opts = SolveOptions(pixel_mm=PIXEL_MM, center_x=grid.center_x, center_y=grid.center_y,
                        cube=CUBE, method=method, lines="polygon")
    r = solve_array(img, opts)
    assert r["status"] == "error"
    assert "parallelogram" in r["error"]
