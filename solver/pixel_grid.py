"""The image pixel grid of docs/conventions.md: orthographic, telecentric, box pixels.

Pixel ``(u, v)`` (u = column, growing with +x; v = row, growing with -y; (0, 0) top-left)
covers ``x in [x_c + (u - W/2) p, x_c + (u + 1 - W/2) p]`` and
``y in [y_c - (v + 1 - H/2) p, y_c - (v - H/2) p]``, where ``p`` is the pixel pitch in object
space and ``(x_c, y_c)`` the world point at the image centre. Pixel centres sit at half-integer
offsets from the edges: the centre of pixel (u, v) is at continuous image coordinates
``(u + 0.5, v + 0.5)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.errors import SolverError


@dataclass(frozen=True)
class PixelGrid:
    """An orthographic pixel grid.

    Parameters
    ----------
    width, height : int
        Image size W x H in pixels (>= 1).
    pixel_mm : float
        Pixel pitch in object space, mm (> 0).
    center_x, center_y : float
        World point at the image centre, mm.
    """

    width: int
    height: int
    pixel_mm: float = 0.02
    center_x: float = 0.0
    center_y: float = 0.0

    def __post_init__(self) -> None:
        if int(self.width) != self.width or self.width < 1:
            raise SolverError(f"width must be a positive whole number of pixels, got {self.width}")
        if int(self.height) != self.height or self.height < 1:
            raise SolverError(
                f"height must be a positive whole number of pixels, got {self.height}"
            )
        if not np.isfinite(self.pixel_mm) or self.pixel_mm <= 0:
            raise SolverError(f"pixel size must be a positive length in mm, got {self.pixel_mm}")
        if not (np.isfinite(self.center_x) and np.isfinite(self.center_y)):
            raise SolverError("image centre must be finite")

    def world_to_pixel(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Continuous image coordinates ``(u, v)`` of world points ``(x, y)`` (mm), ``(..., 2)``.

        Pixel ``(u, v)`` spans ``[u, u + 1) x [v, v + 1)`` in these coordinates.
        """
        xy = np.asarray(xy, float)
        u = (xy[..., 0] - self.center_x) / self.pixel_mm + self.width / 2.0
        v = (self.center_y - xy[..., 1]) / self.pixel_mm + self.height / 2.0
        return np.stack([u, v], -1)

    def pixel_to_world(self, uv: ArrayLike) -> NDArray[np.float64]:
        """World points ``(x, y)`` (mm) of continuous image coordinates ``(u, v)``, ``(..., 2)``."""
        uv = np.asarray(uv, float)
        x = self.center_x + (uv[..., 0] - self.width / 2.0) * self.pixel_mm
        y = self.center_y - (uv[..., 1] - self.height / 2.0) * self.pixel_mm
        return np.stack([x, y], -1)

    def pixel_centers(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World x of each column centre (W,) and world y of each row centre (H,), mm."""
        u = np.arange(self.width) + 0.5
        v = np.arange(self.height) + 0.5
        x = self.center_x + (u - self.width / 2.0) * self.pixel_mm
        y = self.center_y - (v - self.height / 2.0) * self.pixel_mm
        return x, y

    def pixel_edges(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World x of the W + 1 column edges (increasing) and world y of the H + 1 row edges
        (decreasing: row edge i is the top of row i), mm."""
        x = self.center_x + (np.arange(self.width + 1) - self.width / 2.0) * self.pixel_mm
        y = self.center_y - (np.arange(self.height + 1) - self.height / 2.0) * self.pixel_mm
        return x, y
