"""The Chebyshev depth expansion of the transfer function, against the transfer at dense depths."""

import numpy as np
import pytest
from numpy.polynomial import chebyshev

from solver.optics import (
    DepthExpansion,
    OpticalSystem,
    OpticsError,
    coherent_atf,
    depth_expansion,
    otf_incoherent_focus,
    otf_slice,
)

INC = OpticalSystem()
COH = OpticalSystem(illumination="coherent")


def _transfer(system, f, z):
    return coherent_atf(f, system, z) if system.coherent else otf_slice(f, system, z)


def _max_error(exp: DepthExpansion, z_lo, z_hi):
    """Largest |interpolated - exact| transfer on 97 frequencies x 61 depths (a sample other
    than the one the order was chosen on)."""
    f = np.linspace(0.0, exp.system.cutoff, 97)
    z = np.linspace(z_lo, z_hi, 61)
    coef = exp.coefficients(f)
    approx = chebyshev.chebval(exp.scaled(z), coef).T      # (61, 97)
    exact = np.stack([_transfer(exp.system, f, zi) for zi in z])
    return np.abs(approx - exact).max()


@pytest.mark.parametrize("system", [INC, COH])
@pytest.mark.parametrize("tol", [1e-3, 1e-5])
@pytest.mark.parametrize("span", [(-5.2, 5.2), (1.0, 9.0), (-12.0, 3.0)])
def test_interpolated_transfer_is_within_tolerance_at_dense_depths(system, tol, span):
    exp = depth_expansion(system, *span, tol=tol)
    assert exp.bound <= tol
    err = _max_error(exp, *span)
    assert err <= tol
    # The order is not wastefully high: with one node fewer the error is not far inside the
    # tolerance (the aliasing bound that picks the order overestimates the error).
    if exp.order > 1:
        fewer = DepthExpansion(system, exp.v0, exp.v1, exp.order - 1, tol, 0.0)
        assert _max_error(fewer, *span) > 0.05 * tol


def test_orders_at_the_default_face():
    # l = 12.1 mm at theta = 20 deg: about +-5.2 mm. The incoherent OTF is even in z, so its
    # variable is z^2 and 4 nodes reach 1e-5 (true error 8.5e-7); the ATF needs 9 in z.
    assert depth_expansion(INC, -5.2, 5.2).order == 4
    assert depth_expansion(COH, -5.2, 5.2).order == 9


@pytest.mark.parametrize("system", [INC, COH])
def test_a_single_depth_is_one_exact_node(system):
    f = np.linspace(0.0, system.cutoff, 33)
    exp = depth_expansion(system, 2.5, 2.5)
    assert exp.order == 1
    np.testing.assert_array_equal(exp.coefficients(f)[0], _transfer(system, f, 2.5))
    focus = depth_expansion(system, 0.0, 0.0).coefficients(f)[0]
    expect = coherent_atf(f, system) if system.coherent else otf_incoherent_focus(f, system)
    np.testing.assert_array_equal(focus, expect)


@pytest.mark.parametrize("args", [(1.0, 0.0, 1e-5), (0.0, float("nan"), 1e-5),
                                  (0.0, 1.0, 0.0), (0.0, 1.0, 1.0), (-500.0, 500.0, 1e-5)])
def test_bad_ranges_give_one_line_errors(args):
    with pytest.raises(OpticsError) as err:
        depth_expansion(INC, *args[:2], tol=args[2])
    assert "\n" not in str(err.value)
