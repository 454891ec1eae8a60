"""A chamfered corner through diffraction optics: every method measures it.

The image is made independently of the solver's optical model (tests/_imagefit_images.py:
exact coverage of the polygon less its three dark bands on a 4x finer grid, the analytic
circular-pupil OTF by FFT, 4 x 4 binning) with the first ghost the fit models; the solver
finds the bands with the optics' edge spread, puts their light back through its own model
(:mod:`solver.edge_lines.band_light`) and fits the whole polygon.
"""

from __future__ import annotations

import numpy as np
import pytest
from _imagefit_images import diffraction_image
from _solver_images import frame_grid

from solver.conventions import ARCSEC_PER_RAD, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.edge_lines.band_image import clip_half_plane
from solver.edge_lines.band_light import restored
from solver.edge_lines.bands import BandFit, BandMeasurement
from solver.forward import returned_polygon
from solver.forward_lines import dark_lines
from solver.imagefit.ghost import first_ghost
from solver.metrics import geodesic_error
from solver.optics import OpticalSystem
from solver.solve import SolveOptions, solve_array

PIXEL_MM = 0.02
CUBE = CubeCorner(l=2.0, chamfer_mm=0.06)
POSE_DEG = (35.0, 12.0, 8.0)
SYSTEM = OpticalSystem(defocus=False)  # the independent route images in focus
LEVEL, BIAS = 2000.0, 50.0


def _ghost_region(vertices, shift):
    """``H & (H + s)`` of the convex ccw polygon ``H`` (Sutherland-Hodgman)."""
    piece = np.asarray(vertices, float) + shift
    for i in range(len(vertices)):
        a, b = vertices[i], vertices[(i + 1) % len(vertices)]
        outward = np.array([b[1] - a[1], -(b[0] - a[0])])
        piece = clip_half_plane(piece, outward, float(outward @ a))
    return piece


def _pose_and_grid():
    R = rotation_matrix(*np.deg2rad(POSE_DEG))
    v = returned_polygon(R, CUBE).vertices
    return R, v, frame_grid(v, PIXEL_MM, 30)


@pytest.fixture(scope="module")
def chamfered_image():
    R, v, grid = _pose_and_grid()
    strips = [(d.normal, d.offset, d.half_width) for d in dark_lines(R, CUBE)]
    gh = first_ghost(R, CUBE)
    unit = diffraction_image(v, grid, SYSTEM.na, strips=strips)
    unit += gh.level * diffraction_image(_ghost_region(v, gh.shift), grid, SYSTEM.na)
    return R, grid, BIAS + LEVEL * unit


def test_the_bands_light_put_back_is_the_unchamfered_image():
    # The light of the true bands, through the solver's optical model, added to the
    # independent chamfered image gives the independent image of the whole polygon.
    R, v, grid = _pose_and_grid()
    lines = dark_lines(R, CUBE)
    strips = [(d.normal, d.offset, d.half_width) for d in lines]
    chamfered = diffraction_image(v, grid, SYSTEM.na, strips=strips)
    whole = diffraction_image(v, grid, SYSTEM.na)
    fits = [BandFit(float(np.arctan2(d.normal[1], d.normal[0])), d.offset, d.half_width,
                    np.eye(3), 1.0, 1.0, 0, 0.0) for d in lines]
    bands = BandMeasurement(fits, np.zeros(2), np.zeros((0, 2)), grid, 0.0, 1.0, 0.0)
    back = restored(chamfered, bands, v, grid, SYSTEM)
    # TOLERANCE: the independent route's 4x grid moves an edge by up to ~1e-3 px (the
    # imagefit tests' figure), 1.5e-3 of the level at the edge's slope (a level per ~0.7 px
    # at NA 0.0087, 0.02 mm pixels); the bands' light is a sum of seven such pieces' edges.
    # Without the light put back the difference is the bands' depth, 1.
    assert np.max(np.abs(back - whole)) < 2e-3
    assert np.max(np.abs(chamfered - whole)) > 0.9


@pytest.mark.slow
@pytest.mark.parametrize("method", ["paper", "edge-lines"])
def test_the_seed_methods_measure_a_chamfered_corner_through_the_optics(chamfered_image,
                                                                         method):
    # paper and edge lines take the bands and the polygon of solver.edge_lines.band_light
    # (lsq fits the outline with its bands, solver.outline: tests/test_outline_optics.py).
    R, grid, img = chamfered_image
    opts = SolveOptions(pixel_mm=PIXEL_MM, center_x=grid.center_x, center_y=grid.center_y,
                        cube=CUBE, method=method, optics=SYSTEM)
    rec = solve_array(img, opts)
    assert rec["status"] == "ok", rec["error"]
    err = float(geodesic_error(R, np.array(rec["rotation"]))) * ARCSEC_PER_RAD
    # Noise-free, so what is left is model error. The seed's double bisection stops at a
    # 1-arcsec bracket (0.5 arcsec; measured 0.067). The bands' bias from the polygon's 1/x
    # tails is 0.6-1.3 arcsec of band angle here (1.4 arcsec of pose without its correction);
    # the correction is first order, so a tenth of it may stay (measured: 0.037 arcsec on one
    # band, 0.073 arcsec of pose).
    assert err < (0.5 if method == "paper" else 0.15), err
