"""The CubeCorner description: defaults, definitions, range checks."""

import numpy as np
import pytest

from solver.cube_corner import ARCSEC, CubeCorner, edge_directions
from solver.errors import SolverError


def test_defaults_are_the_seed_corner():
    cube = CubeCorner()
    assert (cube.l, cube.n, cube.cut) == (12.1, 1.51, "triangle")
    assert cube == CubeCorner(12.1, 1.51) == CubeCorner(l=12.1, n=1.51)
    assert cube.is_ideal_triangle and CubeCorner(10.0, 1.46).is_ideal_triangle
    assert not CubeCorner(chamfer_mm=0.1).is_ideal_triangle
    assert not CubeCorner(hollow=True).is_ideal_triangle
    np.testing.assert_array_equal(cube.face_normals(), edge_directions())
    np.testing.assert_array_equal(cube.entrance_normal(), [0.0, 0.0, 1.0])


def test_hollow_has_index_one():
    assert CubeCorner(hollow=True).n == 1.0
    assert CubeCorner(hollow=True, n=1.0).n == 1.0
    with pytest.raises(SolverError, match="hollow"):
        CubeCorner(hollow=True, n=1.5)


def test_round_and_hex_default_to_the_largest_cut():
    d = 12.1 / np.sqrt(2)
    assert CubeCorner(cut="round").diameter_mm == pytest.approx(2 * d, rel=1e-15)
    assert CubeCorner(cut="hex").diameter_mm == pytest.approx(2 * d, rel=1e-15)
    # An apex offset uses room: the cut, centred at -offset, still touches the nearest side.
    cube = CubeCorner(cut="round", apex_offset_mm=(0.0, 1.0))  # cut centre below the apex
    assert cube.diameter_mm == pytest.approx(2 * (d - 1.0), rel=1e-14)


def test_dihedral_errors_set_the_angles_between_faces():
    errs = (3.0, -7.0, 12.0)
    f = CubeCorner(dihedral_errors_arcsec=errs).face_normals()
    e = edge_directions()
    for k, err in enumerate(errs):
        i, j = (k + 1) % 3, (k + 2) % 3
        # Interior dihedral angle along e_k: pi - angle between the inward normals.
        angle = np.pi - np.arccos(f[i] @ f[j])
        assert angle - np.pi / 2 == pytest.approx(err * ARCSEC, rel=1e-9)
        # The edge between faces i and j stays close to e_k (first order in the errors).
        edge = np.cross(f[i], f[j])
        edge /= np.linalg.norm(edge)
        assert abs(edge @ e[k]) == pytest.approx(1.0, abs=1e-8)
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), 1.0, rtol=1e-15)


def test_wedge_tilts_the_entrance_normal():
    nw = CubeCorner(wedge_arcsec=36.0, wedge_azimuth_deg=90.0).entrance_normal()
    assert np.arccos(nw[2]) == pytest.approx(36.0 * ARCSEC, rel=1e-6)
    assert abs(nw[0]) < 1e-15 < nw[1]


@pytest.mark.parametrize("kwargs, match", [
    ({"l": 0.0}, "l must be"),
    ({"n": 0.9}, "refractive index"),
    ({"n": 1.0}, "refractive index"),
    ({"cut": "square"}, "cut must be"),
    ({"diameter_mm": 5.0}, "round and hex"),
    ({"apex_offset_mm": (0.1, 0.0)}, "apex offset needs"),
    ({"cut": "round", "diameter_mm": 17.2}, "does not fit"),
    ({"cut": "hex", "diameter_mm": 16.0, "apex_offset_mm": (0.0, 0.8)}, "does not fit"),
    ({"cut": "round", "diameter_mm": -1.0}, "positive"),
    ({"cut": "round", "diameter_mm": 4.0, "apex_offset_mm": (2.5, 0.0)}, "outside"),
    ({"chamfer_mm": -0.1}, ">= 0"),
    ({"chamfer_mm": 9.0}, "wider than a back face"),
    ({"entrance_chamfer_mm": 8.6}, "whole entrance face"),
    ({"cut": "round", "diameter_mm": 6.0, "entrance_chamfer_mm": 3.0}, "whole entrance face"),
    ({"dihedral_errors_arcsec": (1.0, 2.0)}, "three finite"),
    ({"dihedral_errors_arcsec": (1.0, 2.0, 4000.0)}, "within"),
    ({"wedge_arcsec": -1.0}, "wedge_arcsec"),
    ({"wedge_azimuth_deg": float("nan")}, "finite"),
    ({"mount_diameter_mm": 0.0}, "positive"),
    ({"mount_diameter_mm": 2.0, "mount_center_mm": (20.0, 0.0)}, "hides"),
    ({"mount_height_mm": -1.0}, ">= 0"),
])
def test_impossible_geometry_is_one_clear_error(kwargs, match):
    with pytest.raises(SolverError, match=match) as info:
        CubeCorner(**kwargs)
    assert "\n" not in str(info.value)
