"""Image points of the tolerance study: the exact region rasterised, solved from pixels.

``--images`` adds, for every imperfection whose image the exact forward model gives, a row per
method solved by the full solver (:func:`solver.solve.solve_array`) from the region rasterised
with exact pixel coverage (:func:`solver.raster.coverage`, box pixels, no noise, no blur) at
:data:`PIXEL_MM`. The dark bands of a chamfer are cut out by inclusion-exclusion (the region
and each band are convex, so every piece is a convex polygon). A curved region (a mount's arcs)
is rasterised from its outline at :data:`CURVED_DIRECTIONS` directions (chord error below
1e-3 mm, 0.05 px, for outlines of radius 10 mm), since the exact 2048-point outline costs about
a minute per image. Dihedral errors have no image here: their six sub-beams need the renderer
(``--source render``, not yet).
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward_cut import returned_region
from solver.forward_lines import dark_lines
from solver.raster import coverage
from solver.solve import SolveOptions, solve_array

#: Pixel pitch of the image points, mm (the project's default).
PIXEL_MM = 0.02
#: Border of empty pixels round the region.
BORDER_PX = 12
#: Outline directions of a curved region's raster.
CURVED_DIRECTIONS = 256


def clip(poly: NDArray, normal: NDArray, offset: float) -> NDArray:
    """The part of convex polygon ``poly`` (k, 2) with ``normal . p <= offset``."""
    out = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        fa, fb = normal @ a - offset, normal @ b - offset
        if fa <= 0:
            out.append(a)
        if fa * fb < 0:
            out.append(a + fa / (fa - fb) * (b - a))
    return np.array(out).reshape(-1, 2)


def _pieces(R: NDArray, cube: CubeCorner) -> tuple[list[tuple[int, NDArray]], NDArray]:
    """Signed convex pieces whose coverages sum to the image, and the outline."""
    region = returned_region(R, cube)
    if not region.straight:
        region = returned_region(R, cube, n_directions=CURVED_DIRECTIONS)
    poly = region.boundary
    pieces = [(1, poly)]
    if cube.chamfer_mm > 0:
        bands = []
        for line in dark_lines(R, cube):
            h = line.half_width
            bands.append([(line.normal, line.offset + h), (-line.normal, -(line.offset - h))])
        for r in (1, 2, 3):
            for combo in itertools.combinations(bands, r):
                p = poly
                for band in combo:
                    for nrm, off in band:
                        p = clip(p, nrm, off)
                if len(p) >= 3:
                    pieces.append(((-1) ** r, p))
    return pieces, poly


def solve_image(R: NDArray, cube: CubeCorner, assumed: CubeCorner,
                method: str) -> tuple[NDArray | None, str]:
    """Rotation solved from the rasterised exact image of ``cube`` at ``R`` (None where the
    solver gives none) and the solver's error text ("" when it solved)."""
    pieces, poly = _pieces(R, cube)
    lo, hi = poly.min(axis=0), poly.max(axis=0)
    size = 2 * (int(np.ceil(np.max(hi - lo) / (2 * PIXEL_MM))) + BORDER_PX)
    centre = np.round(0.5 * (lo + hi) / PIXEL_MM) * PIXEL_MM
    img = np.zeros((size, size))
    for sign, p in pieces:
        img += sign * coverage(p, size, size, PIXEL_MM, centre)
    opts = SolveOptions(pixel_mm=PIXEL_MM, center_x=float(centre[0]), center_y=float(centre[1]),
                        cube=assumed, method=method)
    rec = solve_array(np.clip(img, 0.0, 1.0).astype(np.float32), opts)
    if rec.get("status") != "ok":
        return None, str(rec.get("error"))
    return rotation_matrix(*np.deg2rad([rec["phi_deg"], rec["theta_deg"], rec["gamma_deg"]])), ""
