"""Defocus across the tilted entrance face: the depth of every image point from the focus plane.

The returned light leaves the cube corner through its entrance face, the body plane
``z_b = l``; with the pose ``world = R body + t`` that plane is ``N . (w - t) = l`` with
``N = R e_z``. Seen along the optical axis (world ``z``, towards the lens), the point of the face
above image point ``(x, y)`` lies at

    z_face(x, y) = t_z + (l - N_x (x - t_x) - N_y (y - t_y)) / N_z.

The best-focus plane is ``z_B + focus_mm``, with ``B`` the point where the ray aimed at the apex
crosses the face (:func:`solver.forward.returned_polygon_batch`'s ``apex_exit_body``). The
defocus of an image point is its distance *behind* the focus plane (> 0 farther from the lens,
the sign convention of :mod:`solver.optics.transfer`):

    z(x, y) = z_B + focus_mm - z_face(x, y) = (N_x (x - B_x) + N_y (y - B_y)) / N_z + focus_mm,

a plane through ``B`` with slope ``tan(theta)`` along the tilt azimuth. For l = 12.1 mm at
theta = 20 deg the returned polygon spans about +-5 mm of it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.forward import returned_polygon_batch
from solver.pixel_grid import PixelGrid


def apex_exit_world(R: ArrayLike, cube: CubeCorner, t: ArrayLike | None = None
                    ) -> NDArray[np.float64]:
    """World position (mm) of ``B``, where the ray aimed at the apex crosses the face."""
    R = np.asarray(R, float)
    t3 = np.zeros(3) if t is None else np.resize(np.asarray(t, float), 3)
    b = returned_polygon_batch(R, cube.l, cube.n)
    B_body = np.array([*b.apex_exit_body[0], cube.l])
    return R @ B_body + t3


def face_defocus_mm(x: ArrayLike, y: ArrayLike, R: ArrayLike, cube: CubeCorner,
                    t: ArrayLike | None = None, focus_mm: float = 0.0) -> NDArray[np.float64]:
    """Defocus (mm, > 0 farther from the lens) of the entrance face above world ``(x, y)``.

    Parameters
    ----------
    x, y : array_like
        World coordinates, mm (broadcast together).
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    cube : CubeCorner
    t : array_like, optional
        Apex position, mm (default 0).
    focus_mm : float
        Focus plane's world ``z`` relative to ``B``, mm (> 0 nearer the lens).
    """
    R = np.asarray(R, float)
    N = R[:, 2]
    B = apex_exit_world(R, cube, t)
    x, y = np.asarray(x, float), np.asarray(y, float)
    out = np.add(N[0] * (x - B[0]), N[1] * (y - B[1]))  # in place from here: one array
    out /= N[2]
    out += float(focus_mm)
    return out


def defocus_map(grid: PixelGrid, k: int, R: ArrayLike, cube: CubeCorner,
                t: ArrayLike | None = None, focus_mm: float = 0.0,
                dtype: type = np.float64) -> NDArray:
    """Defocus (mm) at the centre of every sub-pixel of ``grid`` split ``k x k``, shape
    ``(H k, W k)`` (rows top to bottom, as the image).

    The plane is the sum of a row term and a column term (:func:`face_defocus_mm`), each
    computed in float64; ``dtype=np.float32`` adds them in float32 (half the memory; the
    defocus is then off by at most ~1e-6 of its largest ``|z|``)."""
    fine = PixelGrid(grid.width * k, grid.height * k, grid.pixel_mm / k, grid.center_x,
                     grid.center_y)
    xs, ys = fine.pixel_centers()
    if np.dtype(dtype) == np.float64:
        return face_defocus_mm(xs[None, :], ys[:, None], R, cube, t, focus_mm)
    # z(x, y) = z(x, y0) + (z(x0, y) - z(x0, y0)): exact for the plane.
    row = face_defocus_mm(xs, ys[0], R, cube, t, focus_mm)
    col = face_defocus_mm(xs[0], ys, R, cube, t, focus_mm) - row[0]
    return np.add(row.astype(dtype)[None, :], col.astype(dtype)[:, None])
