"""The JSON label written beside every rendered image.

A label is deterministic: the same render parameters give byte-identical JSON (no timings,
no dates, no host names). Angles in degrees, lengths in mm, pixel quantities in pixels of the
image (docs/conventions.md).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

import numpy as np

from cornersim import __version__
from cornersim.io import write_json
from cornersim.render import coatings
from solver.cube_corner import CubeCorner
from solver.errors import ApertureError
from solver.forward import returned_polygon
from solver.pixel_grid import PixelGrid

if TYPE_CHECKING:
    from cornersim.render.params import RenderParams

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


def make_label(params: RenderParams, variant: str) -> dict[str, Any]:
    """The deterministic label of a render."""
    import drjit
    import mitsuba

    R = params.rotation()
    grid = PixelGrid(int(params.width), int(params.height), params.pixel_mm,
                     float(params.center[0]), float(params.center[1]))
    n = params.index()
    metal = None if params.coating == "tir" else coatings.metal_index(
        params.coating, params.wavelength_nm)
    label = {
        "schema": SCHEMA,
        "angles_deg": {"phi": params.phi_deg, "theta": params.theta_deg,
                       "gamma": params.gamma_deg},
        "R": R.tolist(),
        "t_mm": list(map(float, params.t)),
        "l_mm": params.l,
        "n": n,
        "glass": params.glass,
        "wavelength_nm": params.wavelength_nm,
        "coatings": {"back": params.coating,
                     "entrance": "ar" if params.ar_coating else "uncoated",
                     "metal_index": None if metal is None else [metal.real, metal.imag]},
        "acceptance_deg": params.acceptance_deg,
        "pixel_mm": params.pixel_mm,
        "width": int(params.width),
        "height": int(params.height),
        "image_center_mm": list(map(float, params.center)),
        "beam": {"profile": "gaussian" if params.beam_radius_mm > 0 else "uniform",
                 "radius_1e2_mm": params.beam_radius_mm or None,
                 "center_mm": list(map(float, params.beam_center))},
        "normalisation": "1.0 = the whole incident beam returned losslessly",
        "ideal_polygon": ideal_polygon_label(R, params.l, n, np.asarray(params.t[:2]), grid),
        "spp": int(params.samples()),
        "integrator": params.integrator,
        "round_trips": int(params.round_trips),
        "refine": int(params.refine) if params.integrator == "specular" else None,
        "variant": variant,
        "versions": {"cornersim": __version__, "mitsuba": mitsuba.__version__,
                     "drjit": drjit.__version__},
        "seed": int(params.seed),
    }
    if params.polarized():  # new keys only: a scalar render's label is as before
        label["polarization"] = polarization_label(params)
    return label


def polarization_label(params: RenderParams) -> dict[str, Any]:
    """The label's ``polarization`` entry: the options as given and the model used."""
    return {
        "source": params.polarization or "unpolarized",
        "analyzer": params.analyzer or "none",
        "waveplate": params.waveplate,
        "model": "jones",
        "angles": "image plane, degrees from +x toward +y",
    }


def write_label(path: str | os.PathLike, label: dict[str, Any]) -> None:
    """Write a label atomically (:func:`cornersim.io.write_json`)."""
    write_json(path, label)
