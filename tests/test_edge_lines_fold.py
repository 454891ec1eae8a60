"""Edge lines that noise took past a fold of the lines-to-pose map still give the pose
(:func:`solver.edge_lines.solve.noisy_roots`), and the seed methods' misfit test does not
read the edge lines' own error as a misfit (:func:`solver.solve.check_line_fit` with
``pose_cov``).

Pose: 19 of benchmarks/bench_edge_lines_rendered.py, (204.8, 31.9, -19.1) deg, l = 12.1 mm,
where two roots of the construction's lines CC', DD', EE' nearly merge: 1 microradian on each
line is 146 arcsec of pose (docs/solver.md). On its render the noisy lines had no root within
22.6 deg of the truth, and the nearest-centroid root was that far off (refused by the misfit
test, or, before it, answered with status ok).
"""

import numpy as np
from _solver_images import sensor_image

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import chamfered_coverage
from solver.edge_lines.model import line_angle_bound, model_line_angles
from solver.edge_lines.polygon import nearest_centroid_root
from solver.edge_lines.solve import noisy_roots, roots_batch
from solver.forward import returned_polygon, returned_polygon_batch
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.solve import SolveOptions, solve_array

CUBE = CubeCorner(l=12.1)
POSE_19_DEG = (204.84090377982477, 31.92996231628377, -19.062905337817895)
#: Standard deviations (radians) of the construction's three lines measured on the render of
#: pose 19 (solver.edge_lines.polygon.construction_covariance of its fitted edges), by
#: increasing (alpha + pi/2) mod pi.
SIGMA_SORTED = np.array([4.30e-6, 2.12e-5, 1.07e-6])
ARCSEC = np.pi / 180 / 3600


def _lines(angles_deg):
    R = rotation_matrix(*np.deg2rad(angles_deg))
    a0 = model_line_angles(R, CUBE.n)
    sigma = np.empty(3)
    sigma[np.argsort(np.mod(a0 + 0.5 * np.pi, np.pi))] = SIGMA_SORTED
    centroid = returned_polygon_batch(R[None], CUBE.l, CUBE.n, np.zeros(2)).centroid[0]
    return R, a0, sigma, centroid


def test_lines_past_a_fold_give_a_pose_within_the_lines_bound():
    R, a0, sigma, centroid = _lines(POSE_19_DEG)
    bound = line_angle_bound(R, CUBE.n, np.diag(SIGMA_SORTED ** 2))  # 2480 arcsec here
    rng = np.random.default_rng(np.random.SeedSequence(19))
    wrong_roots, errors = 0, []
    for _ in range(6):
        a = a0 + rng.normal(0.0, sigma)
        roots = roots_batch(a[None], CUBE.n)[0]
        old = nearest_centroid_root(roots.R, centroid, CUBE, (0.0, 0.0))[3]
        wrong_roots += geodesic_error(R, old) > np.deg2rad(10.0)
        new = nearest_centroid_root(noisy_roots(a, np.diag(sigma ** 2), CUBE.n).R, centroid,
                                    CUBE, (0.0, 0.0))[3]
        errors.append(geodesic_error(R, new))
    # The draws do take the lines past the fold: the exact roots alone pick a wrong one
    # (22.6 deg off) on some of them.
    assert wrong_roots >= 1
    # Each answer within 3 of the lines' first-order bound (a 3-sigma draw along the fold),
    # and their RMS not far below it either: the draws carry the lines' noise, which the
    # pose along the fold cannot escape (0.35 of the bound here: past the fold the minimum
    # sits at the fold, ~740 arcsec from the truth).
    errors = np.array(errors)
    assert np.max(errors) < 3.0 * bound, errors / ARCSEC
    assert 0.1 < np.sqrt(np.mean(errors ** 2)) / bound < 3.0, errors / ARCSEC


def test_noise_free_lines_give_only_their_exact_roots():
    # Away from a fold the minima of noisy lines are the roots themselves: nothing is added.
    R = rotation_matrix(*np.deg2rad([30.0, 15.0, 10.0]))
    a = model_line_angles(R, CUBE.n)
    exact = roots_batch(a[None], CUBE.n)[0]
    noisy = noisy_roots(a, np.eye(3) * 1e-10, CUBE.n)
    assert len(noisy.R) == len(exact.R)
    assert np.all(noisy.residual < 1e-12)


def test_polygon_edge_lines_solve_a_noisy_image_of_the_fold_pose():
    # The exact coverage of pose 19's chamfered polygon (less its bands, with the entrance
    # border) with shot and read noise (tests/_solver_images.sensor_image), 0.03 mm pixels:
    # measured, the construction, the roots and minima, the misfit test with the method's own
    # covariance. The error within 3 of the construction's first-order bound at this pose
    # (2171 arcsec on the render; the same edges here).
    cube = CubeCorner(l=12.1, chamfer_mm=0.1, entrance_chamfer_mm=0.1)
    pixel_mm = 0.03
    R = rotation_matrix(*np.deg2rad(POSE_19_DEG))
    poly = returned_polygon(R, cube)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    c = np.round((lo + hi) / 2.0 / pixel_mm) * pixel_mm
    grid = PixelGrid(int(np.ceil((hi[0] - lo[0]) / pixel_mm)) + 48,
                     int(np.ceil((hi[1] - lo[1]) / pixel_mm)) + 48, pixel_mm, float(c[0]),
                     float(c[1]))
    opts = SolveOptions(pixel_mm=pixel_mm, center_x=grid.center_x, center_y=grid.center_y,
                        cube=cube, method="edge-lines", lines="polygon")
    cov = chamfered_coverage(R, cube, grid)
    rng = np.random.default_rng(np.random.SeedSequence([12, 19, 1]))
    errors = []
    for _ in range(2):
        r = solve_array(sensor_image(cov, rng), opts)
        assert r["status"] == "ok", r["error"]
        errors.append(geodesic_error(R, np.array(r["rotation"])))
    assert max(errors) < 3.0 * 2171.0 * ARCSEC, np.array(errors) / ARCSEC
