"""Sector levels behind analysers, the sector map, and the unpolarised level variation."""

import numpy as np
import pytest

from cornersim.polarization.options import Analyzer, SourcePolarization, WavePlate
from cornersim.polarization.reference import path_matrices, sector_intensities
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.polarization.elements import UNPOLARIZED
from solver.polarization.jones import TRIPS, trip_interfaces, trip_matrices
from solver.polarization.sectors import (
    fresnel_entrance_powers,
    scalar_level,
    sector_levels,
    sector_of_image_points,
    sector_of_pixels,
)

N = 1.51
POSE = np.deg2rad([10.0, 20.0, 0.0])


def test_unpolarized_normal_incidence_is_T_squared_everywhere():
    T = 4 * N / (1 + N) ** 2
    levels = sector_intensities(np.eye(3), N)
    assert np.allclose(list(levels.values()), T**2, atol=1e-14)
    assert scalar_level(np.eye(3), N) == pytest.approx(T**2, abs=1e-14)


def test_levels_add_up_over_orthogonal_states_and_analyzers():
    """Unpolarised = mean of linear:0 and linear:90; analyser a plus a + 90 = no analyser."""
    R = rotation_matrix(*POSE)
    un = sector_intensities(R, N, "silver")
    lin = [sector_intensities(R, N, "silver", polarization=SourcePolarization("linear", a))
           for a in (0.0, 90.0)]
    for trip in TRIPS:
        assert un[trip] == pytest.approx(0.5 * (lin[0][trip] + lin[1][trip]), abs=1e-14)
    src = SourcePolarization("linear", 30.0)
    whole = sector_intensities(R, N, polarization=src)
    parts = [sector_intensities(R, N, polarization=src, analyzer=Analyzer("linear", a))
             for a in (17.0, 107.0)]
    for trip in TRIPS:
        assert whole[trip] == pytest.approx(parts[0][trip] + parts[1][trip], abs=1e-14)


def test_ideal_corner_behind_polarizers_and_an_isolator():
    """A hollow corner of perfect mirrors is the identity: Malus's law behind a polariser; a
    PBS sees nothing, and with a quarter-wave plate at 45 deg crossed twice (a half-wave
    plate) it sees everything that reaches the corner (half of unpolarised light)."""
    eye = trip_matrices(np.eye(3), 1.0, 1e9j, "none")
    assert all(np.allclose(J, np.eye(2), atol=1e-8) for J in eye.values())
    src = SourcePolarization("linear", 20.0)
    from cornersim.polarization.reference import source_coherency

    for analyzer, waveplate, expected in [
            (Analyzer("linear", 20.0), None, 1.0),
            (Analyzer("linear", 80.0), None, np.cos(np.deg2rad(60.0)) ** 2),
            (Analyzer("pbs", 20.0), None, 0.0),
            (Analyzer("pbs", 20.0), WavePlate("quarter", 65.0), 1.0)]:
        out, back = path_matrices(analyzer, waveplate)
        levels = sector_levels(np.eye(3), 1.0, source_coherency(src), 1e9j, "none", out, back)
        assert np.allclose(list(levels.values()), expected, atol=1e-8)
    out, back = path_matrices(Analyzer("pbs", 0.0), WavePlate("quarter", 45.0))
    levels = sector_levels(np.eye(3), 1.0, UNPOLARIZED, 1e9j, "none", out, back)
    assert np.allclose(list(levels.values()), 0.5, atol=1e-8)


def test_sector_map_follows_the_independent_ray_trace():
    """Every trip owns one wedge about the centroid; points on a ray from the centroid keep
    their trip, and the point reflection through the centroid swaps a trip with its reverse
    in the same wedge pair (six wedges, all present)."""
    R = rotation_matrix(*POSE)
    cube = CubeCorner(12.1, N)
    c = returned_polygon(R, cube).centroid
    ang = np.deg2rad(np.arange(0.5, 360.0, 1.0))
    rays = np.stack([np.cos(ang), np.sin(ang)], -1)
    near = sector_of_image_points(R, cube, c + 0.5 * rays)
    far = sector_of_image_points(R, cube, c + 3.0 * rays)
    assert np.all(near >= 0)
    keep = far >= 0
    assert np.mean(near[keep] == far[keep]) > 0.97  # only rays grazing a wedge line differ
    assert set(near.tolist()) == set(range(6))
    # the number of wedge changes around the centroid is six
    assert np.count_nonzero(near != np.roll(near, 1)) == 6
    # the point reflection through the centroid shows the reversed trip
    opposite = sector_of_image_points(R, cube, c - 0.5 * rays)
    assert all(TRIPS[o] == TRIPS[t][::-1] for o, t in zip(opposite, near, strict=True))


def _tir(R):
    return all(abs(abs(f.amp.rs) - 1.0) < 1e-14
               for f in trip_interfaces(R, TRIPS[0], N, None, "fresnel")[1:-1])


@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (95.0, 30.0, 0.0), (85.0, 45.0, 0.0),
                                  (120.0, 30.0, 25.0)])
def test_unpolarized_variation_is_bounded_by_the_entrance_diattenuation(pose):
    """TIR: J = T_out U T_in with U unitary, so each sector's unpolarised level minus the
    scalar product of averages is (2c - 1) ((Ts - Tp)/2)^2 with c = |U_ss|^2 in [0, 1]
    (docs/polarization.md): the issue's +-((Ts - Tp)/2)^2 is the bound, not the spread."""
    R = rotation_matrix(*np.deg2rad(pose))
    assert _tir(R)
    Ts, Tp = fresnel_entrance_powers(np.deg2rad(pose[1]), N)
    bound = ((Ts - Tp) / 2) ** 2
    s = scalar_level(R, N)
    assert s == pytest.approx(((Ts + Tp) / 2) ** 2, rel=1e-13)
    dev = np.array(list(sector_levels(R, N, UNPOLARIZED).values())) - s
    assert np.all(np.abs(dev) <= bound * (1 + 1e-9))
    # ... and the spread is a sizeable part of the bound (not an artefact of a tiny value).
    assert np.abs(dev).max() > 0.2 * bound


def test_whole_sector_pixels_are_six_wedges_of_the_aperture():
    """On a coarse grid: six trips present, each pixel's four corners agree, and the pixels
    counted cover the aperture's area less a band about the six wedge lines and the outline
    (at most ~ (perimeter + 6 radii) x pixel diagonal)."""
    from solver.pixel_grid import PixelGrid

    R = rotation_matrix(*POSE)
    cube = CubeCorner(4.0, N)
    poly = returned_polygon(R, cube)
    grid = PixelGrid(48, 48, 0.2, float(poly.centroid[0]), float(poly.centroid[1]))
    trips = sector_of_pixels(R, cube, grid)
    assert set(np.unique(trips).tolist()) == {-1, 0, 1, 2, 3, 4, 5}
    covered = np.count_nonzero(trips >= 0) * 0.2**2
    v = poly.vertices
    perimeter = np.linalg.norm(np.roll(v, -1, 0) - v, axis=1).sum()
    radius = np.linalg.norm(v - poly.centroid, axis=1).max()
    band = (perimeter + 6 * radius) * 0.2 * np.sqrt(2)
    assert poly.area - band < covered < poly.area


@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (95.0, 30.0, 0.0), (85.0, 45.0, 0.0)])
def test_unpolarized_level_is_the_mixing_formula(pose):
    """The identity behind the bound, exactly: J = D_out J_AR D_in with D diagonal in the
    entrance s/p frame (|D|^2 = Ts, Tp), so level = c (Ts^2 + Tp^2)/2 + (1 - c) Ts Tp with
    c = |s^T J_AR s|^2, s = (-z) x n the entrance face's s direction."""
    R = rotation_matrix(*np.deg2rad(pose))
    Ts, Tp = fresnel_entrance_powers(np.deg2rad(pose[1]), N)
    s = np.array([R[1, 2], -R[0, 2]])
    s /= np.linalg.norm(s)
    levels = sector_levels(R, N, UNPOLARIZED)
    for trip, J in trip_matrices(R, N, None, "ar").items():
        c = abs(s @ J @ s) ** 2
        assert 0.0 <= c <= 1.0
        expected = c * (Ts**2 + Tp**2) / 2 + (1 - c) * Ts * Tp
        assert levels[trip] == pytest.approx(expected, abs=1e-13)


def test_reversed_trips_have_equal_unpolarized_levels():
    """J(reverse) = J^T keeps tr(J J^H): unpolarised, the six sectors show three levels, the
    sector and its point reflection through the centroid alike (any back face)."""
    from solver.polarization.sectors import scalar_model_error

    for back in (None, 0.1352 + 3.9858j, 1.3729 + 7.6177j):
        err = scalar_model_error(rotation_matrix(*POSE), N, back)
        for trip in TRIPS:
            assert err[trip] == pytest.approx(err[trip[::-1]], abs=1e-13)


@pytest.mark.parametrize("coating", ["tir", "silver", "aluminium"])
@pytest.mark.parametrize("pose", [(10.0, 20.0, 0.0), (0.0, 30.0, 0.0), (40.0, 45.0, 5.0)])
def test_scalar_level_is_the_renderers_product(coating, pose):
    """scalar_level is the renderer's model: cornersim.render.coatings' unpolarised
    reflectances at the angles of the refracted beam on each face (solver.forward), and
    1 - R through the entrance face both ways. (0, 30, 0) has a face below the critical angle."""
    from cornersim.polarization.reference import back_face_index
    from cornersim.render.coatings import back_face_reflectance, fresnel_dielectric
    from solver.cube_corner import edge_directions
    from solver.forward import refracted_direction_body

    R = rotation_matrix(*np.deg2rad(pose))
    d = refracted_direction_body(R, N)
    cos_k = np.abs(edge_directions() @ d)
    product = float(np.prod(back_face_reflectance(coating, cos_k, N, 632.8)))
    product *= float(1.0 - fresnel_dielectric(np.array(R[2, 2]), N)) ** 2
    assert scalar_level(R, N, back_face_index(coating)) == pytest.approx(product, rel=1e-12)
