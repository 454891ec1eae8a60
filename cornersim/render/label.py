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
from solver.errors import ApertureError, SolverError
from solver.forward import returned_polygon
from solver.pixel_grid import PixelGrid

if TYPE_CHECKING:
    from cornersim.render.params import RenderParams

#: Identifies the label format.
SCHEMA = "cornersim.render/1"


def ideal_polygon_label(R: np.ndarray, l: float, n: float, t_xy, grid: PixelGrid,  # noqa: E741
                        cube: CubeCorner | None = None) -> dict | None:
    """The exact forward model's returned-light polygon in pixel coordinates, or None.

    ``vertices_px`` are continuous image coordinates ``(u, v)`` (pixel (u, v) spans
    ``[u, u + 1) x [v, v + 1)``); they are counter-clockwise in the world frame, hence
    clockwise on screen (v grows downwards). None when no light returns, or when a real
    ``cube``'s region is not a polygon (its ``returned_region`` label says it all).
    """
    try:
        poly = returned_polygon(R, CubeCorner(l, n) if cube is None else cube, t_xy)
    except ApertureError:
        return None
    except SolverError:
        if cube is None:
            raise
        return None  # a curved region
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


def cube_label(params: RenderParams, grid: PixelGrid) -> dict[str, Any]:
    """A real corner's label keys: ``cube`` (the whole :class:`CubeCorner` description, the
    names and units of docs/cube_corners.md) and ``returned_region`` (the exact forward model's
    region, :func:`solver.forward_cut.returned_region`, in pixels; None when no light
    returns); ``dark_lines`` (chamfer bands, :func:`solver.forward_lines.dark_lines`) and
    ``sub_beams`` (dihedral errors: each of the six sub-beams' face order, direction,
    deviation from +z and whether the telecentric stop accepts it,
    :func:`solver.forward_dihedral.sub_beams`) when they apply; and ``refine``, the
    edge-cell refinement used (raised for curved boundaries,
    :func:`cornersim.render.cuts.curved_refine`)."""
    import dataclasses

    from solver.forward_cut import returned_region

    cube = params.corner()
    R = params.rotation()
    t_xy = np.asarray(params.t[:2], float)
    from cornersim.render.renderer import real_corner

    out: dict[str, Any] = {"refine": real_corner(params).get("refine", int(params.refine)),
                           "cube": {k: (list(v) if isinstance(v, tuple) else v)
                                    for k, v in dataclasses.asdict(cube).items()}}
    p = grid.pixel_mm
    try:
        reg = returned_region(R, cube, t_xy)
    except ApertureError:
        out["returned_region"] = None
        return out
    out["returned_region"] = {
        "boundary_px": grid.world_to_pixel(reg.boundary).tolist(),
        "tolerance_px": reg.tolerance_mm / p,
        "corners_px": grid.world_to_pixel(reg.corners).tolist() if len(reg.corners) else [],
        "straight": bool(reg.straight),
        "centroid_px": grid.world_to_pixel(reg.centroid).tolist(),
        "area_px": reg.area / (p * p),
    }
    if cube.chamfer_mm > 0:
        from solver.forward_lines import dark_lines

        out["dark_lines"] = [{"edge": d.edge,
                              "normal_angle_deg": float(np.rad2deg(d.normal_angle)),
                              "offset_mm": d.offset, "half_width_mm": d.half_width}
                             for d in dark_lines(R, cube, t_xy)]
    if any(cube.dihedral_errors_arcsec):
        from solver.forward_dihedral import sub_beams

        out["sub_beams"] = [{"faces": list(b.faces), "direction": b.direction.tolist(),
                             "deviation_arcsec": b.deviation_arcsec,
                             "accepted": bool(b.deviation_arcsec
                                              <= params.acceptance_deg * 3600.0)}
                            for b in sub_beams(R, cube)]
    return out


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
    real = {} if params.cube is None else cube_label(params, grid)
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
        "ideal_polygon": ideal_polygon_label(R, params.l, n, np.asarray(params.t[:2]), grid,
                                             None if params.cube is None else params.corner()),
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
    label.update(real)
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
