"""The entrance geometry of a cube corner at one pose, and its unfolded light path.

Shared by the region (:mod:`solver.forward_cut`), the dark lines (:mod:`solver.forward_lines`)
and the membership test. docs/cube_corners.md derives every formula.

Body-xy description
-------------------
A point of the entrance surface (the plane through ``(0, 0, l)`` with outward normal ``n_w``)
is named by its body xy ``P``; its height is ``z = l + q . P`` with ``q = -n_w,xy / n_w,z``.
The beam refracts into ``d``; the ray through the apex meets the surface at ``B3 = lam d``,
``lam = l n_w,z / (n_w . d)`` (``B`` its xy). In the cube's own coordinates ``c = E x`` (rows of
``E`` the edges ``e_m``, the back faces the planes ``c_m = 0``) the entry point has
``a(P) = alpha P + beta`` and the ray moves at rate ``g = E d`` (all negative). The unfolded
ray ``a + s g`` crosses face ``m`` at ``s_m = -a_m / g_m``; the real path point at time ``s`` is
``E^T |a + s g|``, and the exit point is ``Q = 2 B - P``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner, edge_directions
from solver.errors import SolverError


@dataclass(frozen=True)
class EntranceGeometry:
    """Everything the forward model needs about one pose (body frame unless said; mm).

    Attributes
    ----------
    incident : ndarray (3,)
        Beam direction in the body frame, ``-R^T z``.
    d : ndarray (3,)
        Refracted direction inside the corner.
    normal : ndarray (3,)
        Outward normal ``n_w`` of the entrance surface.
    q : ndarray (2,)
        Slope of the entrance surface: ``z = l + q . P``.
    lam : float
        ``B3 = lam d``.
    B : ndarray (2,)
        Body xy where the apex ray crosses the entrance surface.
    alpha : ndarray (3, 2), beta : ndarray (3,)
        ``a(P) = alpha P + beta``: cube coordinates of the entrance point.
    g : ndarray (3,)
        ``E d``.
    M : ndarray (2, 2), c : ndarray (2,)
        Image map ``w = M P + c`` (world xy of the entrance point, apex at ``t_xy``).
    """

    incident: NDArray[np.float64]
    d: NDArray[np.float64]
    normal: NDArray[np.float64]
    q: NDArray[np.float64]
    lam: float
    B: NDArray[np.float64]
    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    g: NDArray[np.float64]
    M: NDArray[np.float64]
    c: NDArray[np.float64]

    def to_image(self, P: ArrayLike) -> NDArray[np.float64]:
        """Body xy ``P`` (..., 2) of entrance points to image (world) xy, mm."""
        return np.asarray(P, float) @ self.M.T + self.c

    def to_body(self, w: ArrayLike) -> NDArray[np.float64]:
        """Image xy ``w`` (..., 2) to the body xy of the entrance point it images, mm."""
        return np.linalg.solve(self.M, (np.asarray(w, float) - self.c).T).T

    @property
    def centroid(self) -> NDArray[np.float64]:
        """Image of ``B``: the centre of symmetry of the returned region, mm."""
        return self.to_image(self.B)


def refract(d: NDArray[np.float64], normal: NDArray[np.float64], eta: float) -> NDArray:
    """Snell refraction of unit ``d`` (..., 3) at a surface with unit ``normal`` facing it.

    ``eta`` = n_incident / n_transmitted; NaN where the ray is totally reflected.
    """
    cos_i = -(d @ normal)
    sin2_t = eta * eta * (1.0 - cos_i * cos_i)
    cos_t = np.sqrt(np.where(sin2_t > 1.0, np.nan, 1.0 - sin2_t))
    return eta * d + (eta * cos_i - cos_t)[..., None] * normal


def entrance_geometry(R: ArrayLike, cube: CubeCorner,
                      t_xy: ArrayLike | None = None) -> EntranceGeometry:
    """The :class:`EntranceGeometry` of ``cube`` at rotation ``R`` with the apex at ``t_xy``."""
    R = np.asarray(R, float)
    if R.shape != (3, 3):
        raise SolverError(f"R must be a 3x3 rotation matrix, got shape {R.shape}")
    t = np.zeros(2) if t_xy is None else np.asarray(t_xy, float).reshape(2)
    nw = cube.entrance_normal()
    incident = -R[2, :]
    if incident @ nw >= 0:
        raise SolverError("the beam does not reach the entrance face (tilt >= 90 deg)")
    d = refract(incident, nw, 1.0 / cube.n)
    q = -nw[:2] / nw[2]
    lam = cube.l * nw[2] / float(nw @ d)
    E = edge_directions()
    alpha = E[:, :2] + E[:, 2:3] * q[None, :]
    beta = E[:, 2] * cube.l
    M = R[:2, :2] + np.outer(R[:2, 2], q)
    c = cube.l * R[:2, 2] + t
    return EntranceGeometry(incident, d, nw, q, lam, lam * d[:2], alpha, beta, E @ d, M, c)


def entrance_height(geo: EntranceGeometry, cube: CubeCorner, P: NDArray) -> NDArray:
    """Body z of the entrance-surface points with body xy ``P`` (..., 2), mm."""
    return cube.l + P @ geo.q


def path_points(geo: EntranceGeometry, cube: CubeCorner, P: NDArray) -> NDArray[np.float64]:
    """The three reflection points of the rays entering at body xy ``P`` (N, 2), body frame.

    Returns shape ``(N, 3, 3)``: point ``r`` (in the order the faces are met) of each ray.
    The real point at unfolded time ``s`` is ``E^T |a + s g|`` (module docstring).
    """
    a = P @ geo.alpha.T + geo.beta
    s = np.sort(-a / geo.g, axis=1)
    c = a[:, None, :] + s[:, :, None] * geo.g
    return np.abs(c) @ edge_directions()


def unfolded_exit_time(geo: EntranceGeometry, cube: CubeCorner, P: NDArray) -> NDArray:
    """Unfolded time ``S`` at which the ray from ``P`` leaves (it reaches ``-Pi``), mm."""
    P3 = np.concatenate([P, entrance_height(geo, cube, P)[:, None]], axis=1)
    nw = geo.normal
    return (-cube.l * nw[2] - P3 @ nw) / float(nw @ geo.d)
