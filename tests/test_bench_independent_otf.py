"""The independent-OTF benchmark's own pieces (benchmarks/bench_independent_otf.py)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import bench_independent_otf as bench
from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon
from solver.imagefit.ghost import first_ghost
from solver.imagefit.lines import ghost_part, lines_of_polygon


def _area(v: np.ndarray) -> float:
    return 0.5 * float(np.sum(v[:, 0] * np.roll(v[:, 1], -1) - np.roll(v[:, 0], -1) * v[:, 1]))


@pytest.mark.parametrize("pose, has_ghost", [((10.0, 20.0, 0.0), True),
                                             ((120.0, 15.0, 40.0), True),
                                             ((300.0, 8.0, 150.0), True),
                                             ((200.0, 35.0, 77.0), False)])
def test_ghost_clip_matches_the_solvers_ghost_region(pose, has_ghost):
    """The benchmark clips ``H ∩ (H + s)`` itself; the solver's ghost_part gives it from the
    lines. Two exact constructions of one convex polygon: the areas agree to rounding
    (1e-9 mm^2 on ~10 mm^2); both empty where the shift exceeds the polygon's width."""
    cube = CubeCorner(3.0, 1.51)
    R = rotation_matrix(*np.deg2rad(pose))
    v = bench._ccw(returned_polygon(R, cube).vertices)
    gh = first_ghost(R, cube)
    mine = bench.clip_convex(v, v + gh.shift)
    ang, off = lines_of_polygon(v)
    part = ghost_part(ang, off, gh.shift)
    theirs = np.zeros((0, 2)) if part is None else np.asarray(part[0])
    a_mine = _area(mine) if len(mine) >= 3 else 0.0
    a_theirs = abs(_area(theirs)) if len(theirs) >= 3 else 0.0
    assert (a_theirs > 0.0) == has_ghost
    assert a_mine == pytest.approx(a_theirs, abs=1e-9)


def test_otf_is_one_at_zero_and_zero_at_the_cutoff():
    """(2/pi)(acos v - v sqrt(1 - v^2)): 1 at v = 0, 0 at v = 1 (2 NA / lambda)."""
    fc = 2.0 * bench.NA / (bench.WAVELENGTH_NM * 1e-6)
    assert bench.otf_circular(0.0, 0.0) == pytest.approx(1.0, abs=1e-15)
    assert bench.otf_circular(fc, 0.0) == pytest.approx(0.0, abs=1e-15)
    assert bench.otf_circular(0.0, 0.5 * fc) == pytest.approx(
        (2 / np.pi) * (np.pi / 3 - 0.5 * np.sqrt(0.75)), abs=1e-15)
