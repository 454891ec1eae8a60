"""The JSON label written beside every rendered image.

A label is deterministic: the same render parameters give byte-identical JSON (no timings,
no dates, no host names). Angles in degrees, lengths in mm, pixel quantities in pixels of the
image (docs/conventions.md).
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from cornersim.io import json_text, write_json
from solver.cube_corner import CubeCorner
from solver.errors import ApertureError
from solver.forward import returned_polygon
from solver.pixel_grid import PixelGrid

#: Identifies the label format.
SCHEMA = "cornersim.render/1"


def ideal_polygon_label(R: np.ndarray, l: float, n: float, t_xy, grid: PixelGrid) -> dict | None:  # noqa: E741
    """The exact forward model's returned-light polygon in pixel coordinates, or None.

    ``vertices_px`` are continuous image coordinates ``(u, v)`` (pixel (u, v) spans
    ``[u, u + 1) x [v, v + 1)``); they are counter-clockwise in the world frame, hence
    clockwise on screen (v grows downwards). None when no light returns.
    """
    try:
        poly = returned_polygon(R, CubeCorner(l, n), t_xy)
    except ApertureError:
        return None
    p = grid.pixel_mm
    return {
        "vertices_px": grid.world_to_pixel(poly.vertices).tolist(),
        "centroid_px": grid.world_to_pixel(poly.centroid).tolist(),
        "edge_normal_angles_deg": np.rad2deg(poly.edge_normal_angles).tolist(),
        "edge_distances_px": (poly.edge_distances / p).tolist(),
        "edge_lines": poly.edge_lines.tolist(),
        "area_px": poly.area / (p * p),
        "n_edges": poly.n_edges,
    }


def dumps(label: dict[str, Any]) -> str:
    """Serialise a label deterministically (the JSON policy of :func:`cornersim.io.json_text`)."""
    return json_text(label)


def write_label(path: str | os.PathLike, label: dict[str, Any]) -> None:
    """Write a label atomically (:func:`cornersim.io.write_json`)."""
    write_json(path, label)


def read_label(path: str | os.PathLike) -> dict[str, Any]:
    """Read a label."""
    with open(path) as f:
        return json.load(f)
