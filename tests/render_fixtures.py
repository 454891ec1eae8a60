"""Helpers shared by the renderer's tests (closed-form expectations, edge measurements)."""

from __future__ import annotations

import numpy as np

from cornersim.render import RenderParams, render
from cornersim.render.coatings import back_face_reflectance, fresnel_dielectric
from solver.cube_corner import CubeCorner, edge_directions
from solver.forward import refracted_direction_body, returned_polygon
from solver.pixel_grid import PixelGrid
from solver.raster import coverage


def primary_level(p: RenderParams) -> float:
    """Closed-form level of the primary image.

    Entrance transmittance twice (reciprocity makes the exit one equal), times the three
    back-face reflectances. Reflections in mutually orthogonal faces only flip the signs of
    the direction's components along the other faces' normals, so the incidence cosine on
    face k is |d . e_k| whatever the order of the faces: the level is uniform.
    """
    R = p.rotation()
    n = p.index()
    d = refracted_direction_body(R, n)
    t = 0.0 if p.ar_coating else fresnel_dielectric(np.array(R[2, 2]), n)
    T = 1.0 - t
    cos_k = np.abs(edge_directions() @ d)
    r = back_face_reflectance(p.coating, cos_k, n, p.wavelength_nm)
    if p.ar_coating:
        T = 1.0
    return float(T * T * np.prod(r))


def ideal(p: RenderParams) -> tuple[np.ndarray, object, PixelGrid]:
    """Exact-coverage image of the forward model's polygon, the polygon, and the grid."""
    grid = PixelGrid(p.width, p.height, p.pixel_mm, *p.center)
    poly = returned_polygon(p.rotation(), CubeCorner(p.l, p.index()), np.asarray(p.t[:2]))
    return coverage(poly.vertices, p.width, p.height, p.pixel_mm, p.center), poly, grid


def edge_offsets(img: np.ndarray, cov: np.ndarray, poly, grid: PixelGrid,
                 band_px: float = 2.5, margin_px: float = 3.0) -> np.ndarray:
    """Outward offset (px) of each rendered edge relative to the ideal one.

    For each edge, the area difference (rendered - ideal, in px^2) inside a band of
    ``band_px`` around the edge, away from its ends by ``margin_px``, divided by the length
    of edge inside the band.
    """
    x, y = grid.pixel_centers()
    X, Y = np.meshgrid(x, y)
    pts = np.stack([X, Y], -1) / grid.pixel_mm
    V = poly.vertices / grid.pixel_mm
    out = []
    for k in range(V.shape[0]):
        a, b = V[k - 1], V[k]
        t = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([t[1], -t[0]])  # outward for a ccw polygon
        s = (pts - a) @ t
        h = (pts - a) @ nrm
        length = np.linalg.norm(b - a) - 2 * margin_px
        sel = (np.abs(h) <= band_px) & (s >= margin_px) & (s <= margin_px + length)
        out.append(float(np.sum((img - cov)[sel]) / length))
    return np.array(out)


def render_normalised(p: RenderParams):
    """Render and divide by the closed-form primary level."""
    img, label = render(p)
    return img / primary_level(p), label


def render_with_integrator(p: RenderParams, **props) -> np.ndarray:
    """Render ``p`` with the specular integrator's plugin properties overridden by ``props``
    (e.g. ``intersect="mesh"``); returns the float32 image."""
    from cornersim.render import integrator_dict, scene_spec, select_variant

    select_variant(p.variant)
    import mitsuba as mi

    from cornersim.render.scene import load_scene

    scene = load_scene(scene_spec(p), "specular")
    integrator = mi.load_dict({**integrator_dict(p), **props})
    img = mi.render(scene, integrator=integrator, spp=int(p.samples()))
    return np.array(img, dtype=np.float32).reshape(p.height, p.width)
