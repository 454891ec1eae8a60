"""Cramér–Rao bound through diffraction-limited optics (solver.crb_optics)."""

from __future__ import annotations

import numpy as np
import pytest
from _solver_images import ideal_image

from solver.crb import fisher_bound, image_jacobian
from solver.crb_optics import optics_image_jacobian
from solver.cube_corner import CubeCorner
from solver.imagefit.model import model_image
from solver.metrics import geodesic_error
from solver.optics import OpticalSystem, optics_transfer
from solver.solve import SolveOptions, solve_array

WAVELENGTH_MM = 632.8e-6
BRIGHT_E = 1.0e4
READ_E = 5.0
POSE = (40.0, 15.0, 5.0)
CUBE = CubeCorner(l=3.0)


def _system(na: float, illumination: str = "incoherent") -> OpticalSystem:
    return OpticalSystem(na=na, illumination=illumination, defocus=False)


def _ratio(grid, R, cube, system, pad_px=None):
    """Optics-aware bound / box-pixel bound of the geodesic error (same light and noise)."""
    box = fisher_bound(image_jacobian(R, grid, cube), BRIGHT_E, read_e=READ_E).geodesic_rms
    if pad_px is None:
        jac = image_jacobian(R, grid, cube, optics=system)
    else:
        jac = optics_image_jacobian(R, grid, cube, system, pad_px=pad_px)
    return fisher_bound(jac, BRIGHT_E, read_e=READ_E).geodesic_rms / box


def test_wide_aperture_approaches_the_box_pixel_bound():
    # Coarse 0.2 mm pixels keep the frequency count small: what matters is lambda / (NA p),
    # the PSF's width in pixels. Padding of 8 px: the PSF is a small fraction of a pixel.
    p = 0.2
    _, grid, R = ideal_image(POSE, CUBE, pixel_mm=p, margin_px=4)
    x = (0.4, 0.2)  # lambda / (NA p)
    inc = [_ratio(grid, R, CUBE, _system(WAVELENGTH_MM / (xi * p)), 8) for xi in x]
    coh = [_ratio(grid, R, CUBE, _system(WAVELENGTH_MM / (xi * p), "coherent"), 8) for xi in x]
    # An incoherent image is a linear blur of the coverage, which never adds information:
    # ratio >= 1 (up to the central differences, 1e-3). Not so for coherent light, whose
    # ringing edge is steeper than the box's (measured 0.999 at lambda / (NA p) = 0.1).
    assert min(inc) > 1.0 - 1e-3, inc
    # Incoherent: the edge spread nears its plateau only as lambda / (pi^2 NA x), so the
    # derivative leaking into the neighbouring pixels, and the excess of the bound, is first
    # order in lambda / (NA p) (with a logarithm over the edges' distances to the pixel
    # boundaries): halving lambda / (NA p) must cut the excess by 1.3 to 2.5 (2 at leading
    # order; measured 1.67), and at 0.2 it is below 20 % (measured 13.7 %).
    assert 1.3 < (inc[0] - 1.0) / (inc[1] - 1.0) < 2.5, inc
    assert inc[1] < 1.2, inc
    # Coherent: the intensity's edge tail oscillates (sin / x) and largely cancels in each
    # pixel: within 2 % of the box-pixel bound at lambda / (NA p) = 0.2 (measured 1.1 %).
    assert coh[1] < 1.02, coh
    assert coh[1] < coh[0], coh


def test_default_stop_at_0p02_mm_loses_information():
    # NA 0.0087 at 0.02 mm: the Gaussian-equivalent sigma 0.235 lambda / NA = 0.85 px
    # (incoherent), 0.73 px (coherent): the edge derivative spreads over some 3 pixels, so
    # the bound rises well above the box-pixel one, but a blur of ~1 px cannot raise it by
    # more than a few times (measured 2.35 incoherent, 1.56 coherent).
    _, grid, R = ideal_image(POSE, CUBE, pixel_mm=0.02)
    inc = _ratio(grid, R, CUBE, _system(0.0087))
    coh = _ratio(grid, R, CUBE, _system(0.0087, "coherent"))
    assert 1.8 < inc < 3.0, inc
    assert 1.2 < coh < 2.0, coh
    # The Gaussian of the same edge slope loses less: it has no long tails (measured 2.01).
    jac = image_jacobian(R, grid, CUBE)
    gauss, box = (fisher_bound(jac, BRIGHT_E, read_e=READ_E, blur=b).geodesic_rms
                  for b in (0.235 * WAVELENGTH_MM / 0.0087 / 0.02, None))
    assert 1.0 < inc / (gauss / box) < 1.5, (inc, gauss / box)


def _dof(cov):
    """Degrees of freedom of ``|omega|^2`` for ``omega ~ N(0, cov)``: ``tr(C)^2 / tr(C^2)``."""
    return float(np.trace(cov) ** 2 / np.trace(cov @ cov))


#: Allowance below the bound beyond the statistics (as tests/test_crb.py): the Gaussian
#: approximation of the Poisson noise and the central-difference derivatives.
BOUND_ALLOWANCE = 0.05


@pytest.mark.slow
@pytest.mark.parametrize("illumination", ["incoherent", "coherent"])
def test_solver_through_the_optics_reaches_the_bound(illumination):
    # The images are the solver's own optical model (solver.imagefit.model_image) with noise,
    # the first ghost included (as in the renders): this checks the fit's statistics
    # (efficiency, levels and the coherent ghost's amplitude as nuisance) against the bound,
    # not the model itself (tests/test_imagefit_fit.py compares it with an independent route).
    n = 30
    cube = CubeCorner(l=2.0)
    system = _system(0.0087, illumination)
    _, grid, R = ideal_image(POSE, cube, pixel_mm=0.02, margin_px=12)
    from solver.forward import returned_polygon
    from solver.imagefit.ghost import first_ghost

    gh = first_ghost(R, cube)
    unit = model_image(returned_polygon(R, cube).vertices, grid, optics_transfer(system),
                       system.cutoff, coherent=system.coherent, ghost_shift=gh.shift,
                       ghost=(0.0, gh.level) if system.coherent else gh.level)
    bound = fisher_bound(image_jacobian(R, grid, cube, optics=system), BRIGHT_E, read_e=READ_E)
    options = SolveOptions(pixel_mm=grid.pixel_mm, center_x=grid.center_x,
                           center_y=grid.center_y, cube=cube, optics=system)
    errors = []
    for seed in range(n):
        rng = np.random.default_rng(np.random.SeedSequence([7, seed]))
        img = rng.poisson(BRIGHT_E * np.maximum(unit, 0.0)) + rng.normal(0.0, READ_E, unit.shape)
        rec = solve_array(img, options, quantization_step=0.0)
        assert rec["status"] == "ok", rec
        errors.append(geodesic_error(R, np.asarray(rec["rotation"], float)))
    rms = float(np.sqrt(np.mean(np.square(errors))))
    ratio = rms / bound.geodesic_rms
    lowest = 1.0 - 3.0 / np.sqrt(2.0 * n * _dof(bound.cov_rotvec)) - BOUND_ALLOWANCE
    # An efficient fit sits at the bound (measured 1.21 incoherent, 1.05 coherent); a bound
    # twice too large gives 0.60 and 0.52, below the lower limit (0.68): it fails.
    assert lowest < ratio < 1.5, (ratio, lowest)
