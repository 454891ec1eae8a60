"""The pure-numpy splatting of leaves into pixels (cornersim.render.splat), without Mitsuba.

Known answers are chosen on dyadic coordinates, so that every overlap and product is exact in
float64 and the expected pixels compare with ``==``. Elsewhere the reference is the product of
the footprint's 1-D overlaps with each pixel column and row, computed independently here; the
two differ only by float64 rounding of a few additions per pixel (~1e-16 relative), so 1e-12
of the total power is a bound with a wide margin and still far below any misplaced footprint
(which moves at least a rounding-free fraction of a leaf's power, here >= 1e-3).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cornersim.render.splat import accumulate, accumulate_clipped, halfplane_area

#: Float64 rounding bound, relative to the total power splatted (see the module docstring).
ROUNDING = 1e-12


def _grid(W: int, H: int, p: float, x0: float, y_top: float) -> dict:
    return {"p": p, "W": W, "H": H, "x0": x0, "y_top": y_top}


def _leaves(x, y, value) -> tuple[np.ndarray, ...]:
    x, y, value = (np.atleast_1d(np.asarray(a, dtype=np.float64)) for a in (x, y, value))
    return np.arange(x.size), x, y, value


def _reference(grid: dict, x, y, value, s: float) -> np.ndarray:
    """Each leaf's square of side s (mm) centred on (x, y), overlapped with every pixel."""
    p, W, H = grid["p"], grid["W"], grid["H"]
    S = s / p
    u_lo = (np.asarray(x) - grid["x0"]) / p - 0.5 * S
    v_lo = (grid["y_top"] - np.asarray(y)) / p - 0.5 * S
    cols, rows = np.arange(W), np.arange(H)

    def overlap(lo, cells):
        return np.clip(np.minimum(cells[None, :] + 1.0, lo[:, None] + S)
                       - np.maximum(cells[None, :], lo[:, None]), 0.0, None)

    ou, ov = overlap(u_lo, cols), overlap(v_lo, rows)
    return np.einsum("n,nv,nu->vu", np.asarray(value) / (S * S), ov, ou).ravel()


def _random_leaves(rng: np.random.Generator, grid: dict, n: int, margin: float):
    """n leaves with exit points at least ``margin`` (mm) inside the image (or outside it
    when negative)."""
    W, H, p = grid["W"], grid["H"], grid["p"]
    x = rng.uniform(grid["x0"] + margin, grid["x0"] + W * p - margin, n)
    y = rng.uniform(grid["y_top"] - H * p + margin, grid["y_top"] - margin, n)
    return x, y, rng.uniform(0.1, 2.0, n)


def test_a_leaf_of_known_footprint_lands_in_the_right_pixels_with_the_right_weights():
    grid = _grid(4, 4, 1.0, 0.0, 4.0)
    # Footprint of side 1 centred at pixel coordinates (1.25, 2.75): u in [0.75, 1.75],
    # v in [2.25, 3.25]; column overlaps 1/4, 3/4, row overlaps 3/4, 1/4; power 2.
    image = np.zeros(16)
    accumulate(image, grid, _leaves(1.25, 4.0 - 2.75, 2.0), None, 1.0)
    want = np.zeros((4, 4))
    want[2, 0], want[2, 1], want[3, 0], want[3, 1] = 0.375, 1.125, 0.125, 0.375
    np.testing.assert_array_equal(image.reshape(4, 4), want)
    # A footprint smaller than a pixel and inside it puts all its power there.
    image = np.zeros(16)
    accumulate(image, grid, _leaves(2.5, 4.0 - 1.5, 0.75), None, 0.5)
    want = np.zeros((4, 4))
    want[1, 2] = 0.75
    np.testing.assert_array_equal(image.reshape(4, 4), want)
    # On the left border half the footprint falls outside the image and is dropped.
    image = np.zeros(16)
    accumulate(image, grid, _leaves(0.0, 4.0 - 1.5, 1.0), None, 1.0)
    want = np.zeros((4, 4))
    want[1, 0] = 0.5
    np.testing.assert_array_equal(image.reshape(4, 4), want)


@pytest.mark.parametrize(("W", "H", "n"), [(64, 48, 40), (8, 6, 600)])
@pytest.mark.parametrize("cells_per_pixel", [1.0, 2.0, 3.0, 1 / 0.37, 1 / 1.5, 1 / 3.0, 0.23])
def test_random_leaves_match_the_pixel_overlap_reference(W, H, n, cells_per_pixel):
    # (64, 48, 40): few leaves, np.add.at; (8, 6, 600): many, the shifted bincounts.
    grid = _grid(W, H, 0.25, -1.0, 0.5)
    s = grid["p"] / cells_per_pixel
    rng = np.random.default_rng(11)
    x, y, value = _random_leaves(rng, grid, n, -0.5 * s)  # some straddle the border
    image = np.zeros(W * H)
    accumulate(image, grid, _leaves(x, y, value), None, s)
    want = _reference(grid, x, y, value, s)
    np.testing.assert_allclose(image, want, rtol=0, atol=ROUNDING * value.sum())
    assert image.min() >= 0.0


@pytest.mark.parametrize(("W", "H", "n"), [(64, 48, 40), (8, 6, 600)])
def test_total_weight_is_conserved(W, H, n):
    grid = _grid(W, H, 0.25, -1.0, 0.5)
    s = grid["p"] / 2.0
    x, y, value = _random_leaves(np.random.default_rng(5), grid, n, 0.5 * s)  # all inside
    image = np.zeros(W * H)
    accumulate(image, grid, _leaves(x, y, value), None, s)
    assert abs(image.sum() - value.sum()) <= ROUNDING * value.sum()


def test_same_bits_on_repeated_calls():
    grid = _grid(8, 6, 0.25, -1.0, 0.5)
    x, y, value = _random_leaves(np.random.default_rng(2), grid, 600, -0.05)
    images = []
    for _ in range(3):
        image = np.zeros(48)
        accumulate(image, grid, _leaves(x, y, value), None, 0.125)
        images.append(image.tobytes())
    assert images[0] == images[1] == images[2]


def test_leaf_order_changes_the_image_by_rounding_only():
    # Float addition is not associative, so the bits depend on the leaves' order (the
    # integrator fixes it); the values do not.
    grid = _grid(8, 6, 0.25, -1.0, 0.5)
    rng = np.random.default_rng(9)
    x, y, value = _random_leaves(rng, grid, 600, 0.0)
    order = rng.permutation(x.size)
    a, b = np.zeros(48), np.zeros(48)
    accumulate(a, grid, _leaves(x, y, value), None, 0.125)
    accumulate(b, grid, _leaves(x[order], y[order], value[order]), None, 0.125)
    np.testing.assert_allclose(a, b, rtol=0, atol=ROUNDING * value.sum())


def test_keep_selects_the_leaves_splatted():
    grid = _grid(8, 6, 0.25, -1.0, 0.5)
    x, y, value = _random_leaves(np.random.default_rng(4), grid, 100, 0.0)
    keep = np.arange(100) % 3 == 0
    a, b = np.zeros(48), np.zeros(48)
    accumulate(a, grid, _leaves(x, y, value), keep, 0.25)
    accumulate(b, grid, _leaves(x[keep], y[keep], value[keep]), None, 0.25)
    np.testing.assert_array_equal(a, b)


def test_halfplane_area_known_answers():
    one, zero = np.ones(1), np.zeros(1)
    cases = [  # (ax, ay, c) over the unit square, and the exact area
        ((1.0, 0.0, 0.25), 0.25),  # x <= 1/4
        ((0.0, -1.0, -0.75), 0.25),  # y >= 3/4
        ((1.0, 1.0, 1.0), 0.5),  # below the diagonal
        ((1.0, 1.0, 0.5), 0.125),  # a corner triangle
        ((-2.0, -2.0, -3.0), 0.125),  # the opposite corner
        ((0.0, 0.0, 0.0), 1.0),  # no line: everything ...
        ((0.0, 0.0, -1.0), 0.0),  # ... or nothing
    ]
    for (ax, ay, c), want in cases:
        got = halfplane_area(zero, one, zero, one, ax * one, ay * one, c * one)
        assert got[0] == want, (ax, ay, c)
    # An empty rectangle has no area whatever the line.
    assert halfplane_area(one, zero, zero, one, one, one, 5 * one)[0] == 0.0


def test_halfplane_area_against_fine_sampling():
    rng = np.random.default_rng(7)
    n = 40
    x0, y0 = rng.uniform(-1, 0, n), rng.uniform(-1, 0, n)
    x1, y1 = x0 + rng.uniform(0, 1, n), y0 + rng.uniform(0, 1, n)
    ax, ay, c = rng.normal(size=n), rng.normal(size=n), 0.5 * rng.normal(size=n)
    ax[:5] = 0.0  # lines parallel to an axis
    ay[5:10] = 0.0
    ax[10:15] *= 1e-12  # and nearly so
    got = halfplane_area(x0, x1, y0, y1, ax, ay, c)
    m = 1000
    u = (np.arange(m) + 0.5) / m
    for i in range(n):
        X = x0[i] + (x1[i] - x0[i]) * u[:, None]
        Y = y0[i] + (y1[i] - y0[i]) * u[None, :]
        want = np.mean(ax[i] * X + ay[i] * Y <= c[i]) * (x1[i] - x0[i]) * (y1[i] - y0[i])
        assert abs(got[i] - want) < 2.0 / m  # the sampling's own error along the line


@pytest.mark.parametrize(("sgn", "pixel"), [(1.0, 2), (-1.0, 3)])
def test_clipped_splat_puts_the_part_on_the_side_the_exit_sign_says(sgn, pixel):
    # A footprint of one pixel centred on the boundary between pixels 2 and 3 of row 1, cut
    # along x = 0 (entry offsets dx <= 0): a translation (sgn +1) keeps the part on the left,
    # a point reflection (sgn -1) carries it to the right. Half the power, all in one pixel.
    grid = _grid(6, 4, 1.0, 0.0, 4.0)
    image = np.zeros(24)
    accumulate_clipped(image, grid, np.array([3.0]), np.array([4.0 - 1.5]), np.array([2.0]),
                       np.array([sgn]), 1.0, np.ones(1), np.zeros(1), np.zeros(1))
    want = np.zeros((4, 6))
    want[1, pixel] = 1.0
    np.testing.assert_array_equal(image.reshape(4, 6), want)


def test_a_footprint_wider_than_a_pixel_lands_with_its_1d_overlaps():
    # Side 3 px (cells of the camera splatted onto a 3x finer grid) centred at pixel
    # coordinates (2.75, 2.5): u in [1.25, 4.25] overlaps columns 1..4 by 3/4, 1, 1, 1/4;
    # v in [1, 4] covers rows 1..3 fully. Power 9 (one unit per pixel covered).
    grid = _grid(6, 5, 1.0, 0.0, 5.0)
    image = np.zeros(30)
    accumulate(image, grid, _leaves(2.75, 5.0 - 2.5, 9.0), None, 3.0)
    want = np.zeros((5, 6))
    want[1:4, 1:5] = [0.75, 1.0, 1.0, 0.25]
    np.testing.assert_array_equal(image.reshape(5, 6), want)
    # Half of it off the top border: the rows outside the image are dropped.
    image = np.zeros(30)
    accumulate(image, grid, _leaves(2.75, 5.0 - 0.5, 9.0), None, 3.0)
    want = np.zeros((5, 6))
    want[0:2, 1:5] = [0.75, 1.0, 1.0, 0.25]
    np.testing.assert_array_equal(image.reshape(5, 6), want)


@pytest.mark.parametrize("s", [0.1, 0.4, 0.75])
def test_clipped_splat_without_a_line_is_the_whole_footprint(s):
    # s = 0.4 and 0.75 mm are footprints 1.6 and 3 pixels wide.
    grid = _grid(8, 6, 0.25, -1.0, 0.5)
    x, y, value = _random_leaves(np.random.default_rng(8), grid, 30, 0.0)
    a, b = np.zeros(48), np.zeros(48)
    accumulate(a, grid, _leaves(x, y, value), None, s)
    n = x.size
    accumulate_clipped(b, grid, x, y, value, np.ones(n), s, np.zeros(n), np.zeros(n),
                       np.ones(n))
    np.testing.assert_allclose(a, b, rtol=0, atol=ROUNDING * value.sum())


def test_clipped_splat_conserves_and_places_the_part():
    # A cell's two sides, splatted separately, add up to the whole cell's splat.
    W = H = 6
    grid = {"p": 0.2, "W": W, "H": H, "x0": -0.6, "y_top": 0.6}
    rng = np.random.default_rng(3)
    s = 0.05
    for sgn in (-1.0, 1.0):
        for _ in range(20):
            cx, cy = rng.uniform(-0.3, 0.3, 2)
            gx, gy = rng.normal(size=2)
            h = 0.3 * s * rng.normal()
            one = np.zeros(W * H)
            args = (np.array([cx]), np.array([cy]), np.array([1.0]), np.array([sgn]), s)
            accumulate_clipped(one, grid, *args, np.array([gx]), np.array([gy]),
                               np.array([h]))
            accumulate_clipped(one, grid, *args, -np.array([gx]), -np.array([gy]),
                               -np.array([h]))
            whole = np.zeros(W * H)
            accumulate_clipped(whole, grid, *args, np.zeros(1), np.zeros(1), np.ones(1))
            np.testing.assert_allclose(one, whole, atol=1e-12)
            assert abs(whole.sum() - 1.0) < 1e-12


def test_splat_and_the_render_package_import_without_mitsuba():
    code = ("import sys, cornersim.render, cornersim.render.splat\n"
            "print(','.join(sorted(m for m in sys.modules\n"
            "                      if m.split('.')[0] in ('mitsuba', 'drjit'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


def test_clipped_splat_of_a_wide_footprint_keeps_the_side_of_the_line():
    # A footprint of 2 x 2 pixels covering columns 2-3, rows 1-2, cut along its vertical
    # midline: the translation keeps columns 2, the point reflection carries it to column 3;
    # each half holds half the power, a quarter in each of its two pixels.
    grid = _grid(6, 4, 1.0, 0.0, 4.0)
    for sgn, col in ((1.0, 2), (-1.0, 3)):
        image = np.zeros(24)
        accumulate_clipped(image, grid, np.array([3.0]), np.array([4.0 - 2.0]),
                           np.array([4.0]), np.array([sgn]), 2.0, np.ones(1), np.zeros(1),
                           np.zeros(1))
        want = np.zeros((4, 6))
        want[1:3, col] = 1.0
        np.testing.assert_array_equal(image.reshape(4, 6), want)
