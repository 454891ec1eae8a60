"""The whole-polygon optical fit of a polygon cut by the image border (solver.imagefit.frame_cut).

Reference images: the independent diffraction route (tests._imagefit_images) of the WHOLE
polygon on a large frame, cropped to a frame whose border cuts it: the crop holds the light
blurred in from beyond its border, as a real camera's pixels do.
"""

import numpy as np
import pytest
from scipy import stats

from solver.errors import SolverError
from solver.imagefit.fit import measure_polygon_optics
from solver.imagefit.frame_cut import frame_cut, near_edges
from solver.imagefit.lines import lines_of_polygon
from solver.imagefit.model import OpticalModel
from solver.imagefit.start import CutByFrame, initial_lines
from solver.optics import OpticalSystem
from solver.optics.edge import esf_exact
from solver.pixel_grid import PixelGrid
from tests._imagefit_images import WAVELENGTH_MM, diffraction_image, hexagon, transfer

P_MM = 0.02
NA = 0.0087
A_LEVEL, B_LEVEL = 1000.0, 100.0
#: The large frame (whole hexagon of ~3 mm) and the crop: columns CROP_U0.. of it, whose left
#: border (x = -0.6 mm) cuts the hexagon's left corner off: its two edges lie outside, 0.05 to
#: 0.9 mm past the border, four show.
BIG = PixelGrid(256, 256, P_MM)
CROP_U0 = 98
CROP = PixelGrid(256 - CROP_U0, 256, P_MM, center_x=CROP_U0 / 2 * P_MM)


def _square_lines(half: float):
    v = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    return lines_of_polygon(v)


def test_frame_cut_of_a_square_known_answer():
    # A 2 mm square centred on a 1 mm wide frame (x in [-0.5, 0.5], 0.01 mm pixels, 100 x 300):
    # the left and right sides are outside, the top and bottom show over the frame's 1 mm,
    # and two sides of the border cut the square.
    grid = PixelGrid(100, 300, 0.01)
    ang, off = _square_lines(1.0)
    cut = frame_cut(ang, off, grid, 0.05)
    by_angle = dict(zip(np.round(np.rad2deg(ang)).astype(int), range(4), strict=True))
    assert cut.frame_sides == 2
    for deg, length in ((0, 0.0), (90, 1.0), (180, 0.0), (270, 1.0)):
        i = by_angle[deg]
        assert cut.lengths_mm[i] == pytest.approx(length, abs=1e-12)
        assert cut.visible[i] == (length > 0)
    top = by_angle[90]
    np.testing.assert_allclose(cut.midpoints_mm[top], [0.0, 1.0], atol=1e-12)
    # A square inside the frame is whole: no cut.
    assert frame_cut(*_square_lines(0.4), grid, 0.05) is None
    # A square outside the frame: nothing shows.
    ang_o, off_o = lines_of_polygon(np.array([[2, 2], [3, 2], [3, 3], [2, 3]], float))
    assert frame_cut(ang_o, off_o, grid, 0.05).n_visible == 0


def test_near_edges_marks_pixels_by_their_distance_to_the_segment():
    # A horizontal edge from (-0.2, 0) to (0.2, 0): the pixel centres within 0.05 mm of it,
    # counted by hand on a 0.01 mm grid (centres at +-0.005, +-0.015, ...): rows |y| < 0.05
    # over the segment's 40 columns (10 rows), plus the two round caps.
    grid = PixelGrid(100, 100, 0.01)
    v = np.array([[-0.2, 0.0], [0.2, 0.0]])
    m = near_edges(grid, (0, 0, 100, 100), v, np.array([False, True]), 0.05).reshape(100, 100)
    xs, ys = grid.pixel_centers()
    X, Y = np.meshgrid(xs, ys)
    d = np.hypot(np.maximum(np.abs(X) - 0.2, 0.0), Y)
    np.testing.assert_array_equal(m, d <= 0.05)


def test_the_clipped_model_equals_the_crop_of_the_whole_image():
    # OpticalModel(clip=True) models the part of the polygon inside its periodic window; the
    # light beyond the window's side (``pad`` pixels past the crop's border) is missing, and
    # its periodic copy adds a like amount: at most twice the edge spread's tail at that
    # distance, 1 - ESF(pad p), for a border crossing the polygon. The reference is the
    # independent route on the large frame (every part of the polygon), cropped.
    # The crop: the big frame's right half (x >= 0); the hexagon reaches 1.46 mm past its
    # left border, the window 0.48 mm: unclipped, that part's periodic copy would land in
    # the crop's right 0.5 mm.
    v = hexagon(1.5)
    crop = PixelGrid(128, 256, P_MM, center_x=64 * P_MM)
    big = diffraction_image(v, BIG, NA)[:, 128:]
    tf, fc = transfer(NA, False)
    pad = 24
    model = OpticalModel(crop, (0, 0, crop.width, crop.height), tf, fc, pad_px=pad, clip=True)
    ang, off = lines_of_polygon(v)
    S = model.unit_image(ang, off)
    tail = 1.0 - float(esf_exact(pad * P_MM, OpticalSystem(na=NA,
                                                           wavelength_nm=WAVELENGTH_MM * 1e6)))
    err = np.max(np.abs(S - big))
    print(f"clipped model vs crop: {err:.2e} (tail at {pad} px: {tail:.2e})")
    assert err < 2.0 * tail + 2e-5  # + the reference route's own aliasing floor (2e-5)
    # Without the clip the polygon's copies overlap it in the window: far off.
    plain = OpticalModel(crop, (0, 0, crop.width, crop.height), tf, fc, pad_px=pad)
    assert np.max(np.abs(plain.unit_image(ang, off) - big)) > 0.1


@pytest.fixture(scope="module")
def cut_hexagon():
    v = hexagon(1.5)
    return v, B_LEVEL + A_LEVEL * diffraction_image(v, BIG, NA)[:, CROP_U0:]


def _inside_part(a, b, grid):
    """The part of the segment a -> b inside the frame (two world points)."""
    lo = grid.pixel_to_world(np.array([0.0, grid.height]))
    hi = grid.pixel_to_world(np.array([grid.width, 0.0]))
    t = np.linspace(0.0, 1.0, 20001)[:, None]
    pts = a + t * (b - a)
    ok = np.all((pts >= lo) & (pts <= hi), axis=1)
    return pts[ok][[0, -1]]


def _start(v, level_noise=(1.0, 1.0)):
    ang, off = lines_of_polygon(v)
    return ang, off, A_LEVEL, B_LEVEL, *level_noise


def test_the_start_of_a_cut_image_is_refused_without_a_pose(cut_hexagon):
    # The image alone does not give the lines beyond the border: initial_lines hands the
    # remaining edges' candidates to a caller with a pose (solver.solve.measure_with_optics).
    v, img = cut_hexagon
    with pytest.raises(CutByFrame) as exc:
        initial_lines(img, CROP, transfer(NA, False)[1])
    ang_true, _ = lines_of_polygon(v)
    shown = frame_cut(*lines_of_polygon(v), CROP, 1e-9).visible
    assert shown.sum() == 4
    # Some candidate holds exactly the edges that show, each within a degree (the hull's
    # finest simplifications also keep short pieces of the blurred corners at the border).
    def matches(ang):
        d = np.abs(np.angle(np.exp(1j * (ang[:, None] - ang_true[shown][None, :]))))
        return len(ang) == 4 and np.all(np.min(d, axis=1) < np.deg2rad(1.0))
    assert any(matches(ang) for ang, _ in exc.value.candidates)


def test_a_cut_polygon_noise_free_lines_are_the_true_ones(cut_hexagon):
    # Started 0.5 px and 0.3 deg off, the fit of the cut frame returns the lines the frame shows
    # (4 of 6), frame_edges 1, centroid NaN. Floor: the model's missing tail beyond
    # its 128-pixel window (1 - ESF = 4e-4 of the level at 2.6 mm) and the reference route's
    # aliasing (2e-5 of the level) move the lines by well under 1e-3 px.
    v, img = cut_hexagon
    tf, fc = transfer(NA, False)
    ang, off, a, b, s1, s2 = _start(v)
    rng = np.random.default_rng(np.random.SeedSequence(11))
    start = (ang + np.deg2rad(0.3) * rng.standard_normal(6),
             off + 0.5 * P_MM * rng.standard_normal(6), a, b, s1, s2)
    m = measure_polygon_optics(img, CROP, tf, fc, initial=start, noise=(1.0, 1.0))
    cut = frame_cut(ang, off, CROP, 2.0 * 2.0 / fc)
    assert m.frame_edges == 1 and np.all(np.isnan(m.centroid))
    assert m.n_edges == cut.n_visible == 4
    for e in m.edges:
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (ang - e.angle))))))
        assert cut.visible[j]
        # The true edge's ends inside the frame (the fitted line's angle error would be
        # magnified at an end far outside it).
        seg = _inside_part(v[j - 1], v[j], CROP)
        n = np.array([np.cos(e.angle), np.sin(e.angle)])
        assert np.max(np.abs(seg @ n - e.offset)) / P_MM < 1e-3
    assert m.line_cov_full.shape == (2 * m.n_edges, 2 * m.n_edges)


@pytest.mark.slow
def test_a_cut_polygon_lines_scatter_as_their_covariance(cut_hexagon):
    # Twelve noisy draws (read noise 5, shot noise gain 1: var = 25 + (I - b)): the fitted
    # lines' errors against the truth, whitened by the fit's covariance, are chi-square with
    # 2 x (lines shown) = 8 degrees of freedom per draw. The pooled statistic (96 dof) must lie
    # inside its two-sided 99.9 % interval, 57 to 148: a covariance twice too large (the
    # statistic halved, ~48) or too small (doubled, ~192) fails it.
    v, img0 = cut_hexagon
    tf, fc = transfer(NA, False)
    ang_t, off_t = lines_of_polygon(v)
    rng = np.random.default_rng(np.random.SeedSequence(2026))
    chi2, dof = 0.0, 0
    for _ in range(12):
        img = img0 + rng.standard_normal(img0.shape) * np.sqrt(25.0 + (img0 - B_LEVEL))
        m = measure_polygon_optics(img, CROP, tf, fc, initial=_start(v, (5.0, 33.0)),
                                   noise=(5.0, 1.0))
        err = []
        for e in m.edges:
            j = int(np.argmin(np.abs(np.angle(np.exp(1j * (ang_t - e.angle))))))
            err += [float(np.angle(np.exp(1j * (e.angle - ang_t[j])))), e.offset - off_t[j]]
        err = np.array(err)
        chi2 += float(err @ np.linalg.solve(m.line_cov_full, err))
        dof += err.size
    lo, hi = stats.chi2.ppf([5e-4, 1 - 5e-4], dof)
    print(f"cut polygon: chi2 {chi2:.1f} on {dof} dof (99.9 % interval {lo:.1f}..{hi:.1f})")
    assert lo < chi2 < hi


def test_a_frame_showing_two_edges_is_refused():
    # The border leaves only two of the square's lines long enough to fit: a one-line error.
    grid = PixelGrid(64, 64, P_MM, center_x=0.7, center_y=0.7)
    v = np.array([[-0.6, -0.6], [0.6, -0.6], [0.6, 0.6], [-0.6, 0.6]]) + [0.1, 0.1]
    img = B_LEVEL + A_LEVEL * diffraction_image(v, grid, NA)
    tf, fc = transfer(NA, False)
    ang, off = lines_of_polygon(v)
    with pytest.raises(SolverError, match="2 of its 4 edges show"):
        measure_polygon_optics(img, grid, tf, fc, initial=(ang, off, A_LEVEL, B_LEVEL, 1.0, 1.0))


@pytest.mark.slow
def test_a_cut_frame_solves_through_the_optics_within_its_bound():
    # End to end (solver.solve.solve_array, free apex): the solver's model image of the WHOLE
    # polygon with its first ghost (no defocus) on a frame that holds it, cropped so that the
    # bottom border cuts 30 % of the polygon off, with read (5 e-) and shot noise. The start
    # comes from the remaining edges' pose; the record names the cut. Its error must be
    # within 4 of the Cramér-Rao bound of the cut frame through the same optics (the bound
    # of one draw: a 3-dof error exceeds 4 sigma with probability 2e-3), and the apex within
    # 4 of its own sigma.
    from solver.conventions import rotation_matrix
    from solver.crb import fisher_bound
    from solver.crb_optics import optics_image_jacobian
    from solver.cube_corner import CubeCorner
    from solver.forward import returned_polygon
    from solver.imagefit.ghost import first_ghost
    from solver.imagefit.model import model_image
    from solver.metrics import geodesic_error
    from solver.optics import optics_transfer
    from solver.solve import SolveOptions, solve_array

    cube = CubeCorner(l=2.0)
    R = rotation_matrix(*np.deg2rad((126.6, 23.9, 6.8)))
    t = np.array([0.02, -0.05])
    v = returned_polygon(R, cube, t).vertices
    system = OpticalSystem(defocus=False)
    c = 0.5 * (v.min(0) + v.max(0))
    big = PixelGrid(192, 192, P_MM, float(c[0]), float(c[1]))
    gh = first_ghost(R, cube)
    unit = model_image(v, big, optics_transfer(system), system.cutoff, ghost_shift=gh.shift,
                       ghost=gh.level)
    rows = int(round(0.3 * (v[:, 1].max() - v[:, 1].min()) / P_MM))
    y0 = (v[:, 1].min() - c[1]) / P_MM  # the polygon's lowest row, from the frame's centre
    keep = 96 + int(round(-y0)) - rows  # rows of the big frame kept (top down)
    crop = PixelGrid(192, keep, P_MM, float(c[0]), float(c[1] + (192 - keep) / 2 * P_MM))
    rng = np.random.default_rng(np.random.SeedSequence(7))
    clean = B_LEVEL + A_LEVEL * unit[:keep]
    img = clean + rng.standard_normal(clean.shape) * np.sqrt(25.0 + A_LEVEL * unit[:keep])
    opts = SolveOptions(P_MM, crop.center_x, crop.center_y, cube, optics=system)
    rec = solve_array(img, opts)
    assert rec["status"] == "ok", rec
    assert "cut by the image border" in rec["note"], rec["note"]
    jac = optics_image_jacobian(R, crop, cube, system, t_xy=t, translation=True)
    crb = fisher_bound(jac, A_LEVEL, read_e=5.0, free_translation=True)
    err = geodesic_error(R, np.array(rec["rotation"]))
    print(f"cut frame through the optics: {err / crb.geodesic_rms:.2f} x the bound, "
          f"{rec['edges_used']} edges")
    assert err < 4.0 * crb.geodesic_rms
    z = (np.array(rec["apex_mm"]) - t) / np.array(rec["apex_sigma_mm"])
    assert np.all(np.abs(z) < 4.0), z
