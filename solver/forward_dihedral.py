"""The six sub-beams of a cube corner with dihedral-angle errors (docs/cube_corners.md).

With the three back faces at ``90 deg + delta`` instead of 90 deg, the three reflections no
longer compose to ``-I``: a ray that meets the faces in the order ``(i, j, k)`` leaves along
``H_k H_j H_i d`` (``H_m = I - 2 f_m f_m^T``) instead of ``-d``, so the returned light splits
into six sub-beams, one per order, each from one of the six sectors into which the three dark
lines cut the region. This module gives each sub-beam's direction exactly and to first order
in the errors, where it lands (the exact path for a known order), and what a telecentric
camera makes of it: a beam tilted by ``(tan a_x, tan a_y)`` is accepted while its angle from
the axis is within the acceptance half-angle, and a defocus ``dz`` shifts its image by
``dz (tan a_x, tan a_y)``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import ARCSEC, CubeCorner
from solver.forward_geometry import entrance_geometry, refract

#: The six orders in which a ray can meet the back faces.
ORDERS = tuple(itertools.permutations(range(3)))


@dataclass(frozen=True)
class SubBeam:
    """One of the six returned sub-beams (world frame).

    Attributes
    ----------
    faces : tuple of 3 ints
        Order in which its rays meet the back faces.
    direction : ndarray (3,)
        Exact unit direction of the returned light.
    first_order : ndarray (3,)
        ``+z`` plus the first-order change in the dihedral errors (not normalised).
    deviation_arcsec : float
        Angle of ``direction`` from ``+z``, arcsec.
    """

    faces: tuple[int, int, int]
    direction: NDArray[np.float64]
    first_order: NDArray[np.float64]
    deviation_arcsec: float


def _householder(f: NDArray) -> NDArray:
    return np.eye(3) - 2.0 * np.outer(f, f)


def first_order_normals(cube: CubeCorner) -> NDArray[np.float64]:
    """``f_m - e_m`` to first order: ``eps_m = 1/2 sum_{l != m} delta_(ml) e_l``, ``(3, 3)``."""
    delta = np.asarray(cube.dihedral_errors_arcsec, float) * ARCSEC
    e = cube.edge_directions()
    eps = np.zeros((3, 3))
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        eps[i] += 0.5 * delta[k] * e[j]
        eps[j] += 0.5 * delta[k] * e[i]
    return eps


def sub_beams(R: ArrayLike, cube: CubeCorner) -> list[SubBeam]:
    """The six sub-beams of ``cube`` at rotation ``R``, in :data:`ORDERS` order."""
    R = np.asarray(R, float)
    geo = entrance_geometry(R, cube)
    f = cube.face_normals()
    e = cube.edge_directions()
    eps = first_order_normals(cube)
    nw = geo.normal
    out0 = -geo.incident  # the ideal corner's exit direction (body)
    beams = []
    for order in ORDERS:
        i, j, k = order
        v = _householder(f[k]) @ _householder(f[j]) @ _householder(f[i]) @ geo.d
        out = refract(v, -nw, cube.n)
        # First order: dH_m = -2 (e_m eps_m^T + eps_m e_m^T) in the product of three.
        H0 = [_householder(e[m]) for m in range(3)]
        dH = [-2.0 * (np.outer(e[m], eps[m]) + np.outer(eps[m], e[m])) for m in range(3)]
        dv = (dH[k] @ H0[j] @ H0[i] + H0[k] @ dH[j] @ H0[i] + H0[k] @ H0[j] @ dH[i]) @ geo.d
        dv_t = dv - (dv @ nw) * nw
        out_t = out0 - (out0 @ nw) * nw
        dout_t = cube.n * dv_t
        dout = dout_t - (out_t @ dout_t) / (out0 @ nw) * nw
        direction = R @ out
        dev = float(np.arctan2(np.hypot(direction[0], direction[1]), direction[2]))
        beams.append(SubBeam(order, direction, R @ (out0 + dout), dev / ARCSEC))
    return beams


def sub_beam_exit(R: ArrayLike, cube: CubeCorner, w: ArrayLike, faces: tuple[int, int, int],
                  t_xy: ArrayLike | None = None) -> tuple[NDArray, NDArray]:
    """Where the rays at image points ``w`` (N, 2) leave, for the face order ``faces``.

    The exact path (refraction in, the three faces in that order, refraction out), for rays
    known to meet the faces in that order. Returns world exit points (N, 2) in the image and
    world directions (N, 3).
    """
    R = np.asarray(R, float)
    geo = entrance_geometry(R, cube, t_xy)
    P = geo.to_body(np.atleast_2d(np.asarray(w, float)))
    x = np.column_stack([P, cube.l + P @ geo.q])
    d = np.tile(geo.d, (len(P), 1))
    for m in faces:
        fm = cube.face_normals()[m]
        s = -(x @ fm) / (d @ fm)
        x = x + s[:, None] * d
        d = d - 2.0 * (d @ fm)[:, None] * fm
    nw = geo.normal
    s = (cube.l * nw[2] - x @ nw) / (d @ nw)
    x = x + s[:, None] * d
    out = refract(d, -nw, cube.n)
    return x @ R[:2, :].T + geo.c - cube.l * R[:2, 2], out @ R.T


def telecentric_image(direction: ArrayLike, defocus_mm: float,
                      acceptance_deg: float) -> tuple[NDArray, NDArray[np.bool_]]:
    """What a telecentric camera makes of beams along ``direction`` (..., 3), world.

    Returns the image shift ``defocus_mm * (d_x, d_y) / d_z`` (mm) and whether each beam lies
    within the acceptance half-angle (deg) of the camera's axis.
    """
    d = np.asarray(direction, float)
    tilt = np.arctan2(np.hypot(d[..., 0], d[..., 1]), d[..., 2])
    return defocus_mm * d[..., :2] / d[..., 2:3], tilt <= np.deg2rad(acceptance_deg)
