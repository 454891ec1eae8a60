"""The supersampling rule: a finer internal grid moves no edge by more than 1e-3 px."""

import math

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from cornersim.optics import form_image, supersampling_factor
from solver.optics import OpticalSystem
from solver.raster import coverage

P = 0.02                 # the renderer's default pixel pitch, mm
N = 40                   # pixels per side
X0 = 0.3137              # edge position at mid-height, mm
TILT = math.radians(7.0)  # the edge sweeps 3.7 px across the rows: every sub-pixel phase


def _edge_image(system, k):
    """A bright quadrilateral whose left edge is tilted by TILT, exact coverage per sub-pixel.

    For coherent light the input is the sub-pixel mean of the field (amplitude 1 inside),
    which is the coverage itself.
    """
    mid = N * P / 2
    xl = lambda y: X0 + (y - mid) * math.tan(TILT)  # noqa: E731
    verts = np.array([[xl(-1.0), -1.0], [0.62, -1.0], [0.62, N * P + 1], [xl(N * P + 1),
                                                                          N * P + 1]])
    cov = coverage(verts, N * k, N * k, P / k, (mid, mid))
    # The same 1 mm dark margin at every k: its wrap-around is common to both images.
    return form_image(cov, system, P, k, pad_mm=1.0, precision="double")


def _crossings(img):
    """The 50 %-of-plateau crossing of each interior row, px."""
    out = []
    for row in img[5:-5]:
        spline = CubicSpline(np.arange(row.size) + 0.5, row)
        half = 0.5 * np.median(row[int(X0 / P) + 6:int(X0 / P) + 12])
        out.append(brentq(lambda t, s=spline, h=half: s(t) - h, X0 / P - 4, X0 / P + 4))
    return np.array(out)


@pytest.mark.parametrize(("illumination", "coarser_px"), [("incoherent", 2.6e-3),
                                                          ("coherent", 1.2e-3)])
def test_the_default_factor_is_the_smallest_within_a_thousandth_of_a_pixel(illumination,
                                                                           coarser_px):
    system = OpticalSystem(illumination=illumination)
    k = supersampling_factor(system, P)
    ref = _crossings(_edge_image(system, 12))
    moved = np.abs(_crossings(_edge_image(system, k)) - ref).max()
    # Measured 4.1e-4 px (incoherent, k = 3) and 6.6e-4 px (coherent, k = 4).
    assert moved < 1e-3
    # One sub-pixel fewer breaks the criterion (measured 2.6e-3 and 1.2e-3 px), so the rule
    # is not wastefully fine; and the measured shift is not round-off.
    coarser = np.abs(_crossings(_edge_image(system, k - 1)) - ref).max()
    assert 1e-3 < coarser < 2 * coarser_px
    assert moved > 1e-6
