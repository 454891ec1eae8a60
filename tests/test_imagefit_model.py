"""The optical image model against an independent route, and its derivatives and strips."""

import numpy as np
import pytest

from solver.imagefit.lines import lines_of_polygon
from solver.imagefit.model import OpticalModel, model_image
from solver.pixel_grid import PixelGrid
from tests._imagefit_images import diffraction_image, hexagon, otf_circular, transfer

NA = 0.0087


@pytest.mark.parametrize("coherent", [False, True])
def test_model_matches_the_independent_route(coherent):
    v = hexagon(1.5)
    grid = PixelGrid(224, 224, 0.02)
    ref = diffraction_image(v, grid, NA, coherent, fft_size=2048)
    tf, fc = transfer(NA, coherent)
    img = model_image(v, grid, tf, fc, coherent=coherent)
    # Both are periodised (the reference with period 10.2 mm, the model 7.0 mm, coherent
    # 9.6 mm): the copies' tails differ. Incoherent edge tail lambda / (pi^2 NA d) ~ 1.5e-4
    # per edge at d ~ 5 mm; coherent amplitude tail 1 / (2 pi^2 (NA / lambda) d) ~ 7e-4, whose
    # cross term with the image is ~1.5e-3 per edge, several edges adding up to ~4x. The
    # reference's own fine-grid aliasing adds ~1e-4 at the edges. The images span [0, 1].
    tol = 6e-3 if coherent else 1e-3
    assert np.max(np.abs(img - ref)) < tol


def test_derivatives_match_finite_differences_with_strips():
    v = hexagon(1.0)
    ang, off = lines_of_polygon(v)
    grid = PixelGrid(128, 128, 0.02)
    tf0, fc = transfer(NA, False)

    def tf1(fx, fy):  # a second, defocus-like transfer: the OTF times a Gaussian
        return otf_circular(fx, fy, NA) * np.exp(-((fx * fx + fy * fy) / 20.0**2))

    strips = [(np.array([[-5, -5], [0.1, -5], [0.1, 5], [-5, 5.0]]), tf0),
              (np.array([[0.1, -5], [5, -5], [5, 5], [0.1, 5.0]]), tf1)]
    model = OpticalModel(grid, (10, 12, 100, 104), tf0, fc, strips=strips)
    S, dS = model.unit_image(ang, off, jac=True)
    h = 1e-6
    for i in range(2 * len(ang)):
        a, o = ang.copy(), off.copy()
        (a if i % 2 == 0 else o)[i // 2] += h
        sp = model.unit_image(a, o)
        (a if i % 2 == 0 else o)[i // 2] -= 2 * h
        sm = model.unit_image(a, o)
        num = (sp - sm) / (2 * h)
        # Central differences: rounding 1e-16 / 1e-6 and truncation h^2 S''' (~1e-9 of the
        # derivative's scale, ~50 per mm for an offset).
        assert np.max(np.abs(num - dS[i])) < 1e-6 * np.max(np.abs(num))


def test_strips_sum_to_the_whole_and_apply_their_own_transfer():
    v = np.array([[-1.0, -0.6], [1.2, -0.6], [1.2, 0.7], [-1.0, 0.7]])  # a rectangle
    grid = PixelGrid(160, 128, 0.02)
    tf0, fc = transfer(NA, False)

    def tf1(fx, fy):
        return otf_circular(fx, fy, NA) * np.exp(-((fx * fx + fy * fy) / 15.0**2))

    left = np.array([[-5, -5], [0.2, -5], [0.2, 5], [-5, 5.0]])
    right = np.array([[0.2, -5], [5, -5], [5, 5], [0.2, 5.0]])
    whole = model_image(v, grid, tf0, fc, pad_px=64)
    same = model_image(v, grid, tf0, fc, pad_px=64, strips=[(left, tf0), (right, tf0)])
    np.testing.assert_allclose(same, whole, rtol=0, atol=1e-12)  # linearity, to rounding
    mixed = model_image(v, grid, tf0, fc, pad_px=64, strips=[(left, tf0), (right, tf1)])
    # By hand: the two rectangles, each through its own transfer.
    a = model_image(np.array([[-1.0, -0.6], [0.2, -0.6], [0.2, 0.7], [-1.0, 0.7]]), grid, tf0,
                    fc, pad_px=64)
    b = model_image(np.array([[0.2, -0.6], [1.2, -0.6], [1.2, 0.7], [0.2, 0.7]]), grid, tf1,
                    fc, pad_px=64)
    np.testing.assert_allclose(mixed, a + b, rtol=0, atol=1e-12)
    assert np.max(np.abs(mixed - whole)) > 1e-3  # the second transfer does blur more


def test_fill_factor_and_levels():
    v = hexagon(1.0)
    grid = PixelGrid(128, 128, 0.02)
    tf, fc = transfer(NA, False)
    full = model_image(v, grid, tf, fc, a=2.0, b=0.5)
    half = model_image(v, grid, tf, fc, a=2.0, b=0.5, fill=0.5)
    # Levels: b + a inside, b outside, up to the diffraction tails: the edge spread approaches
    # its plateau as lambda / (pi^2 NA x) ~ 7e-3 at x = 1 mm, from below inside and from above
    # outside; six edges at 1 to 2.5 mm from the sampled pixels.
    assert 2.5 - 6 * 7e-3 * 2.0 < full[64, 64] < 2.5
    assert 0.5 < full[2, 2] < 0.5 + 6 * 7e-3 * 2.0
    # A smaller active area blurs less: steeper edges, the same flat levels.
    assert np.max(np.abs(np.diff(half, axis=1))) > np.max(np.abs(np.diff(full, axis=1)))
    # PIX(0) = 1 keeps the total light; only the part that the pixel blur moves across the
    # window's border (tails ~1e-4 there, times a fraction of a pixel) differs.
    assert np.sum(half) == pytest.approx(np.sum(full), rel=1e-6)
