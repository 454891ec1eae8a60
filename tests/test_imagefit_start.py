"""Start and robustness of the optical fit: parallelogram starts and outlier pixels."""

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.fit import measure_polygon_optics
from solver.imagefit.lines import lines_of_polygon
from solver.imagefit.model import model_image
from solver.metrics import geodesic_error
from solver.optics import OpticalSystem, optics_transfer
from solver.pixel_grid import PixelGrid
from solver.solve import _start_pose


def test_a_parallelogram_with_cut_corners_gives_its_pose():
    # A threshold hull of a parallelogram cuts its acute corners into two short edges (12.6 px
    # of 943 px at (100, 35, -20) deg for l = 12.1 mm): those six lines do not invert, the
    # four others do.
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad((100.0, 35.0, -20.0)))
    v = returned_polygon(R, cube).vertices
    assert len(v) == 4
    ang, off = lines_of_polygon(v)
    nrm = np.stack([np.cos(ang), np.sin(ang)], -1)
    # Cut the two vertices with the sharper angle by 0.25 mm.
    turn = np.mod(np.diff(np.concatenate([ang, ang[:1]])), 2 * np.pi)
    sharp = int(np.argmax(turn))  # vertex between line sharp and sharp + 1
    extra_a, extra_o = [], []
    for j in (sharp, (sharp + 2) % 4):
        bis = nrm[j] + nrm[(j + 1) % 4]
        bis /= np.linalg.norm(bis)
        extra_a.append(np.arctan2(bis[1], bis[0]))
        extra_o.append(float(bis @ v[j]) - 0.25)
    a6 = np.concatenate([ang, extra_a])
    o6 = np.concatenate([off, extra_o])
    pose = _start_pose(a6, o6, cube)
    assert pose is not None
    # Exact lines: the pose is exact to the inversion's tolerance.
    assert float(geodesic_error(R, pose[0])) < 1e-8
    assert returned_polygon(pose[0], cube, pose[1]).n_edges == 4



def test_spurious_near_copies_of_the_long_edges_are_left_out():
    # Light beyond an acute corner (a second round trip, docs/optics.md) bends the threshold
    # hull: the initial lines of the noise-free render at (100, 35, -20) deg, l = 12.1 mm,
    # defocus on (1536^2 px of 0.02 mm) are the four true ones plus two near-copies of the
    # long edges (0 and 180 deg, 10 deg off) that hold most of the boundary, while the true
    # long edges keep 0.05 mm each. The shortest pair is then the true one; the start must
    # find the pair whose four remaining lines fit.
    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad((100.0, 35.0, -20.0)))
    a6 = np.deg2rad([190.0113, 180.0, 254.6892, 10.0113, 0.0, 74.6892])
    o6 = np.array([8.5448, 8.9284, 1.0323, 8.5459, 7.9316, 6.2216])
    pose = _start_pose(a6, o6, cube)
    assert pose is not None
    # The four true lines are ~0.01 mm off (a blurred threshold hull; 0.06 deg measured): a
    # start within 0.2 deg (depths then move by l * 3.5e-3 = 0.04 mm, a hundredth of the
    # depth of focus), not the ~10 deg a spurious line would bring.
    err = float(np.rad2deg(geodesic_error(R, pose[0])))
    assert err < 0.2, err
    assert returned_polygon(pose[0], cube, pose[1]).n_edges == 4

def test_outlier_pixels_are_left_out():
    # Light the model does not hold (a bright spot at a vertex, as the renderer's higher-order
    # paths make at acute corners) would bend the lines; the fit leaves it out and refits.
    cube = CubeCorner(l=2.0)
    R = rotation_matrix(*np.deg2rad((30.0, 8.0, 10.0)))
    v = returned_polygon(R, cube).vertices
    c = v.mean(0)
    grid = PixelGrid(176, 168, 0.02, float(c[0]), float(c[1]))
    system = OpticalSystem(defocus=False)
    tf = optics_transfer(system)
    img = 100.0 + 1000.0 * model_image(v, grid, tf, system.cutoff, pad_px=64)
    clean = measure_polygon_optics(img, grid, tf, system.cutoff, pad_px=64, noise=(1.0, 0.0))
    uv = grid.world_to_pixel(v[:1])[0]
    u, w = int(uv[0]), int(uv[1])
    spot = img.copy()
    spot[w - 2:w + 1, u - 2:u + 1] += 800.0  # 0.8 of the level over 3 x 3 pixels
    m = measure_polygon_optics(spot, grid, tf, system.cutoff, pad_px=64, noise=(1.0, 0.0))
    d = np.abs(np.concatenate([m.line_offsets - clean.line_offsets,
                               (m.line_angles - clean.line_angles) * 1.5]))
    # The spot's blurred light beyond the 4 px exclusion radius: its PSF tail at 4 px is
    # ~1e-3 of its peak (Airy tail 4 / (pi v^3)), so the lines move by < 1e-3 px.
    assert np.max(d) / grid.pixel_mm < 1e-3, np.max(d) / grid.pixel_mm


def _unevenly_blurred_parallelogram(a1_deg: float, sigma_far_px: float) -> np.ndarray:
    """A parallelogram (normals a1 and 162.17 deg, half-widths 60 and 100 px) on 256^2 px,
    blurred by 0.7 px on one side and ``sigma_far_px`` on the other, as defocus across a
    tilted face blurs one acute corner more than the other."""
    from scipy.ndimage import gaussian_filter

    n, ss = 256, 8
    y, x = (np.mgrid[0:n * ss, 0:n * ss] + 0.5) / ss - n / 2
    n1, n2 = np.deg2rad(a1_deg), np.deg2rad(162.17)
    inside = ((np.abs(x * np.cos(n1) + y * np.sin(n1)) < 60.0)
              & (np.abs(x * np.cos(n2) + y * np.sin(n2)) < 100.0))
    img = inside.reshape(n, ss, n, ss).mean((1, 3))
    yy, xx = np.mgrid[0:n, 0:n] - n / 2
    w = np.clip(0.5 + (xx * np.cos(n1 + 1.2) + yy * np.sin(n1 + 1.2)) / n, 0.0, 1.0)
    return w * gaussian_filter(img, 0.7) + (1.0 - w) * gaussian_filter(img, sigma_far_px)


def test_the_start_polygon_of_an_unevenly_blurred_parallelogram_is_point_symmetric():
    # The first simplification of the hull with at most 6 corners used to be taken as it was:
    # on these images it had 5 corners (refused: "not a 4- or 6-sided polygon") or 6 whose
    # cut-corner edges are not opposite (a start from which the fit does not converge; a
    # 37-degree sample of the demo dataset with diffraction failed so). The start polygon
    # must have 4 or 6 edges in antiparallel opposite pairs (within START_ANTIPARALLEL_TOL).
    from solver.imagefit.fit import START_ANTIPARALLEL_TOL, _initial_hull

    grid = PixelGrid(256, 256, 0.03)
    for sigma_far in (2.0, 6.0):
        for a1 in np.arange(40.0, 60.0, 1.0):
            ang = np.sort(np.mod(_initial_hull(_unevenly_blurred_parallelogram(a1, sigma_far),
                                               grid)[0], 2 * np.pi))
            k = len(ang)
            assert k in (4, 6)
            dev = np.angle(np.exp(1j * (ang[: k // 2] - ang[k // 2:] + np.pi)))
            # The refitted lines are closer to the true directions than the hull's vertices.
            assert np.max(np.abs(dev)) < START_ANTIPARALLEL_TOL, (sigma_far, a1, ang)


def test_a_hull_line_far_from_the_start_pose_is_not_kept():
    # Sample 7 of optics_check ((99.0, 31.1, 51.6) deg, l = 12.1 mm): the hexagon's two short
    # edges (0.18 mm) were missed by the hull and replaced by lines 40 deg off; the other four
    # give the pose, whose forward polygon has six edges too, so only the lines' directions
    # tell that the initial lines must be replaced by the forward ones.
    from solver.solve import _lines_agree

    cube = CubeCorner()
    R = rotation_matrix(*np.deg2rad((98.96, 31.07, 51.57)))
    v = returned_polygon(R, cube).vertices
    ang, _ = lines_of_polygon(v)
    assert len(ang) == 6
    assert _lines_agree(ang + np.deg2rad(1.0), v)  # within the 2 deg tolerance
    bad = ang.copy()
    bad[np.argmin(np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1))] += np.deg2rad(40.0)
    assert not _lines_agree(bad, v)


def test_a_small_polygon_in_a_large_frame_is_started():
    # A polygon of ~0.1 % of the frame (l = 0.6 mm at 0.03 mm pixels: ~20 px across, in
    # 512 x 512): the 99th percentile of the pixels is background, so a threshold halfway to
    # it cut the dark level's noise (a render of it through the default optics was refused:
    # "the bright region is not a 4- or 6-sided polygon"). The start now takes the geometric
    # measurement's threshold (solver.measure.polygon.levels); from it the optical fit
    # recovers every line within 5 sigma of its covariance.
    from solver.imagefit.start import initial_lines

    cube = CubeCorner(l=0.6)
    R = rotation_matrix(*np.deg2rad((40.0, 15.0, 10.0)))
    v = returned_polygon(R, cube).vertices
    grid = PixelGrid(512, 512, 0.03)
    system = OpticalSystem(defocus=False)
    tf = optics_transfer(system)
    unit = model_image(v, grid, tf, system.cutoff, pad_px=32)
    rng = np.random.default_rng(np.random.SeedSequence(5))
    img = 64.0 + 3500.0 * unit + 1.5 * rng.standard_normal(unit.shape)
    start = initial_lines(img, grid, system.cutoff)
    ang_t, off_t = lines_of_polygon(v)
    assert len(start[0]) == len(ang_t)
    m = measure_polygon_optics(img, grid, tf, system.cutoff, initial=start, pad_px=32,
                               noise=(1.5, 0.0))
    for e in m.edges:
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (ang_t - e.angle))))))
        d = np.array([np.angle(np.exp(1j * (e.angle - ang_t[j]))), e.offset - off_t[j]])
        assert float(d @ np.linalg.solve(e.cov, d)) < 25.0, (j, d)
