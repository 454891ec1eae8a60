"""The least-squares solver on real-image conditions: off-axis apex, clipped polygons, small
polygons in large frames, low contrast, and the chi-square test of the line residuals.

Off-axis images are the exact forward model's polygon with its apex at ``t`` (the renderer's
``--tx/--ty`` places it the same way; solver tests must not import it) rasterised by
:func:`solver.raster.coverage`, through the numpy sensor stand-in of ``_solver_images``.
"""

from __future__ import annotations

import numpy as np
import pytest
from _solver_images import PIXEL_MM, ideal_image, random_angles, sensor_image
from scipy.stats import chi2, ncx2

from solver.conventions import RAD_PER_ARCSEC, rotation_matrix
from solver.crb import crb_image
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon, returned_polygon_batch
from solver.invert import AMBIGUOUS_TILT, EXCESS_RESIDUAL, OK, LineFeatures, invert_lines
from solver.metrics import geodesic_error
from solver.pixel_grid import PixelGrid
from solver.raster import coverage
from solver.solve import SolveOptions, solve_array

SMALL = CubeCorner(l=3.0)
#: Ideal (noise-free) images: the measurement's error floor (docs/solver.md: ~1e-9 arcsec).
IDEAL_TOL = 0.05 * RAD_PER_ARCSEC


def _rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed))


def _offaxis_image(angles_deg, t_xy, cube=SMALL, pixel_mm=PIXEL_MM, margin_px=20):
    """Coverage of the pose with its apex at ``t_xy`` on a grid around the polygon (a pixel
    multiple from the world origin), the grid and R."""
    R = rotation_matrix(*np.deg2rad(angles_deg))
    poly = returned_polygon(R, cube, t_xy)
    lo, hi = poly.vertices.min(0), poly.vertices.max(0)
    centre = np.round((lo + hi) / 2.0 / pixel_mm) * pixel_mm
    W = int(np.ceil((hi[0] - lo[0]) / pixel_mm)) + 2 * margin_px
    H = int(np.ceil((hi[1] - lo[1]) / pixel_mm)) + 2 * margin_px
    grid = PixelGrid(W, H, pixel_mm, float(centre[0]), float(centre[1]))
    return coverage(poly.vertices, W, H, pixel_mm, centre), grid, R


def _options(grid, cube=SMALL, **kw):
    return SolveOptions(grid.pixel_mm, grid.center_x, grid.center_y, cube, **kw)


def _disc(rng, n, radius):
    """``n`` points uniform in a disc of ``radius`` (mm)."""
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a)], -1)


def test_offaxis_ideal_images_solve_with_the_apex():
    # Apex up to 0.1 mm off the axis, tilts where the mirror pose's apex (|t + 2 C u|) lies
    # beyond --apex-max 0.1 mm: the pose and the apex come back to the ideal images' floor.
    rng = _rng(11)
    angles = random_angles(rng, 6, (8.0, 45.0))
    ts = _disc(rng, 6, 0.1)
    for ang, t in zip(angles, ts, strict=True):
        cov, grid, R = _offaxis_image(ang, t)
        rec = solve_array(cov, _options(grid))
        assert rec["status"] == "ok" and rec["note"] is None, rec
        assert geodesic_error(R, np.array(rec["rotation"])) < IDEAL_TOL
        # 1e-6 mm: the noise-free edges' floor (~1e-9 arcsec times l ~ 1e-11 mm) with room.
        np.testing.assert_allclose(rec["apex_mm"], t, atol=1e-6)
        # With the apex forced onto the axis, the same image is solved wrong (biased) or
        # refused: the apex is not a detail.
        on_axis = solve_array(cov, _options(grid, free_translation=False))
        if on_axis["status"] == "ok" and np.hypot(*t) > 0.02:
            assert geodesic_error(R, np.array(on_axis["rotation"])) > 100 * IDEAL_TOL


def test_offaxis_noisy_images_within_the_free_apex_bound():
    # 12-bit sensor stand-in (1e4 e-, 5 e- read noise); the bound with the apex a nuisance
    # (crb_image(free_translation=True)). RMS geodesic error over 12 images of one pose with
    # random apex offsets against the bound's geodesic RMS: the inversion is efficient, so
    # the ratio is ~1; 12 draws of a chi with ~3 dof put its RMS within [0.6, 1.5] of
    # the truth (about 2.5 sigma), plus the measurement's ~10 % excess (docs: 0.8-1.1 x CRB).
    rng = _rng(12)
    ang = (40.0, 20.0, 7.0)
    errs, bounds, zt = [], [], []
    for t in _disc(rng, 12, 0.1):
        cov, grid, R = _offaxis_image(ang, t)
        rec = solve_array(sensor_image(cov, rng), _options(grid))
        assert rec["status"] == "ok", rec
        errs.append(geodesic_error(R, np.array(rec["rotation"])))
        zt.append((np.array(rec["apex_mm"]) - t) / np.array(rec["apex_sigma_mm"]))
        gain = 3.0  # e-/DN of the stand-in
        b = crb_image(R, grid, 1e4, SMALL, read_noise_e=5.0, quant_step_e=gain, t_xy=t,
                      free_translation=True)
        bounds.append(b.geodesic_rms)
    ratio = np.sqrt(np.mean(np.square(errs))) / np.mean(bounds)
    print(f"free-apex RMS error / bound {ratio:.3f}")
    assert 0.6 < ratio < 1.6, ratio
    # The reported apex sigma is honest: z-scores' RMS within the same limits.
    zrms = float(np.sqrt(np.mean(np.square(zt))))
    print(f"apex z RMS {zrms:.3f}")
    assert 0.6 < zrms < 1.6, zrms


def test_the_mirror_pose_is_resolved_only_where_its_apex_is_excluded():
    # Lines of an off-axis pose: the mirror pose fits them exactly with the apex at
    # t + 2 C(theta) u(phi). The status is OK exactly where that lies beyond apex_max (by
    # 3 sigma), AMBIGUOUS_TILT otherwise; the reported pose is the truth where |t| < C.
    rng = _rng(13)
    n = 400
    phi = rng.uniform(0, 2 * np.pi, n)
    theta = np.deg2rad(rng.uniform(0.2, 3.0, n))
    gamma = rng.uniform(-np.pi, np.pi, n)
    R = rotation_matrix(phi, theta, gamma)
    t = _disc(rng, n, 0.1)
    b = returned_polygon_batch(R, 12.1, 1.51, t)
    f = LineFeatures.from_arrays(np.where(b.active, b.line_angle, np.nan),
                                 np.where(b.active, b.line_offset, np.nan),
                                 sigma_angle=1e-7, sigma_offset=1e-6)
    res = invert_lines(f, t_xy=None, apex_max_mm=0.1, scale_mm=0.02)
    assert np.all(np.isin(res.status, (OK, AMBIGUOUS_TILT)))
    C = 12.1 * (np.sin(theta) - np.sin(theta) / 1.51 / np.sqrt(1 - (np.sin(theta) / 1.51) ** 2)
                * np.cos(theta))
    u = np.stack([np.cos(phi), np.sin(phi)], -1)
    t_mirror = np.linalg.norm(t + 2 * C[:, None] * u, axis=1)
    # The apex sigma of these lines is ~1e-5 mm: 3 sigma is far inside 1e-3 mm.
    clear = (t_mirror > 0.1 + 1e-3)
    near = np.abs(t_mirror - 0.1) < 1e-3
    assert np.all((res.status == OK)[clear & ~near]) and np.all(
        (res.status == AMBIGUOUS_TILT)[~clear & ~near])
    assert 50 < clear.sum() < n - 50
    right = geodesic_error(R, res.R) < 1e-3 * RAD_PER_ARCSEC
    assert np.all(right[res.status == OK])
    np.testing.assert_allclose(res.t_xy[res.status == OK], t[res.status == OK], atol=1e-8)


def _noisy_lines(rng, n, sa, so, t=None):
    phi = rng.uniform(0, 2 * np.pi, n)
    theta = np.deg2rad(rng.uniform(5.0, 45.0, n))
    gamma = rng.uniform(-np.pi, np.pi, n)
    R = rotation_matrix(phi, theta, gamma)
    b = returned_polygon_batch(R, 12.1, 1.51, t)
    ang = np.where(b.active, b.line_angle + rng.normal(0, sa, (n, 6)), np.nan)
    off = np.where(b.active, b.line_offset + rng.normal(0, so, (n, 6)), np.nan)
    return ang, off, b.active, R


@pytest.mark.parametrize("free", [False, True])
def test_residual_chi2_is_calibrated_and_sees_a_known_perturbation(free):
    # Lines drawn from their covariance: chi^2 follows chi^2(dof) (dof = 2 lines - 3 or 5),
    # so its mean is dof and the test's false alarms are RESIDUAL_ALPHA = 1e-6 (none in 3000).
    rng = _rng(14 + free)
    n, sa, so = 3000, 2e-6, 4e-5  # 0.4 arcsec, 0.002 px at 0.02 mm
    t = None if free else (0.0, 0.0)
    ang, off, active, R = _noisy_lines(rng, n, sa, so)
    f = LineFeatures.from_arrays(ang, off, sigma_angle=sa, sigma_offset=so)
    res = invert_lines(f, t_xy=t, apex_max_mm=0.1, scale_mm=0.02)
    good = res.ok
    dof = res.dof[good]
    # Mean of chi^2/dof over 3000 rows: 1 +- sqrt(2 / dof / 3000) ~ 0.01; limits 5 sigma.
    mean = float(np.mean(res.chi2[good] / dof))
    assert abs(mean - 1.0) < 0.05, mean
    # The p-values are uniform: the fraction below 0.05 is 0.05 +- 0.004 (binomial, 3000).
    frac = float(np.mean(res.p_value[good] < 0.05))
    assert 0.03 < frac < 0.07, frac
    assert not np.any(res.status == EXCESS_RESIDUAL)
    # A known perturbation: one line's offset shifted by d sigma. Its non-centrality per row,
    # lambda_i, is the chi^2 of the same perturbation on noise-free lines (the part of it the
    # fit cannot absorb; exact to first order); the expected detection rate is the mean over
    # rows of ncx2(dof, lambda_i)'s survival beyond the chi2(dof) 1 - 1e-6 quantile. A clear
    # detection (12 sigma) and a marginal one (6 sigma); 3000 rows: the rate to +-0.03.
    exact = LineFeatures.from_arrays(*_noisy_lines(_rng(14 + free), n, 0.0, 0.0)[:2],
                                     sigma_angle=sa, sigma_offset=so)
    first = np.argmax(active, axis=1)
    for d_sigma in (12.0, 6.0):
        shift = np.zeros_like(off)
        shift[np.arange(n), first] = d_sigma * so
        lam = invert_lines(LineFeatures(exact.angle, exact.offset + shift, exact.cov,
                                        exact.valid), t_xy=t, misfit_check=False).chi2
        f2 = LineFeatures.from_arrays(ang, off + shift, sigma_angle=sa, sigma_offset=so)
        r2 = invert_lines(f2, t_xy=t, apex_max_mm=0.1, scale_mm=0.02)
        flagged = r2.status == EXCESS_RESIDUAL
        expected = float(np.mean(ncx2.sf(chi2.isf(1e-6, r2.dof), r2.dof, lam)))
        rate = float(np.mean(flagged))
        assert abs(rate - expected) < 0.03, (d_sigma, rate, expected)
        # Flagged rows are still solved (status good), their sigma scaled by sqrt(chi2/dof).
        assert np.all(r2.ok[flagged])
        s_ratio = r2.sigma[flagged, 1] / res.sigma[flagged, 1]
        np.testing.assert_allclose(s_ratio, np.sqrt(r2.chi2[flagged] / r2.dof[flagged]),
                                   rtol=0.05)


def test_clipped_noisy_polygons_solve_within_their_sigma():
    # A third of the polygon cut off by the border, 12-bit sensor stand-in: the remaining
    # 4-5 edges give the pose; error within 5 reported sigmas (geodesic), note says so.
    rng = _rng(16)
    for ang in random_angles(rng, 4, (5.0, 40.0)):
        cov, grid, R = ideal_image(ang, SMALL)
        H, W = cov.shape
        c = W // 3
        g = PixelGrid(W - c, H, grid.pixel_mm, grid.center_x + c / 2 * grid.pixel_mm,
                      grid.center_y)
        rec = solve_array(sensor_image(cov[:, c:], rng), _options(g))
        assert rec["status"] == "ok" and "cut by the image border" in rec["note"], rec
        s = rec["sigma_arcsec"]
        sig = np.hypot(s["theta"], np.hypot(s["gamma"], s["phi"] * np.sin(np.deg2rad(ang[1]))))
        assert geodesic_error(R, np.array(rec["rotation"])) / RAD_PER_ARCSEC < 5 * sig


@pytest.mark.slow
@pytest.mark.parametrize("noisy", [False, True])
def test_small_polygon_in_a_large_frame(noisy):
    # A 1 mm corner at 0.02 mm in a 2070 x 2082 frame: 0.8 % of it (before: "uniform" or
    # "more than one bright region").
    cube = CubeCorner(l=1.0)
    cov, grid, R = ideal_image((30.0, 10.0, 5.0), cube, margin_px=1000)
    assert (cov > 0).mean() < 0.01
    img = sensor_image(cov, _rng(17)) if noisy else cov
    rec = solve_array(img, _options(grid, cube))
    assert rec["status"] == "ok", rec
    err = geodesic_error(R, np.array(rec["rotation"])) / RAD_PER_ARCSEC
    s = rec["sigma_arcsec"]
    assert err < (5 * np.hypot(s["theta"], np.hypot(s["gamma"], s["phi"])) if noisy
                  else IDEAL_TOL / RAD_PER_ARCSEC)


def test_low_contrast_is_solved_with_its_sigma_and_noise_alone_refused():
    # Contrast 2 times the pixel noise (the 8-sigma refusal's domain): located on a smoothed
    # copy, solved, error within 5 of its sigma; pure noise is still refused.
    rng = _rng(18)
    cov, grid, R = ideal_image((30.0, 20.0, 5.0), pixel_mm=0.04)
    opts = _options(grid, CubeCorner())
    for _ in range(3):
        rec = solve_array(100 + 100 * cov + rng.normal(0, 50, cov.shape), opts)
        assert rec["status"] == "ok", rec
        s = rec["sigma_arcsec"]
        sig = np.hypot(s["theta"], np.hypot(s["gamma"], s["phi"] * np.sin(np.deg2rad(20))))
        assert geodesic_error(R, np.array(rec["rotation"])) / RAD_PER_ARCSEC < 5 * sig
    rec = solve_array(100 + rng.normal(0, 50, cov.shape), opts)
    assert rec["status"] == "error"


@pytest.mark.slow
def test_rendered_offaxis_image_solves_with_its_apex(tmp_path):
    # The renderer's own image of an apex 0.06 / -0.04 mm off the axis (cornersim render
    # --tx/--ty through the default sensor), solved by the CLI from the sidecar label: pose
    # and apex within 5 of their reported sigmas (5 sigma: a test that can still fail on a
    # real bias; the z-scores on 16 such renderer images have RMS 0.8-1.4, docs/solver.md).
    import json
    import subprocess
    import sys

    tx, ty = 0.06, -0.04
    png = tmp_path / "off.png"
    subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", "50", "--theta", "15",
                    "--gamma", "10", "--l", "3", "--pixel-size", "0.04", "--width", "192",
                    "--height", "192", "--tx", str(tx), "--ty", str(ty), "--center-x", "0.9",
                    "--center-y", "0.7", "--sensor", "default", "--optics", "ideal", "--out",
                    str(tmp_path / "off.exr")], check=True, capture_output=True, timeout=300)
    out = subprocess.run([sys.executable, "-m", "solver", "solve", str(png)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    R = rotation_matrix(*np.deg2rad([50.0, 15.0, 10.0]))
    s = rec["sigma_arcsec"]
    sig = np.hypot(s["theta"], np.hypot(s["gamma"], s["phi"] * np.sin(np.deg2rad(15.0))))
    assert geodesic_error(R, np.array(rec["rotation"])) / RAD_PER_ARCSEC < 5 * sig, rec
    z = (np.array(rec["apex_mm"]) - (tx, ty)) / np.array(rec["apex_sigma_mm"])
    assert np.all(np.abs(z) < 5), z
    # The same image with the apex assumed on the axis: refused or far off.
    out = subprocess.run([sys.executable, "-m", "solver", "solve", str(png), "--apex-on-axis"],
                         capture_output=True, text=True, timeout=300)
    rec0 = json.loads(out.stdout.strip().splitlines()[-1])
    assert rec0["status"] == "error" or (
        geodesic_error(R, np.array(rec0["rotation"])) / RAD_PER_ARCSEC > 10 * sig)


#: Lines measured on a rendered image (cornersim render --phi 287.51225549332776 --theta
#: 11.354396273924399 --gamma -12.23266117940939 --l 3 --tx 0.09622177119972142 --ty
#: -0.004878708447537078, 0.02 mm, default sensor; benchmarks/bench_lsq_rendered_offaxis.py,
#: pose 2): angle (rad), offset (mm), covariance of (angle, offset).
RENDERED_LINES = (
    [0.3101980901820628, 1.3658076520354625, 2.3959367351880747, 3.451756276691125,
     4.50735457430161, 5.537523507979433],
    [2.2087854196192067, 2.2642211135645622, 1.5034096941330026, 2.0303263664040108,
     2.590232993476468, 2.005294827518915],
    [[[3.690109153308723e-10, 4.829578771271432e-11],
      [4.829578771271432e-11, 1.4182558544819734e-10]],
     [[1.187475582971445e-09, -5.11262636577336e-10],
      [-5.11262636577336e-10, 4.0879735952429386e-10]],
     [[1.7237293604974433e-10, -2.2058406320681037e-11],
      [-2.2058406320681037e-11, 1.1577748235926251e-10]],
     [[3.853732253056916e-10, 2.3231083677208096e-10],
      [2.3231083677208096e-10, 2.775075789931165e-10]],
     [[1.2578769280913308e-09, -5.2638590838088106e-11],
      [-5.2638590838088106e-11, 1.9595180659692212e-10]],
     [[1.7346846021112975e-10, -3.517383802372304e-11],
      [-3.517383802372304e-11, 1.2033790104958003e-10]]],
)


def test_free_apex_fit_converges_where_its_last_steps_only_round_the_cost():
    # These lines' free-apex fit reaches its minimum (chi2 3.85, 7 dof) in a few steps; the
    # damped fit used to reject the final sub-tolerance steps (the cost's rounding, ~1e-10
    # relative, made them look worse) until its damping gave up: NO_CONVERGENCE. Now: OK,
    # within 5 sigma of the truth, the apex within 5 of its sigma.
    angles = (287.51225549332776, 11.354396273924399, -12.23266117940939)
    t_true = np.array([0.09622177119972142, -0.004878708447537078])
    a, o, c = (np.array(x)[None] for x in RENDERED_LINES)
    res = invert_lines(LineFeatures.from_arrays(a, o, c), CubeCorner(3.0), None,
                       scale_mm=0.02, apex_max_mm=0.1)
    assert res.status[0] == OK
    R = rotation_matrix(*np.deg2rad(angles))
    sig = np.sqrt(res.sigma[0, 1] ** 2 + res.sigma[0, 2] ** 2
                  + (res.sigma[0, 0] * np.sin(np.deg2rad(angles[1]))) ** 2)
    assert geodesic_error(R, res.R[0]) < 5 * sig
    z = (res.t_xy[0] - t_true) / np.sqrt(np.diag(res.t_cov[0]))
    assert np.all(np.abs(z) < 5), z


@pytest.mark.slow
@pytest.mark.parametrize("optics", ["ideal", "diffraction"])
def test_rendered_cut_offaxis_image_solves_within_the_free_apex_bound(tmp_path, optics):
    # The renderer's image of an apex 0.095 mm off the axis with the frame's top border
    # cutting the polygon (cornersim render, default sensor; ideal optics and the default
    # diffraction optics), solved by the CLI: 5 edges remain; the error within 5 of the
    # free-apex Cramér-Rao bound of this cut frame (cornersim.bounds.label_bound: box pixels,
    # or through the label's optics; on 16 such renders,
    # benchmarks/bench_lsq_rendered_offaxis.py: docs/solver.md), the apex within 5 of its
    # sigma.
    import json
    import subprocess
    import sys

    from cornersim.bounds import FREE_APEX, label_bound, lit_level
    from solver.image_io import read_exr

    angles, t = (126.6, 23.9, 6.8), (0.023, -0.092)
    exr = tmp_path / "cut.exr"
    subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", str(angles[0]),
                    "--theta", str(angles[1]), "--gamma", str(angles[2]), "--l", "3",
                    "--pixel-size", "0.03", "--width", "256", "--height", "256", "--tx",
                    str(t[0]), "--ty", str(t[1]), "--center-x", "-0.24", "--center-y", "-2.91",
                    "--optics", optics, "--sensor", "default", "--out", str(exr)],
                   check=True, capture_output=True, timeout=300)
    out = subprocess.run([sys.executable, "-m", "solver", "solve", str(exr.with_suffix(".png"))],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    assert "cut by the image border" in rec["note"] and rec["edges_used"] >= 4, rec
    label = json.loads(exr.with_suffix(".json").read_text())
    bound = label_bound(label, lit_level(read_exr(exr)), apex=FREE_APEX)["sigma"]["geodesic"]
    R = rotation_matrix(*np.deg2rad(angles))
    err = geodesic_error(R, np.array(rec["rotation"]))
    print(f"cut off-axis render ({optics}): {err / bound:.2f} x the free-apex bound")
    assert err < 5 * bound, (err, bound)
    z = (np.array(rec["apex_mm"]) - t) / np.array(rec["apex_sigma_mm"])
    assert np.all(np.abs(z) < 5), z


@pytest.mark.slow
def test_the_readme_hollow_render_solves_through_the_default_optics(tmp_path):
    # The README's hollow corner (three aluminium mirrors, l = 4 mm, (20, 10, 0) deg, default
    # diffraction optics, noise-free EXR): solved by the CLI. A start pose of a hollow corner
    # may be its mirror (62.9 deg off here: its polygon is centred on the apex at every tilt),
    # and with the mirror's depth map the optical fit did not converge in 20 iterations.
    # Noise-free, the answer is within the optical fit's floor of the truth (0.24 arcsec
    # measured; 5 arcsec is far below the mirror's 62.9 deg and the bias of a wrong model).
    import json
    import subprocess
    import sys

    exr = tmp_path / "hollow.exr"
    subprocess.run([sys.executable, "-m", "cornersim", "render", "--phi", "20", "--theta", "10",
                    "--gamma", "0", "--l", "4", "--hollow", "--coating", "aluminium", "--width",
                    "256", "--height", "256", "--pixel-size", "0.03", "--out", str(exr)],
                   check=True, capture_output=True, timeout=300)
    out = subprocess.run([sys.executable, "-m", "solver", "solve", str(exr)],
                         capture_output=True, text=True, timeout=300)
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    assert rec["status"] == "ok", rec
    err = geodesic_error(rotation_matrix(*np.deg2rad((20.0, 10.0, 0.0))),
                         np.array(rec["rotation"]))
    assert err / RAD_PER_ARCSEC < 5.0, err / RAD_PER_ARCSEC
