"""The image-formation stage cornersim.optics.form_image, against independent physics."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from cornersim.errors import CornersimError
from cornersim.optics import form_image, padding_mm, supersampling_factor
from solver.optics import EdgeSpread, OpticalSystem, coherent_atf, defocus_phase, otf_slice

INC = OpticalSystem()
COH = OpticalSystem(illumination="coherent")
P = 0.02                      # pixel pitch, mm (the renderer's default)


def _rng(n):
    return np.random.default_rng(np.random.SeedSequence(n))


def test_supersampling_rule():
    # k = ceil(margin 4 NA p / lambda): 4 NA p / lambda = 1.10 at p = 0.02 mm; margin 2
    # (incoherent), 3 (coherent) by default (tests/test_optics_supersampling.py).
    assert supersampling_factor(INC, P) == 3
    assert supersampling_factor(COH, P) == 4
    assert supersampling_factor(INC, P, margin=1.0) == 2
    assert supersampling_factor(COH, 0.001) == 1
    for k in (2, 3):
        assert P / k <= INC.wavelength_mm / (4 * INC.na)
    with pytest.raises(CornersimError):
        supersampling_factor(INC, P, margin=0.5)


def _stripe(k, x0, x1, n=64, h=4):
    """Sub-pixel means of a bright vertical stripe x0 < x < x1 (mm), n x h pixels."""
    d = P / k
    e = np.arange(n * k + 1) * d
    cover = np.clip(np.minimum(e[1:], x1) - np.maximum(e[:-1], x0), 0, None) / d
    return np.tile(cover, (h * k, 1))


def _periodic_stripe_reference(x0, x1, fill, n=64):
    """The stripe repeated with period n p, from the tabulated ESF's pixel means."""
    esf = EdgeSpread(INC)
    xc = (np.arange(n) + 0.5) * P
    q = np.arange(-3000, 3001)[:, None] * n * P   # truncation: C w / (3000 L^2) ~ 3e-7
    return (esf.pixel(xc - x0 - q, P, fill) - esf.pixel(xc - x1 - q, P, fill)).sum(axis=0)


@pytest.mark.parametrize("fill", [1.0, 0.5])
def test_stripe_image_matches_the_edge_spread_function(fill):
    # With no padding the FFT is periodic, so a full-height stripe is an exact 1-D object.
    # What is left is the sub-pixel discretisation of the geometric edges (aliasing of the
    # sub-pixel means): measured 2e-3 at k = 3, 3e-4 at k = 6, 3e-5 at k = 12 (about d^3).
    x0, x1 = 0.3137, 0.9021
    ref = _periodic_stripe_reference(x0, x1, fill)
    errs = {}
    for k in (6, 12):
        img = form_image(_stripe(k, x0, x1), INC, P, k, fill_factor=fill, pad_mm=0.0)
        assert np.abs(img - img[0]).max() < 1e-12      # y-invariant object, y-invariant image
        errs[k] = np.abs(img[0] - ref).max()
    assert errs[12] < 1e-4
    assert errs[12] < 0.25 * errs[6]                  # at least second-order convergence


def test_finer_supersampling_moves_the_edge_by_under_a_thousandth_of_a_pixel():
    def crossing(k, x0):
        row = form_image(_stripe(k, x0, 0.9021), INC, P, k, pad_mm=0.0)[0]
        spline = CubicSpline(np.arange(row.size) + 0.5, row)
        half = 0.5 * row.max()
        return brentq(lambda t: spline(t) - half, x0 / P - 3, x0 / P + 3)
    k = supersampling_factor(INC, P)
    for x0 in (0.3137, 0.3100, 0.3167, 0.3111):
        assert abs(crossing(k, x0) - crossing(2 * k, x0)) < 1e-3


@pytest.mark.parametrize(("precision", "rel"), [("double", 1e-12), ("single", 1e-6)])
@pytest.mark.parametrize("tol", [1e-5, 1e-3])
def test_energy_is_conserved(precision, rel, tol):
    rng = _rng(3)
    k = 3
    img = rng.uniform(0, 1, (10 * k, 12 * k)) ** 4
    depth = rng.uniform(-3, 3, img.shape)
    out = form_image(img, INC, P, k, depth_mm=depth, pad_mm=0.3, keep_padding=True,
                     depth_tol=tol, precision=precision)
    # OTF(0) = 1 at every depth, so every Chebyshev coefficient but c_0 vanishes at f = 0,
    # and the pixel box's transfer vanishes at the pixel-rate aliases: the total is exact to
    # FFT round-off (1e-13 relative in double; float32 leaves ~1e-8, the issue asks for 1e-6).
    assert out.sum() * P**2 == pytest.approx(img.sum() * (P / k) ** 2, rel=rel)


def test_padding_bounds_the_wrapped_energy():
    # A centred point-like patch; the default margin for wrap_tol leaves at most wrap_tol of
    # the energy wrapped into the frame (compared with a 100x larger margin). Measured 0.2 tol:
    # the copies' far light spreads over the whole period and the frame catches a part.
    k, n = 1, 16
    p = 0.018
    img = np.zeros((n, n))
    img[n // 2, n // 2] = 1.0
    tol = 0.05
    near = form_image(img, INC, p, k, pad_mm=padding_mm(INC, tol))
    far = form_image(img, INC, p, k, pad_mm=padding_mm(INC, tol / 100))
    wrapped = np.abs(near - far).sum() * p**2 / (img.sum() * p**2)
    assert 0.01 * tol < wrapped < tol
    assert padding_mm(INC) == pytest.approx(INC.wavelength_mm / (math.pi**2 * INC.na * 1e-3))


def _direct(img, depth, system, k):
    """Each sub-pixel filtered with its own exact defocus, independently of form_image.

    A periodic grid (no padding) of point sources: the spectrum is the sum over points of
    ``value * OTF(|f|, z_point) * exp(-2 pi i f x_point)`` (the OTF by quadrature, otf_slice, at
    every frequency of the grid), times the pixel box's ``sinc``; the image is the inverse
    DFT evaluated at the pixel centres.
    """
    d = P / k
    ny, nx = img.shape
    fy = np.fft.fftfreq(ny, d)[:, None]
    fx = np.fft.fftfreq(nx, d)[None, :]
    fr = np.hypot(fx, fy)
    spec = np.zeros(img.shape, dtype=complex)
    for j in zip(*np.nonzero(img), strict=True):
        y, x = (j[0] + 0.5) * d, (j[1] + 0.5) * d
        spec += img[j] * otf_slice(fr, system, float(depth[j])) * np.exp(
            -2j * np.pi * (fx * x + fy * y))
    spec *= np.sinc(P * fx) * np.sinc(P * fy)
    yc = (np.arange(ny // k) + 0.5) * P
    xc = (np.arange(nx // k) + 0.5) * P
    ey = np.exp(2j * np.pi * np.fft.fftfreq(ny, d)[None, :] * yc[:, None])   # (H, ny)
    ex = np.exp(2j * np.pi * np.fft.fftfreq(nx, d)[:, None] * xc[None, :])   # (nx, W)
    return (ey @ spec @ ex).real / (ny * nx)


def test_depth_interpolation_against_per_point_defocus():
    rng = _rng(5)
    k = 2
    img = np.zeros((10 * k, 10 * k))
    img[6:14, 6:14] = rng.uniform(0.2, 1.0, (8, 8))
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    depth = 0.5 + 0.2 * xx + 0.05 * yy + rng.uniform(-0.1, 0.1, img.shape)  # 0.4 .. 5.3 mm
    direct = _direct(img, depth, INC, k)
    energy = img.sum() * (P / k) ** 2
    peak = math.pi * (INC.na / INC.wavelength_mm) ** 2      # in-focus PSF peak, 1/mm^2
    ratios, errs = [], []
    for tol in (1e-2, 1e-3, 1e-5):
        interp = form_image(img, INC, P, k, depth_mm=depth, pad_mm=0.0, subpixel_means=False,
                            depth_tol=tol, precision="double")
        # |T_interp - T| <= tol on the disc |f| < 2 NA / lambda of area 4 pi (NA/lambda)^2,
        # so each point's PSF errs by at most 4 tol PSF_0(0): |dI| <= 4 tol peak energy.
        errs.append(np.abs(interp - direct).max())
        ratios.append(errs[-1] / (4 * tol * peak * energy))
    # The bound holds; it is loose (the error is largest at few frequencies and the points'
    # errors partly cancel): measured 0.013, 0.0021, 0.0031 of it, but not vacuous.
    assert all(1e-3 < r < 1 for r in ratios), ratios
    # A finer tolerance is more accurate: spectral convergence in the number of nodes.
    assert errs[2] < 0.1 * errs[1] < 0.01 * errs[0], errs
    # Defocus matters here (8 % of the peak), so the comparison is not trivially passed.
    focus = form_image(img, INC, P, k, pad_mm=0.0, subpixel_means=False, precision="double")
    assert np.abs(focus - direct).max() > 1e3 * errs[2]
    # float32: round-off only, ~1e-7 of the image's peak (the budget: the 12-bit sensor's
    # quantisation step is 2.4e-4 of full scale).
    single = form_image(img, INC, P, k, depth_mm=depth, pad_mm=0.0, subpixel_means=False)
    assert np.abs(single - direct).max() < 1e-5 * direct.max()


def _direct_coherent(field, depth, k):
    """Coherent per-point reference: each sub-pixel's field through its own exact ATF, summed
    as fields on the periodic sub-grid, ``|.|^2`` there (the intensity's band 2 NA / lambda is
    below the sub-grid's Nyquist frequency), then the pixel box and the pixel centres."""
    d = P / k
    ny, nx = field.shape
    fy = np.fft.fftfreq(ny, d)[:, None]
    fx = np.fft.fftfreq(nx, d)[None, :]
    fr = np.hypot(fx, fy)
    spec = np.zeros(field.shape, dtype=complex)
    for j in zip(*np.nonzero(field), strict=True):
        y, x = (j[0] + 0.5) * d, (j[1] + 0.5) * d
        spec += field[j] * coherent_atf(fr, COH, float(depth[j])) * np.exp(
            -2j * np.pi * (fx * x + fy * y))
    inten = np.abs(np.fft.ifft2(spec)) ** 2
    ispec = np.fft.fft2(inten) * np.sinc(P * fx) * np.sinc(P * fy)
    yc = (np.arange(ny // k) + 0.5) * P
    xc = (np.arange(nx // k) + 0.5) * P
    ey = np.exp(2j * np.pi * np.fft.fftfreq(ny, d)[None, :] * yc[:, None])
    ex = np.exp(2j * np.pi * np.fft.fftfreq(nx, d)[:, None] * xc[None, :])
    return (ey @ ispec @ ex).real / (ny * nx)


def test_coherent_depth_interpolation_against_per_point_defocus():
    rng = _rng(6)
    k = 2
    field = np.zeros((10 * k, 10 * k), dtype=complex)
    # A beam tilted within the NA (phase ramp 4 cycles/mm) of random amplitude.
    ramp = np.exp(2j * np.pi * 4.0 * np.arange(8) * P / k)
    field[6:14, 6:14] = rng.uniform(0.2, 1.0, (8, 8)) * ramp[None, :]
    yy, xx = np.mgrid[0:field.shape[0], 0:field.shape[1]]
    depth = -2.0 + 0.2 * xx + 0.05 * yy + rng.uniform(-0.1, 0.1, field.shape)  # -2.1 .. 2.8
    direct = _direct_coherent(field, depth, k)
    errs = []
    for tol in (1e-2, 1e-5):
        interp = form_image(field, COH, P, k, depth_mm=depth, pad_mm=0.0, subpixel_means=False,
                            depth_tol=tol, precision="double")
        errs.append(np.abs(interp - direct).max())
    # |ATF_interp - ATF| <= tol on the pupil of area pi (NA/lambda)^2, so each point's
    # amplitude spread errs by at most tol pi (NA/lambda)^2 and the field by dE <= tol amp,
    # amp = pi (NA/lambda)^2 sum |E| d^2 (which also bounds |E|); |dI| <= dE (2 |E| + dE)
    # <= (2 + tol) tol amp^2.
    amp = math.pi * (COH.na / COH.wavelength_mm) ** 2 * np.abs(field).sum() * (P / k) ** 2
    ratios = [err / ((2 + tol) * tol * amp**2) for tol, err in zip((1e-2, 1e-5), errs,
                                                                      strict=True)]
    # Loose (the error peaks at few frequencies; the bound takes every point at full phase
    # alignment) but not vacuous: measured 1.2e-3 and 4.9e-5.
    assert all(1e-5 < r < 1 for r in ratios), ratios
    assert errs[1] < 1e-3 * errs[0]
    focus = form_image(field, COH, P, k, pad_mm=0.0, subpixel_means=False, precision="double")
    assert np.abs(focus - direct).max() > 1e3 * errs[1]


@pytest.mark.parametrize("n", [10, 14])
def test_coherent_intensity_band_on_small_grids(n):
    # n = 10, 14 px at k = 3: the intensity's band index 2 b + 1 > 2 b of the field's band b
    # would alias on the coarse p / q grid if read; only |q| <= 2 b carry intensity.
    rng = _rng(7)
    k = 3
    field = rng.uniform(0, 1, (n * k, n * k)) * np.exp(1j * rng.uniform(0, 6.3, (n * k, n * k)))
    depth = np.full(field.shape, 1.5)
    direct = _direct_coherent(field, depth, k)
    out = form_image(field, COH, P, k, depth_mm=depth, pad_mm=0.0, subpixel_means=False,
                     precision="double")
    np.testing.assert_allclose(out, direct, rtol=0, atol=1e-12 * direct.max())


@pytest.mark.parametrize("system", [INC, COH])
def test_zero_defocus_reproduces_the_in_focus_image_exactly(system):
    rng = _rng(9)
    k = 3
    img = rng.uniform(0, 1, (6 * k, 7 * k))
    if system.coherent:
        img = img * np.exp(1j * rng.uniform(0, 2 * np.pi, img.shape))
    focus = form_image(img, system, P, k, pad_mm=0.2)
    np.testing.assert_array_equal(form_image(img, system, P, k, np.zeros(img.shape),
                                             pad_mm=0.2), focus)
    # Without defocus a depth map is ignored.
    off = dataclasses.replace(system, defocus=False)
    depth = rng.uniform(4, 6, img.shape)
    np.testing.assert_array_equal(form_image(img, off, P, k, depth, pad_mm=0.2), focus)


@pytest.mark.parametrize("z", [0.0, 2.5])
def test_coherent_two_beam_interference(z):
    n, k = 32, 3
    d = P / k
    size = n * P
    yy, xx = (np.mgrid[0:n * k, 0:n * k] + 0.5) * d
    f1 = np.array([2.0, 0.0]) / size                  # both inside NA / lambda = 13.7 /mm
    f2 = np.array([-3.0, 4.0]) / size
    f3 = np.array([10.0, 0.0]) / size                  # 15.6 /mm: blocked by the stop
    i1, i2, dphi = 0.7, 0.3, 1.1
    field = (math.sqrt(i1) * np.exp(2j * np.pi * (f1[0] * xx + f1[1] * yy))
             + math.sqrt(i2) * np.exp(1j * dphi + 2j * np.pi * (f2[0] * xx + f2[1] * yy))
             + 0.5 * np.exp(2j * np.pi * f3[0] * xx))
    out = form_image(field, COH, P, k, depth_mm=np.full(field.shape, z), pad_mm=0.0,
                     subpixel_means=False, precision="double")
    # Defocus adds W(rho, z) to each plane wave; the pixel box multiplies the fringe by
    # sinc(p dfx) sinc(p dfy); pixel centres at (i + 1/2) p.
    rho = np.hypot(*np.array([f1, f2]).T) / COH.pupil_cutoff
    w1, w2 = defocus_phase(rho, z, COH)     # one depth: one node, the exact transfer
    df = f2 - f1
    yc, xc = (np.mgrid[0:n, 0:n] + 0.5) * P
    fringe = np.cos(2 * np.pi * (df[0] * xc + df[1] * yc) + dphi + w2 - w1)
    expect = i1 + i2 + 2 * math.sqrt(i1 * i2) * np.sinc(P * df[0]) * np.sinc(P * df[1]) * fringe
    # Exact on the FFT grid: round-off only (double precision).
    np.testing.assert_allclose(out, expect, rtol=0, atol=1e-12)


@pytest.mark.parametrize("case", ["shape", "negative", "complex", "k", "depth", "nan", "fill",
                                  "precision", "tol"])
def test_bad_input_gives_one_line_errors(case):
    img = np.ones((6, 6))
    kwargs = {"field": img, "system": INC, "pixel_mm": P, "k": 3}
    if case == "shape":
        kwargs["field"] = np.ones((7, 6))
    elif case == "negative":
        kwargs["field"] = -img
    elif case == "complex":
        kwargs["field"] = img + 0j
    elif case == "k":
        kwargs.update(k=1, field=np.ones((2, 2)))
    elif case == "depth":
        kwargs["depth_mm"] = np.zeros((3, 3))
    elif case == "nan":
        kwargs["field"] = img * np.nan
    elif case == "precision":
        kwargs["precision"] = "half"
    elif case == "tol":
        kwargs["depth_tol"] = 0.0
    else:
        kwargs["fill_factor"] = 1.5
    with pytest.raises(CornersimError) as err:
        form_image(**kwargs)
    assert "\n" not in str(err.value)
