"""Near-parallelograms: a hexagon whose two short edges are about the Airy radius long.

Independent image (tests/_imagefit_images.py: exact coverage on a 4x finer grid, the analytic
incoherent OTF of a circular pupil, 4 x 4 binning), NA 0.0087 at 632.8 nm, 0.02 mm pixels,
no ghost in the image nor in the fit. Before the short pair was fitted as cuts of the corners
(solver.imagefit.cuts), the free-line fit of such images did not converge in 20 iterations
(benchmark poses 2, 22, 29 of seed 2026) or, as on this image, converged to short lines whose
linearised covariances (correlation -0.99998 of angle and offset) failed the inversion's
residual test (EXCESS_RESIDUAL here; chi2 113 to 462 for 7 dof in the benchmark).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.crb import fisher_bound
from solver.crb_optics import optics_image_jacobian
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.cuts import cut_coordinates, cut_line
from solver.imagefit.fit import measure_polygon_optics
from solver.imagefit.lines import lines_of_polygon
from solver.invert import AMBIGUOUS_TILT, OK, invert_lines
from solver.metrics import geodesic_error
from solver.optics import OpticalSystem
from solver.solve import features_of
from tests._imagefit_images import diffraction_image, hexagon, transfer
from tests._solver_images import frame_grid

NA, P_MM = 0.0087, 0.02
BRIGHT_E, BIAS_E, READ_E = 3000.0, 100.0, 5.0


def _ccw(v):
    area = np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1])
    return v if area > 0 else v[::-1]


def test_cut_coordinates_invert_cut_line_and_its_derivatives_are_exact():
    ang, off = lines_of_polygon(hexagon(3.0))
    for i in range(6):
        sig = cut_coordinates(ang, off, i, P_MM)
        a, o, d = cut_line(ang, off, i, sig, P_MM)
        assert abs(np.angle(np.exp(1j * (a - ang[i])))) < 1e-12 and abs(o - off[i]) < 1e-12
        p, q = (i - 1) % 6, (i + 1) % 6
        x0 = np.array([*sig, ang[p], off[p], ang[q], off[q]])

        def f(x, p=p, q=q, i=i):
            aa, oo = ang.copy(), off.copy()
            aa[p], oo[p], aa[q], oo[q] = x[2:]
            return np.array(cut_line(aa, oo, i, x[:2], P_MM)[:2])

        num = np.stack([(f(x0 + h) - f(x0 - h)) / 2e-6 for h in 1e-6 * np.eye(6)], -1)
        # Central differences: truncation ~h^2 |f'''| ~ 1e-11 on derivatives of order 1-4.
        assert np.max(np.abs(num - d)) < 1e-8


@pytest.fixture(scope="module")
def near_parallelogram():
    # Pose 22 of benchmarks/bench_independent_otf.py (seed 2026) with l = 2 mm: short edges
    # 1.7 px, the Airy radius 0.61 lambda / NA is 2.2 px.
    cube = CubeCorner(2.0, 1.51)
    R = rotation_matrix(*np.deg2rad([48.514, 36.827, 221.583]))
    v = _ccw(returned_polygon(R, cube).vertices)
    lengths = np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1) / P_MM
    assert len(v) == 6 and 1.0 < lengths.min() < 2.5
    grid = frame_grid(v, P_MM, 24)
    mean = BIAS_E + BRIGHT_E * diffraction_image(v, grid, NA, fft_size=2048)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(20261224)))
    img = np.round(rng.poisson(mean) + rng.normal(0.0, READ_E, mean.shape))
    system = OpticalSystem(na=NA, defocus=False)
    jac = optics_image_jacobian(R, grid, cube, system, translation=True, ghost=False)
    bound = fisher_bound(jac, BRIGHT_E, read_e=READ_E, dark_e=BIAS_E, quant_e=1.0,
                         free_translation=True).geodesic_rms
    return R, cube, v, grid, img, bound


def test_a_near_parallelogram_converges_and_solves_within_its_bound(near_parallelogram):
    R, cube, v, grid, img, bound = near_parallelogram
    tf, fc = transfer(NA, False)
    ang, off = lines_of_polygon(v)
    # The start: the true polygon's lines moved 0.3 px outward (a start pose's forward polygon).
    start = (ang, off + 0.3 * P_MM, BRIGHT_E, BIAS_E, 55.0, 55.0)
    m = measure_polygon_optics(img, grid, tf, fc, quantization_step=1.0, initial=start,
                               pad_px=64)
    assert m.resolved is not None and sum(m.resolved) == 4  # the short pair: cuts
    r = invert_lines(features_of([m]), cube, None, scale_mm=P_MM, apex_max_mm=0.1)
    # OK or AMBIGUOUS_TILT (the free apex's mirror pose), not EXCESS_RESIDUAL (the residual
    # test's flag, which the short lines' covariances raised: chi2 0.65 for 3 dof now).
    assert int(r.status[0]) in (OK, AMBIGUOUS_TILT), int(r.status[0])
    err = float(geodesic_error(R, r.R[0]))
    # One draw of an efficient estimator: err^2 / bound^2 is a weighted sum of three chi2(1)
    # variables with weights summing to 1, below chi2_1's 99.9 % point 10.8 (3.3 bound).
    assert err < 3.3 * bound, (err * ARCSEC_PER_RAD, bound * ARCSEC_PER_RAD)
    # The inversion's own sigma is the same Fisher information (the short lines left out hold
    # < 1 % of it; the fit's noise estimated from ~1e4 pixels, variance to ~3 %): within 10 %
    # (measured 0.99; err / bound 1.12 for this draw).
    J = np.zeros((3, 3))
    a0 = np.array([r.phi[0], r.theta[0], r.gamma[0]])
    for j in range(3):
        h = np.zeros(3)
        h[j] = 1e-7
        J[:, j] = Rotation.from_matrix(rotation_matrix(*(a0 + h))
                                       @ rotation_matrix(*a0).T).as_rotvec() / 1e-7
    sigma = float(np.sqrt(np.trace(J @ r.cov[0] @ J.T)))
    assert 0.9 < sigma / bound < 1.1, sigma / bound


@pytest.mark.slow
def test_cuts_that_collapse_give_the_parallelogram():
    # A parallelogram (l = 2 mm at (114.76, 41.24, 210.92) deg, edges 100 and 78 px) started as
    # a hexagon whose acute corners are cut by 1 px: the cuts shrink to nothing (the fit raised
    # "two consecutive polygon edges are parallel" at the fourth step); the four other lines
    # are refitted, and agree with the fit started from the four true lines.
    cube = CubeCorner(2.0, 1.51)
    R = rotation_matrix(*np.deg2rad([114.76, 41.236, 210.92]))
    v = _ccw(returned_polygon(R, cube).vertices)
    assert len(v) == 4
    grid = frame_grid(v, P_MM, 24)
    mean = BIAS_E + BRIGHT_E * diffraction_image(v, grid, NA, fft_size=2048)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(5)))
    img = np.round(rng.poisson(mean) + rng.normal(0.0, READ_E, mean.shape))
    ang, off = lines_of_polygon(v)
    nrm = np.stack([np.cos(ang), np.sin(ang)], -1)
    sharp = int(np.argmax(np.mod(np.diff(np.concatenate([ang, ang[:1]])), 2 * np.pi)))
    extra_a, extra_o = [], []
    for j in (sharp, (sharp + 2) % 4):
        bis = nrm[j] + nrm[(j + 1) % 4]
        bis /= np.linalg.norm(bis)
        extra_a.append(np.arctan2(bis[1], bis[0]))
        extra_o.append(float(bis @ v[j]) - 1.0 * P_MM)
    tf, fc = transfer(NA, False)
    start6 = (np.concatenate([ang, extra_a]), np.concatenate([off, extra_o]), BRIGHT_E, BIAS_E,
              55.0, 55.0)
    m = measure_polygon_optics(img, grid, tf, fc, quantization_step=1.0, initial=start6,
                               pad_px=64)
    ref = measure_polygon_optics(img, grid, tf, fc, quantization_step=1.0,
                                 initial=(ang, off, BRIGHT_E, BIAS_E, 55.0, 55.0), pad_px=64)
    assert m.n_edges == 4 and all(m.resolved)
    # The same start for the refit (the four true lines): the same converged point, to the
    # fit's tolerance (1e-4 px vertex moves; the lines' sigmas are ~1e-3 px).
    assert np.max(np.abs(m.vertices - ref.vertices)) / P_MM < 1e-3
