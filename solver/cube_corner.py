"""The ideal solid glass cube corner in its body frame (docs/conventions.md).

Apex at the origin; the entrance face is the plane ``z_b = l`` with outward normal ``+z_b``.
The three edges from the apex are mutually orthogonal unit vectors
``e_k = (sqrt(2/3) cos a_k, sqrt(2/3) sin a_k, 1/sqrt(3))`` with ``a_k = 90, 210, 330 deg``; the
back faces are spanned by pairs of edges, so the face opposite edge ``e_k`` has normal ``e_k``.
The entrance face is the equilateral triangle with vertices ``l sqrt(3) e_k``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError

#: Azimuths (radians) of the three edges e_k in the body xy plane.
EDGE_AZIMUTHS = np.deg2rad([90.0, 210.0, 330.0])

#: Azimuths (radians) of the outward normals of the entrance triangle's sides, in body xy.
#: Side k lies opposite the vertex of edge k: normal azimuth a_k + 180 deg = 270, 30, 150 deg.
#: Side 0 is the "lower edge", parallel to x_b.
SIDE_NORMAL_AZIMUTHS = np.deg2rad([270.0, 30.0, 150.0])

#: The seed paper's apex-to-entrance-face distance (mm) and refractive index at 632.8 nm.
DEFAULT_L_MM = 12.1
DEFAULT_N = 1.51


@dataclass(frozen=True)
class CubeCorner:
    """An ideal solid cube corner.

    Parameters
    ----------
    l : float
        Distance from the apex to the entrance face, mm (> 0).
    n : float
        Refractive index of the glass at the working wavelength (> 1).
    """

    l: float = DEFAULT_L_MM  # noqa: E741 - the seed paper's and the conventions' name
    n: float = DEFAULT_N

    def __post_init__(self) -> None:
        if not np.isfinite(self.l) or self.l <= 0:
            raise SolverError(f"l must be a positive length in mm, got {self.l}")
        if not np.isfinite(self.n) or self.n <= 1:
            raise SolverError(f"n must be a refractive index > 1, got {self.n}")

    @property
    def inradius(self) -> float:
        """Inradius ``d = l / sqrt(2)`` of the entrance triangle, mm."""
        return self.l / np.sqrt(2.0)

    @property
    def circumradius(self) -> float:
        """Circumradius ``l sqrt(2)`` of the entrance triangle, mm."""
        return self.l * np.sqrt(2.0)

    def edge_directions(self) -> NDArray[np.float64]:
        """Unit edge directions ``e_k`` (rows), body frame, shape ``(3, 3)``."""
        return edge_directions()

    def entrance_vertices(self) -> NDArray[np.float64]:
        """Entrance-face vertices ``l sqrt(3) e_k`` (rows), body frame, mm, shape ``(3, 3)``."""
        return self.l * np.sqrt(3.0) * edge_directions()

    def side_normals(self) -> NDArray[np.float64]:
        """Outward unit normals of the entrance triangle's sides in body xy, shape ``(3, 2)``."""
        return np.stack([np.cos(SIDE_NORMAL_AZIMUTHS), np.sin(SIDE_NORMAL_AZIMUTHS)], -1)


def edge_directions() -> NDArray[np.float64]:
    """Unit edge directions ``e_k`` of the cube corner (rows), body frame, shape ``(3, 3)``."""
    r = np.sqrt(2.0 / 3.0)
    return np.stack(
        [r * np.cos(EDGE_AZIMUTHS), r * np.sin(EDGE_AZIMUTHS), np.full(3, 1.0 / np.sqrt(3.0))], -1
    )
