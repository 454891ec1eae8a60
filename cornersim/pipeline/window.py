"""The window the diffraction optics render: the camera frame and the light just beyond it.

A real camera's lens images the whole field: a pixel near the frame's border also receives the
blurred light of the returned polygon's part beyond the border (the edge spread's ``1 / x``
tail, :func:`guard_mm`). So the diffraction optics render the returned light
over the frame extended, on each side, by whole camera pixels up to the guard margin, but only
as far as light can lie: the cube corner's glass seen along the optical axis, plus one camera
pixel (a splatted footprint reaches half a pixel beyond its exit point). The renderer records
every leaf where it leaves the glass. While no back face is seen from above, that box is the
entrance face's: the primary image, the ghosts, the higher and the partial round trips and the
front glint all leave through it; a back face seen from above may also send light up (its
glint, a leak). The primary polygon's box would not do: a partial trip (hit 10) returns light at
0.04 of the primary's level outside it at pose (200, 30, -10) deg (tests/test_optics_guard.py).

A frame that holds the whole glass is rendered as it is, bit for bit as before. Else the optics
stage forms the image of the rendered window's lit part (:func:`lit_window`: the frame and the
pixels that hold light; a dark extension adds nothing to the FFTs) and crops it to the frame
(:func:`crop`). The window stays on the camera's pixel grid (integer pixel offsets), so its
``k x k`` finer render is the camera's sub-pixel grid extended; the label describes the camera
frame alone.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Largest fraction of the brightest returned irradiance beyond the frame that a frame pixel
#: may miss per side (:func:`guard_mm`): the wrap-around tolerance of
#: :func:`cornersim.optics.padding_mm`.
GUARD_TOL = 1e-3


def guard_mm(system: Any, tol: float = 1e-3, depth_mm: float = 0.0) -> float:
    """Margin (mm) beyond the frame whose returned light the frame's image must include.

    Light beyond the margin ``M`` is left out of the image. A pixel at the frame's border is
    at least ``M`` from it, so at most a half-plane of level ``E_max`` (the largest returned
    irradiance) at distance ``M`` is missing: the fraction ``1 - ESF(M)`` of ``E_max`` per side
    (:mod:`solver.optics.edge`; near a corner of the rendered window two sides add). The
    incoherent edge spread approaches its plateau as ``1 - ESF(x) ~ lambda / (pi^3 NA x)``
    (defocus-independent asymptote, relative correction ``(4 pi NA x / lambda)^(-3/2)``);
    the coherent intensity as ``1 - |E|^2 ~ lambda cos(.) / (pi^2 NA x)``, i.e. the margin of
    :func:`padding_mm`. So

        incoherent   M = lambda / (pi^3 NA tol) + 2 |z| NA
        coherent     M = lambda / (pi^2 NA tol) + 2 |z| NA

    with the geometric defocus blur ``2 |z| NA`` added. At NA 0.0087, 632.8 nm and
    ``tol = 1e-3``: 2.34 mm incoherent (the largest ``|1 - ESF(x)|`` at ``x >= M`` is
    1.0001e-3 in focus, 0.96e-3 at 6 mm defocus: tests/test_optics_guard.py), 7.35 mm
    coherent. A spectrum takes its longest wavelength (the widest spread).

    Parameters
    ----------
    system : solver.optics.OpticalSystem
    tol : float
        Largest fraction of ``E_max`` left out per side, in (0, 1).
    depth_mm : float
        Largest ``|z|`` of the returned light beyond the frame, mm.
    """
    from cornersim.errors import CornersimError
    from cornersim.optics import padding_mm

    if not (0.0 < tol < 1.0):
        raise CornersimError(f"guard tolerance must be in (0, 1), got {tol!r}")
    if system.coherent:
        return padding_mm(system, tol, depth_mm)
    lam = max(mono.wavelength_mm for _, mono in system.monochromatic())
    return lam / (math.pi**3 * system.na * tol) + 2.0 * abs(depth_mm) * system.na


@dataclass(frozen=True)
class Window:
    """Whole camera pixels rendered beyond each side of the frame (>= 0)."""

    left: int = 0
    right: int = 0
    top: int = 0
    bottom: int = 0

    def __bool__(self) -> bool:
        return bool(self.left or self.right or self.top or self.bottom)

    def shape(self, params: Any, k: int = 1) -> tuple[int, int]:
        """``(rows, columns)`` of the window's ``k x k`` finer grid."""
        return ((int(params.height) + self.top + self.bottom) * k,
                (int(params.width) + self.left + self.right) * k)


def corner_of(params: Any) -> Any:
    """The render's own corner as a :class:`solver.cube_corner.CubeCorner` (a hollow one has
    ``n = 1``, which ``CubeCorner(l, n)`` refuses)."""
    from solver.cube_corner import CubeCorner

    return params.cube if params.cube is not None else CubeCorner(params.l, params.index())


def glass_box_xy(params: Any) -> tuple[float, float, float, float]:
    """World ``(x_min, x_max, y_min, y_max)`` (mm) of the glass seen along the optical axis,
    the box that holds every leaf the renderer records (module docstring): the scene's
    vertices (:func:`cornersim.render.scene.cube_vertices_world`)."""
    from cornersim.render.scene import cube_vertices_world

    cube = params.corner() if params.cube is not None else None
    v = cube_vertices_world(params.rotation(), np.asarray(params.t, float), params.l, cube)
    return (float(v[:, 0].min()), float(v[:, 0].max()), float(v[:, 1].min()),
            float(v[:, 1].max()))


def optics_window(params: Any, optics: Any) -> Window:
    """The window of ``params``' frame that ``optics`` render (empty for the ideal optics).

    Each side is extended to ``(frame + guard) & (glass box + one pixel)``
    (:func:`glass_box_xy`), rounded out to whole pixels: the guard
    :func:`guard_mm` at :data:`GUARD_TOL`, with the defocus its largest over
    the glass box (the entrance plane's, at the box's corners) when ``optics.defocus``; none
    where the glass box and the guarded frame do not meet.
    """
    if optics is None:
        return Window()
    p = float(params.pixel_mm)
    w, h = int(params.width), int(params.height)
    x0 = float(params.center[0]) - 0.5 * w * p
    y1 = float(params.center[1]) + 0.5 * h * p
    x1, y0 = x0 + w * p, y1 - h * p
    gx0, gx1, gy0, gy1 = glass_box_xy(params)
    zmax = 0.0
    if optics.defocus:
        from solver.optics import face_defocus_mm

        z = face_defocus_mm(np.array([gx0, gx1, gx0, gx1]), np.array([gy0, gy0, gy1, gy1]),
                            params.rotation(), corner_of(params), params.t, optics.focus_mm)
        zmax = float(np.max(np.abs(z)))
    g = guard_mm(optics, GUARD_TOL, zmax)
    if not all(math.isfinite(v) for v in (x0, x1, y0, y1, gx0, gx1, gy0, gy1, g, p)):
        return Window()      # bad parameters: the render's validation names them
    lo_x, hi_x = max(x0 - g, gx0 - p), min(x1 + g, gx1 + p)
    lo_y, hi_y = max(y0 - g, gy0 - p), min(y1 + g, gy1 + p)
    if lo_x >= hi_x or lo_y >= hi_y:
        return Window()

    def out(d: float) -> int:  # whole pixels covering d >= 0 mm (none for d <= 0)
        return max(0, math.ceil(d / p))

    return Window(left=out(x0 - lo_x), right=out(hi_x - x1), top=out(hi_y - y1),
                  bottom=out(y0 - lo_y))


def window_params(params: Any, window: Window) -> Any:
    """``params`` with their frame replaced by the window's (same pixel pitch and grid)."""
    if not window:
        return params
    p = float(params.pixel_mm)
    cx = float(params.center[0]) + 0.5 * (window.right - window.left) * p
    cy = float(params.center[1]) + 0.5 * (window.top - window.bottom) * p
    return dataclasses.replace(params, width=int(params.width) + window.left + window.right,
                               height=int(params.height) + window.top + window.bottom,
                               center=(cx, cy))


def lit_window(images: Mapping[str, NDArray] | NDArray, window: Window, params: Any, k: int
               ) -> tuple[Window, tuple[slice, slice]]:
    """The part of a rendered window worth imaging: the frame and the whole pixels of the
    window that hold light (dark sub-pixels add nothing to the image), and its sub-pixel
    slices into the window's render. ``images``: the render, or its path classes."""
    from cornersim.optics import lit_box

    arrays = list(images.values()) if isinstance(images, Mapping) else [images]
    r0, c0 = window.top, window.left                  # the frame, in window pixels
    r1, c1 = r0 + int(params.height), c0 + int(params.width)
    for arr in arrays:
        box = lit_box(arr)
        if box is not None:
            r0, r1 = min(r0, box[0].start // k), max(r1, -(-box[0].stop // k))
            c0, c1 = min(c0, box[1].start // k), max(c1, -(-box[1].stop // k))
    lit = Window(left=window.left - c0, right=c1 - window.left - int(params.width),
                 top=window.top - r0, bottom=r1 - window.top - int(params.height))
    return lit, (slice(r0 * k, r1 * k), slice(c0 * k, c1 * k))


def crop(image: NDArray, window: Window, params: Any) -> NDArray:
    """The camera frame's pixels of an image of the window."""
    return image[window.top:window.top + int(params.height),
                 window.left:window.left + int(params.width)]
