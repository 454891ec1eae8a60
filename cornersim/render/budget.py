"""Up-front estimate of a specular render's memory, and its refusal past a budget.

The specular integrator traces a lattice of beam cells over the cube corner's silhouette (not
only the image window: light entering outside the window may leave inside it), and refines
the cells along every edge of the returned light. Its memory therefore grows with the
polygon's size in cells, ``(extent / (pixel_mm / sqrt(spp)))^2``, and with the refinement
along the edges, not with the frame. :func:`check_budget` estimates it from the parameters
alone (no Mitsuba) and refuses, with the estimate, a render that would exceed
:data:`MAX_RENDER_BYTES`, before any memory is taken.

The constants were measured on the llvm variant (pose phi 10, theta 20, l 12.1 mm,
64 x 64 pixels, ideal optics, peak resident memory less the ~0.13 GB of Python, Mitsuba and
the LLVM JIT): at refine 2, 0.01 / 0.0141 / 0.02 / 0.04 mm pixels (7.2e6 / 3.6e6 / 1.8e6 /
4.5e5 coarse cells) took 0.94 / 0.57 / 0.37 / 0.21 GB, about 85 bytes a coarse cell; at
refine 32 and 0.02 mm, 4.4e6 refined cells took 1.85 GB, about 355 bytes a refined cell.
(An earlier renderer took 170 and 500.) 9305 level-0 cells were flagged (1.73 per cell
length of the silhouette's bounding-box perimeter); refine 2, 32 and 128 traced 4.5, 459 and
3487 last-level cells per flagged one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cornersim.errors import CornersimError

#: Largest estimated memory of one specular render, bytes.
MAX_RENDER_BYTES = 8 * 2**30
#: Measured bytes per coarse cell and per refined (last-level) cell.
BYTES_PER_COARSE_CELL = 85
BYTES_PER_EDGE_CELL = 355
#: Level-0 cells flagged per cell length of the silhouette's bounding-box perimeter
#: (measured 1.73: about 3 cells across each edge, the edges shorter than the perimeter).
FLAGGED_PER_PERIMETER_CELL = 1.8


def estimate(params: Any) -> dict[str, float]:
    """Estimated cells and memory of the specular render of ``params`` (a RenderParams).

    Returns
    -------
    dict
        ``extent_mm`` (x, y extent of the cube corner's silhouette), ``coarse_cells``,
        ``edge_cells`` (refined, over all levels) and ``bytes``.
    """
    from cornersim.render.scene import cube_vertices_world

    verts = cube_vertices_world(params.rotation(), np.asarray(params.t, float), params.l)
    wx, wy = (float(v) for v in np.ptp(verts[:, :2], axis=0))
    nc = round(float(np.sqrt(params.samples())))
    sc = params.pixel_mm * int(getattr(params, "cell_px", 1)) / nc  # level-0 cell side, mm
    coarse = (wx / sc + 3.0) * (wy / sc + 3.0)
    flagged = FLAGGED_PER_PERIMETER_CELL * 2.0 * (wx + wy) / sc
    r = float(params.refine)
    if getattr(params, "cube", None) is not None:  # curved boundaries may raise it
        from cornersim.render.renderer import real_corner

        r = float(real_corner(params).get("refine", params.refine))
    # Refined cells per flagged level-0 cell: r along the edge, times the cells across it
    # and the corner subdivisions, which grow with r (measured 459 and 3487 at r = 32 and
    # 128, fitted by r (10 + r / 7.5); at r = 2 it overestimates 4.5 as 21, a small term).
    edge = flagged * r * (10.0 + r / 7.5)
    image = 16.0 * float(params.width) * float(params.height)  # float64 accumulator + output
    total = BYTES_PER_COARSE_CELL * coarse + BYTES_PER_EDGE_CELL * edge + image
    return {"extent_mm": (wx, wy), "coarse_cells": coarse, "edge_cells": edge, "bytes": total}


def check_budget(params: Any) -> None:
    """Raise a one-line CornersimError if the render's estimate exceeds the budget."""
    est = estimate(params)
    if est["bytes"] <= MAX_RENDER_BYTES:
        return
    wx, wy = est["extent_mm"]
    cells = est["coarse_cells"] + est["edge_cells"]
    raise CornersimError(
        f"the render would need about {est['bytes'] / 1e9:.3g} GB ({cells:.3g} beam cells: the "
        f"cube corner spans {wx:.3g} x {wy:.3g} mm, {wx / params.pixel_mm:.3g} x "
        f"{wy / params.pixel_mm:.3g} pixels, refine {params.refine}, spp {params.samples()}), "
        f"more than the {MAX_RENDER_BYTES / 1e9:.3g} GB allowed: use a larger --pixel-size, "
        "a smaller --l, --refine or --spp")
