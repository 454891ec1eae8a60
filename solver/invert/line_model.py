"""Closed-form model of the six edge lines of the returned-light polygon, with its Jacobian.

With ``psi = gamma - phi``, ``c = cos theta``, ``a_j = beta_j + psi`` (``beta_j = 30 + 60 j``
deg the body normal azimuth of line ``j``, numbering of :mod:`solver.forward`) and
``theta_n = arcsin(sin theta / n)``:

* normal azimuth ``alpha_j = phi + atan2(c sin a_j, cos a_j)``;
* distance from the centroid ``h_k c / sqrt(cos^2 a_j + c^2 sin^2 a_j)`` with the slab
  half-width ``h_k = l / sqrt 2 - u + l tan(theta_n) cos(mu_k + psi)`` (:func:`slab_half_width`;
  ``mu_k`` the side normal azimuth of the slab the line bounds, ``u`` the width of a
  non-transmitting border of the entrance face, ``CubeCorner.entrance_chamfer_mm``, 0 for
  the ideal corner: it narrows every slab by ``u`` on both sides of its centre ``B``);
* centroid ``C(theta) (cos phi, sin phi) + t`` with ``C = l (sin theta - tan(theta_n) cos theta)``
  (:func:`centroid_radius`);
* offset ``o_j = u_j . centroid + distance`` (the line is ``u_j . w = o_j``).

This is :func:`solver.forward.returned_polygon_batch` written for the lines only, with its
analytic Jacobian (the tests pin both to the forward model); it is about ten times faster.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import SIDE_NORMAL_AZIMUTHS
from solver.forward import LINE_NORMAL_AZIMUTHS, SIDE_OF_LINE, SLAB_OF_LINE

BETA = LINE_NORMAL_AZIMUTHS  # (6,) body normal azimuth of each line
MU = SIDE_NORMAL_AZIMUTHS[SLAB_OF_LINE]  # (6,) side normal of the slab of each line
#: cos(mu_j + psi) = parity_j cos(beta_j + psi): line j bounds its own side (mu = beta) for
#: even j, the point-reflected twin (mu = beta + 180 deg) for odd j (pinned by a test).
PARITY = SIDE_OF_LINE.astype(float)
SQRT_HALF = np.sqrt(0.5)
_COS_BETA, _SIN_BETA = np.cos(BETA), np.sin(BETA)
_COS_MU, _SIN_MU = np.cos(MU), np.sin(MU)


def refraction_lever(theta: ArrayLike, l: float, n: float) -> NDArray[np.float64]:  # noqa: E741
    """``l tan(theta_n)`` with ``sin theta_n = sin theta / n``, mm."""
    sn = np.sin(np.asarray(theta, float)) / n
    return l * sn / np.sqrt(1.0 - np.minimum(sn * sn, 1.0))


def slab_half_width(l: float, lever: ArrayLike, cos_mu_psi: ArrayLike,  # noqa: E741
                    border: float = 0.0) -> NDArray[np.float64]:
    """Slab half-width ``h = l / sqrt 2 - u + l tan(theta_n) cos(mu + psi)`` in the entrance
    plane.

    Parameters
    ----------
    l : float
        Apex to entrance face, mm.
    lever : array_like
        ``l tan(theta_n)`` (:func:`refraction_lever`), mm.
    cos_mu_psi : array_like
        Cosine of the slab's side normal azimuth plus ``psi``.
    border : float
        ``u``: width of the entrance face's non-transmitting border (its chamfer), mm.

    Returns
    -------
    ndarray
        Half-width, mm; light returns only where every slab's is positive.
    """
    h = np.multiply(lever, cos_mu_psi)
    h += l * SQRT_HALF - border
    return h


def aperture_open(theta: ArrayLike, psi: ArrayLike, l: float, n: float,  # noqa: E741
                  border: float = 0.0) -> NDArray[np.bool_]:
    """Where the cube corner returns light: ``theta < 90 deg`` and all three slabs open
    (``border``: the entrance face's border, mm, as :func:`slab_half_width`)."""
    theta = np.asarray(theta, float)
    hw = slab_half_width(l, refraction_lever(theta, l, n)[..., None],
                         np.cos(SIDE_NORMAL_AZIMUTHS + np.asarray(psi, float)[..., None]), border)
    return np.all(hw > 0, axis=-1) & (theta < np.pi / 2)


@dataclass(frozen=True)
class LineModel:
    """Model lines and their derivatives w.r.t. ``(phi, theta, psi)`` (radians, mm).

    Attributes have shape ``(N, 6)``; ``d_alpha`` and ``d_offset`` are tuples of three such
    arrays (derivatives w.r.t. phi, theta, psi); ``centroid`` is ``(N, 2)``; ``half_width`` is
    the slab half-width of each line (entrance plane, mm).
    """

    alpha: NDArray[np.float64]
    offset: NDArray[np.float64]
    distance: NDArray[np.float64]
    centroid: NDArray[np.float64]
    half_width: NDArray[np.float64]
    d_alpha: tuple | None = None
    d_offset: tuple | None = None
    #: derivatives with phi at fixed gamma, divided by theta (finite at theta -> 0)
    d_alpha_phi_gamma: NDArray[np.float64] | None = None
    d_offset_phi_gamma: NDArray[np.float64] | None = None


def centroid_radius(theta: ArrayLike, l: float, n: float) -> NDArray[np.float64]:  # noqa: E741
    """Distance ``C(theta) = l (sin theta - tan(theta_n) cos theta)`` of the centroid from the
    apex image (mm), towards the tilt azimuth ``phi``."""
    th = np.asarray(theta, float)
    sn = np.sin(th) / n
    return l * (np.sin(th) - sn / np.sqrt(1.0 - sn * sn) * np.cos(th))


def theta_from_centroid_radius(radius: ArrayLike, l: float, n: float) -> NDArray[np.float64]:  # noqa: E741
    """Invert :func:`centroid_radius` (monotonic on [0, 90 deg)) by Newton's method, radians."""
    r = np.abs(np.asarray(radius, float))
    # A hollow corner (n = 1) has C(theta) = 0 at every tilt: the centroid says nothing about
    # the tilt, the start is not finite and the callers' rows fall back to the grid start.
    quiet = np.errstate(divide="ignore", invalid="ignore") if not n > 1.0 else nullcontext()
    with quiet:
        th = np.clip(r / (l * (1.0 - 1.0 / n)), 0.0, 1.2)
        for _ in range(8):
            s, c = np.sin(th), np.cos(th)
            sn = s / n
            cn = np.sqrt(1.0 - sn * sn)
            tn = sn / cn
            f = l * (s - tn * c) - r
            fp = l * (c - c * c / (n * cn**3) + tn * s)
            th = np.clip(th - f / fp, 0.0, 1.5)
    return th


def line_model(
    phi: ArrayLike,
    theta: ArrayLike,
    psi: ArrayLike,
    l: float,  # noqa: E741
    n: float,
    t_xy: ArrayLike | None = None,
    derivatives: bool = True,
    border: float = 0.0,
) -> LineModel:
    """The six model lines (and optionally their Jacobian) of poses ``(phi, theta, psi)``.

    Parameters
    ----------
    phi, theta, psi : array_like, shape (N,)
        Tilt azimuth, tilt and ``psi = gamma - phi``, radians.
    l, n : float
        Cube corner (mm, refractive index).
    t_xy : array_like, shape (N, 2), optional
        World xy of the apex, mm (default 0).
    derivatives : bool
        Also return the Jacobian w.r.t. ``(phi, theta, psi)`` (``d_alpha``, ``d_offset``).
    border : float
        Width of the entrance face's non-transmitting border, mm (:func:`slab_half_width`; a
        constant, so the Jacobian's form is unchanged).
    """
    phi = np.asarray(phi, float)[:, None]
    th = np.asarray(theta, float)[:, None]
    psi = np.asarray(psi, float)[:, None]
    s, c = np.sin(th), np.cos(th)
    sn = s / n
    cn = np.sqrt(1.0 - sn * sn)
    T = sn / cn
    C = l * (s - T * c)
    cpsi, spsi = np.cos(psi), np.sin(psi)
    cphi, sphi = np.cos(phi), np.sin(phi)
    ca = _COS_BETA * cpsi - _SIN_BETA * spsi  # a = beta + psi
    sa = _SIN_BETA * cpsi + _COS_BETA * spsi
    csa = c * sa
    q = ca * ca + csa * csa
    rq = np.sqrt(q)
    A = np.arctan2(csa, ca)
    cosA, sinA = ca / rq, csa / rq
    cmp_ = _COS_MU * cpsi - _SIN_MU * spsi  # mu + psi
    lT = l * T
    h = slab_half_width(l, lT, cmp_, border)
    dist = h * c / rq
    alpha = phi + A
    ua = cphi * cosA - sphi * sinA
    va = sphi * cosA + cphi * sinA
    centroid = np.concatenate([C * cphi, C * sphi], axis=1)
    offset = C * cosA + dist
    if t_xy is not None:
        t = np.asarray(t_xy, float)
        tx, ty = t[:, :1], t[:, 1:2]
        centroid = centroid + t
        offset = offset + ua * tx + va * ty
    if not derivatives:
        return LineModel(alpha, offset, dist, centroid, h)

    Tp = c / (n * cn**3)
    Cp = l * (c - Tp * c + T * s)
    iq = 1.0 / q
    A_a = c * iq
    A_t = -s * sa * ca * iq
    q_a = -2.0 * sa * ca * s * s
    q_t = -2.0 * c * s * sa * sa
    smp = _SIN_MU * cpsi + _COS_MU * spsi
    h_p = -lT * smp
    h_t = l * Tp * cmp_
    half_hc_q = 0.5 * dist * iq  # h c / (2 q^1.5)
    dist_p = c * h_p / rq - half_hc_q * q_a
    dist_t = (h_t * c - h * s) / rq - half_hc_q * q_t
    CsA = C * sinA
    if t_xy is not None:
        pt = -va * tx + ua * ty
        o_psi = -CsA * A_a + dist_p + pt * A_a
        o_th = Cp * cosA - CsA * A_t + dist_t + pt * A_t
    else:
        pt = np.zeros_like(alpha)
        o_psi = -CsA * A_a + dist_p
        o_th = Cp * cosA - CsA * A_t + dist_t
    d_alpha = (np.ones_like(alpha), A_t, A_a)
    d_offset = (pt, o_th, o_psi)
    # d/dphi at fixed gamma = d/dphi - d/dpsi, divided by theta; stable as theta -> 0.
    one_minus_c = 2.0 * np.sin(0.5 * th) ** 2
    inv_th = 1.0 / np.maximum(th, 1e-300)
    da_pg = one_minus_c * (1.0 - sa * sa * (1.0 + c)) * iq * inv_th
    # C sinA A_a - dist_p + pt (1 - A_a); C, T and q_a vanish with theta.
    do_pg = (CsA * A_a - dist_p) * inv_th
    if t_xy is not None:
        do_pg = do_pg + pt * da_pg
    return LineModel(alpha, offset, dist, centroid, h, d_alpha, d_offset, da_pg, do_pg)
