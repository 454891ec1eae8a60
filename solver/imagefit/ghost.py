"""The first ghost return of an uncoated entrance face: its image-plane shift and level.

Light enters the face (transmittance ``T``), makes a round trip to the apex (direction ``-d``
back towards the face, ``d`` the refracted beam), is reflected internally at the face (``R``),
makes a second trip with the face-mirrored direction ``d_r = -d + 2 (d . N) N``, is reflected
again (``R``), makes a third trip along ``d`` and leaves (``T``), parallel to the primary.
In entrance-face coordinates every trip is a point reflection about the point where the
apex ray along that trip's direction meets the face: ``B`` for ``d``, ``B'`` for ``d_r``. The
primary region is ``H = T (2B - T)`` (``T`` the entrance triangle, centrally symmetric
about ``B``). Composing the three reflections, an entry point ``P`` exits at
``Q = 4B - 2B' - P`` and the rays that make all three trips exit over

    G = H  (H + s),        s = 2 (B - B')  (projected along the optical axis),

with ``B - B' = 2 mu d_t`` (``d_t`` the part of ``d`` along the face, ``mu = l / (d . N)``):
``|s| = 4 l tan(theta_n)`` on the face. ``G`` has the primary's line normals; line ``i``'s
offset is ``o_i + min(0, n_i . s)`` (the lines of ``H + s`` that cut ``H``).

Relative level (incoherent): both beams pass ``T`` twice; the ghost has two extra internal
reflections at the face (angle ``theta_n`` inside) and its second trip meets the back faces at
the angles of ``d_r`` instead of ``d``:

    g = R_face(theta_n)^2 prod_k R_back(|d_r . e_k|) / R_back(|d . e_k|),

``R`` the unpolarised Fresnel reflectance (the mean of ``|r_s|^2`` and ``|r_p|^2``, as the
renderer applies it at every interface), 1 beyond the critical angle (TIR at the back faces
of an uncoated corner). ``g = R^2 = 0.17 %`` at normal incidence for ``n = 1.51``.
Coherent light: the ghost's field is ``c E_G`` with ``|c| = sqrt(g)`` and a constant phase
(both beams leave parallel), which the fit leaves free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner, edge_directions
from solver.forward import refracted_direction_body


@dataclass(frozen=True)
class Ghost:
    """The first ghost of a pose.

    Attributes
    ----------
    shift : ndarray, shape (2,)
        ``s``, image-plane (world xy) mm: the ghost region is ``H  (H + s)``.
    level : float
        ``g``, the ghost's irradiance relative to the primary's (incoherent).
    """

    shift: NDArray[np.float64]
    level: float


def fresnel_unpolarised(cos_i: ArrayLike, eta: float) -> NDArray[np.float64]:
    """Unpolarised power reflectance of a dielectric interface (1 beyond the critical angle).

    Parameters
    ----------
    cos_i : array_like
        Cosine of the angle of incidence.
    eta : float
        ``n_transmitted / n_incident``.
    """
    from solver.polarization.fresnel import unpolarised_reflectance

    return unpolarised_reflectance(np.abs(np.asarray(cos_i, float)), 1.0, float(eta))


def first_ghost(R: ArrayLike, cube: CubeCorner | None = None) -> Ghost:
    """Shift and relative level of the first ghost return of an uncoated cube corner.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    cube : CubeCorner, optional
        The default cube when None. The apex position does not matter (``s`` is a difference).
    """
    cube = cube or CubeCorner()
    R = np.asarray(R, float)
    d = refracted_direction_body(R, cube.n)  # body frame, d_z < 0
    mu = cube.l / d[2]  # the apex ray along d meets z_b = l at mu d (mu < 0)
    d_t = np.array([d[0], d[1], 0.0])
    s_body = 4.0 * mu * d_t  # 2 (B - B'),  B - B' = 2 mu d_t
    shift = (R @ s_body)[:2]
    d_r = np.array([-d[0], -d[1], d[2]])
    e = edge_directions()
    inv = 1.0 / cube.n
    r_face = float(fresnel_unpolarised(d[2], inv))
    back = fresnel_unpolarised(e @ d_r, inv) / fresnel_unpolarised(e @ d, inv)
    return Ghost(shift=shift, level=float(r_face**2 * np.prod(back)))
