"""Inversion of measured edge lines to orientation: weighted least squares on the exact model.

Model
-----
The six edge lines of the returned-light polygon (numbering of :mod:`solver.forward`) are, in
closed form, with ``psi = gamma - phi``, ``c = cos theta``, ``a_j = beta_j + psi``
(``beta_j = 30 + 60 j`` deg the body normal azimuth of line ``j``) and
``theta_n = arcsin(sin theta / n)``:

* normal azimuth ``alpha_j = phi + atan2(c sin a_j, cos a_j)``;
* distance from the centroid ``h_k c / sqrt(cos^2 a_j + c^2 sin^2 a_j)`` with the slab
  half-width ``h_k = l / sqrt 2 + l tan(theta_n) cos(mu_k + psi)`` (``mu_k`` the side normal
  azimuth of the slab the line bounds);
* centroid ``C(theta) (cos phi, sin phi) + t`` with ``C = l (sin theta - tan(theta_n) cos theta)``;
* offset ``o_j = u_j . centroid + distance`` (the line is ``u_j . w = o_j``).

This is :func:`solver.forward.returned_polygon_batch` written for the lines only, with its
analytic Jacobian (the tests pin both to the forward model); it is about ten times faster.

Parameters
----------
The fit runs over the tilt vector ``(x, y) = theta (cos phi, sin phi)`` and ``gamma`` (smooth
at ``theta = 0``, where ``phi`` is undefined) and, with a free apex position, ``t = (t_x, t_y)``.

Identifiability
---------------
The polygon's shape (its lines relative to its centroid) is the same for ``R`` and for the
mirror pose ``D R Rz(60 deg) D`` with ``D = diag(1, 1, -1)``, i.e. ``(phi + 180 deg, theta,
gamma + 60 deg)`` up to the 120-degree symmetry; only the centroid tells them apart, and only
when the apex position ``t`` is known (the centroid then lies on the tilt side at distance
``C(theta)``, the mirror's on the opposite side). The default is therefore ``t = (0, 0)`` known
(docs/conventions.md); with ``t`` free both poses fit exactly, and the one needing the smaller
``|t|`` is reported with status :data:`AMBIGUOUS_TILT`'s message.

Line matching: the initial pose comes from the centroid (``phi``, ``theta`` through
``C(theta)``) and from the edge directions (``psi`` modulo 60 degrees, two candidates); each
measured line is matched to the model line nearest in angle, the better candidate kept, then
Levenberg-Marquardt on all lines weighted by their covariances. Everything is vectorised over
the batch.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import THETA_ZERO as CONVENTIONS_THETA_ZERO
from solver.conventions import angles_from_rotation, canonical_gamma, rotation_matrix
from solver.cube_corner import SIDE_NORMAL_AZIMUTHS, CubeCorner
from solver.errors import SolverError
from solver.forward import LINE_NORMAL_AZIMUTHS, SLAB_OF_LINE
from solver.metrics import wrap_angle

#: Status codes of an inversion (index into :data:`STATUS_TEXT`).
OK = 0
THETA_ZERO = 1  # a valid result whose tilt is consistent with 0: phi is undefined
AMBIGUOUS_TILT = 2  # free apex position: the mirror pose fits as well (result still valid)
BAD_INPUT = 3
NO_APERTURE = 4
MISFIT = 5
NO_CONVERGENCE = 6

STATUS_TEXT = {
    OK: "ok",
    THETA_ZERO: "tilt consistent with zero: phi is undefined (reported as fitted)",
    AMBIGUOUS_TILT: "apex position free: the mirror pose (phi + 180, theta, gamma + 60 deg) "
    "fits equally; the one with the smaller apex offset is reported",
    BAD_INPUT: "need 4 or 6 finite edge lines in opposite pairs",
    NO_APERTURE: "no orientation of this cube corner returns light with these edges",
    MISFIT: "the edges do not fit the cube-corner model (residual too large: wrong pixel "
    "size, l, n or image centre, or not a cube-corner image)",
    NO_CONVERGENCE: "the least-squares fit did not converge",
}

#: Statuses whose orientation is valid.
GOOD_STATUSES = (OK, THETA_ZERO, AMBIGUOUS_TILT)

_BETA = LINE_NORMAL_AZIMUTHS  # (6,)
_MU = SIDE_NORMAL_AZIMUTHS[SLAB_OF_LINE]  # (6,) side normal of the slab of each line
_SQRT_HALF = np.sqrt(0.5)
_COS_BETA, _SIN_BETA = np.cos(_BETA), np.sin(_BETA)
_COS_MU, _SIN_MU = np.cos(_MU), np.sin(_MU)

#: Misfit test: chi^2 per degree of freedom above this AND rms residual above
#: :data:`MISFIT_MIN_MM_FRACTION` of the polygon size.
MISFIT_CHI2 = 50.0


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
    h = l * _SQRT_HALF + lT * cmp_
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


@dataclass(frozen=True)
class LineFeatures:
    """Measured edge lines of a batch of images (world frame, radians and mm).

    Attributes
    ----------
    angle : ndarray, shape (N, m)
        Outward normal azimuth of each measured line.
    offset : ndarray, shape (N, m)
        The line is ``(cos angle, sin angle) . w = offset`` (w world xy, mm).
    cov : ndarray, shape (N, m, 2, 2)
        Covariance of ``(angle, offset)``.
    valid : ndarray of bool, shape (N, m)
        Which entries hold a measured line (4 or 6 per row, in opposite pairs).
    """

    angle: NDArray[np.float64]
    offset: NDArray[np.float64]
    cov: NDArray[np.float64]
    valid: NDArray[np.bool_]

    @classmethod
    def from_arrays(
        cls,
        angle: ArrayLike,
        offset: ArrayLike,
        cov: ArrayLike | None = None,
        valid: ArrayLike | None = None,
        sigma_angle: float = 1e-5,
        sigma_offset: float = 1e-4,
    ) -> LineFeatures:
        """Build features from arrays; without ``cov`` the lines are independent with the given
        standard deviations (rad, mm)."""
        ang = np.atleast_2d(np.asarray(angle, float))
        off = np.atleast_2d(np.asarray(offset, float))
        if ang.shape != off.shape:
            raise SolverError(f"angle {ang.shape} and offset {off.shape} shapes differ")
        if cov is None:
            cv = np.zeros(ang.shape + (2, 2))
            cv[..., 0, 0] = sigma_angle**2
            cv[..., 1, 1] = sigma_offset**2
        else:
            cv = np.asarray(cov, float).reshape(ang.shape + (2, 2))
        ok = np.isfinite(ang) & np.isfinite(off) & np.all(np.isfinite(cv), axis=(-1, -2))
        if valid is not None:
            ok &= np.atleast_2d(np.asarray(valid, bool))
        return cls(ang, off, cv, ok)


@dataclass
class InversionResult:
    """Orientation estimates of a batch (radians, mm).

    Attributes
    ----------
    phi, theta, gamma : ndarray, shape (N,)
        Canonical angles (gamma in [-60, 60) deg); NaN where the status is not good.
    R : ndarray, shape (N, 3, 3)
    normal : ndarray, shape (N, 3)
        Entrance normal ``R @ z``.
    cov : ndarray, shape (N, 3, 3)
        Covariance of ``(phi, theta, gamma)`` propagated from the lines' covariances.
    t_xy : ndarray, shape (N, 2)
        Apex position (given or fitted), mm.
    residual_mm : ndarray, shape (N,)
        RMS over the used lines of the offset residual (mm, perpendicular to the line).
    chi2 : ndarray, shape (N,)
        Weighted sum of squared residuals; ``dof`` its degrees of freedom.
    edges_used : ndarray of int, shape (N,)
    line_index : ndarray of int, shape (N, m)
        Model line ``j`` matched to each measured line (-1 where unused).
    iterations : ndarray of int, shape (N,)
    status : ndarray of int, shape (N,)
        One of the module's status codes; :meth:`message` gives the text.
    """

    phi: NDArray[np.float64]
    theta: NDArray[np.float64]
    gamma: NDArray[np.float64]
    R: NDArray[np.float64]
    normal: NDArray[np.float64]
    cov: NDArray[np.float64]
    t_xy: NDArray[np.float64]
    residual_mm: NDArray[np.float64]
    chi2: NDArray[np.float64]
    dof: NDArray[np.int_]
    edges_used: NDArray[np.int_]
    line_index: NDArray[np.int_]
    iterations: NDArray[np.int_]
    status: NDArray[np.int_]
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Where the orientation is valid."""
        return np.isin(self.status, GOOD_STATUSES)

    @property
    def sigma(self) -> NDArray[np.float64]:
        """Standard deviations of ``(phi, theta, gamma)``, radians, shape (N, 3)."""
        return np.sqrt(np.maximum(np.diagonal(self.cov, axis1=-2, axis2=-1), 0.0))

    def message(self, i: int) -> str:
        """Human-readable status of entry ``i``."""
        return STATUS_TEXT[int(self.status[i])]


def _pair_centroid(angle, offset, valid):
    """Centroid of centrally symmetric polygons from their opposite line pairs (LS), (N, 2).

    Returns the centroid and a flag of rows whose lines come in 2 or 3 opposite pairs.
    """
    N, m = angle.shape
    key = np.where(valid, np.mod(angle, 2 * np.pi), np.inf)
    order = np.argsort(key, axis=1)
    ang = np.take_along_axis(angle, order, 1)
    off = np.take_along_axis(offset, order, 1)
    count = valid.sum(1)
    ok = (count == 4) | (count == 6)
    half = np.where(ok, count // 2, 1)
    A = np.zeros((N, 2, 2))
    b = np.zeros((N, 2))
    rows = np.arange(N)
    for i in range(3):
        use = ok & (i < half)
        j1 = np.minimum(i, m - 1)
        j2 = np.minimum(i + half, m - 1)
        a1, a2 = ang[:, j1], ang[rows, j2]
        o1, o2 = off[:, j1], off[rows, j2]
        opposite = np.abs(wrap_angle(a1 - a2 - np.pi)) < np.deg2rad(25.0)
        ok &= opposite | ~use
        u = np.stack([np.cos(a1) - np.cos(a2), np.sin(a1) - np.sin(a2)], -1)
        w = np.where(use, 1.0, 0.0)[:, None]
        u = u * w
        rhs = np.where(use, o1 - o2, 0.0)
        A += u[:, :, None] * u[:, None, :]
        b += u * rhs[:, None]
    det = A[:, 0, 0] * A[:, 1, 1] - A[:, 0, 1] * A[:, 1, 0]
    ok &= np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    cx = (A[:, 1, 1] * b[:, 0] - A[:, 0, 1] * b[:, 1]) / det
    cy = (A[:, 0, 0] * b[:, 1] - A[:, 1, 0] * b[:, 0]) / det
    return np.stack([cx, cy], -1), ok


def _slots_from_pose(angle, valid, phi, theta, psi):
    """Model line ``j`` of each measured line given a pose (closed form), (N, m) ints (-1 unused),
    and a flag of rows where two measured lines fall on one model line."""
    c = np.cos(theta)[:, None]
    A = angle - phi[:, None]
    a = np.arctan2(np.sin(A) / c, np.cos(A))  # body azimuth of the line normal, plus psi
    j = np.mod(np.rint((a - psi[:, None] - _BETA[0]) / (np.pi / 3.0)), 6).astype(int)
    j = np.where(valid, j, -1)
    counts = np.zeros((angle.shape[0], 7), dtype=int)
    np.add.at(counts, (np.arange(angle.shape[0])[:, None], j), 1)
    return j, np.any(counts[:, :6] > 1, axis=1)


def _weights(cov, valid):
    """Inverse 2x2 covariances as (w_aa, w_ao, w_oo), each (N, m); zero where invalid."""
    a, b, d = cov[..., 0, 0], cov[..., 0, 1], cov[..., 1, 1]
    det = a * d - b * b
    good = valid & (det > 0) & (a > 0) & (d > 0)
    det = np.where(good, det, 1.0)
    W = np.stack([d / det, -b / det, a / det], 0)
    return np.where(good[None], W, 0.0), good


def _wrap(d: NDArray[np.float64]) -> NDArray[np.float64]:
    """Wrap into [-pi, pi) (fast path of metrics.wrap_angle)."""
    return d - (2.0 * np.pi) * np.floor(d / (2.0 * np.pi) + 0.5)


@dataclass(frozen=True)
class _Slots:
    """Measured lines re-ordered by the model line they match, (N, 6) (W: (3, N, 6))."""

    angle: NDArray[np.float64]
    offset: NDArray[np.float64]
    W: NDArray[np.float64]
    use: NDArray[np.bool_]

    def rows(self, r: NDArray) -> _Slots:
        return _Slots(self.angle[r], self.offset[r], self.W[:, r], self.use[r])


def _to_slots(feats: LineFeatures, W: NDArray, j: NDArray) -> _Slots:
    N, m = j.shape
    rows = np.repeat(np.arange(N), m).reshape(N, m)
    ok = j >= 0
    ang = np.zeros((N, 6))
    off = np.zeros((N, 6))
    Ws = np.zeros((3, N, 6))
    use = np.zeros((N, 6), dtype=bool)
    r, c = rows[ok], j[ok]
    ang[r, c] = feats.angle[ok]
    off[r, c] = feats.offset[ok]
    Ws[:, r, c] = W[:, ok]
    use[r, c] = True
    return _Slots(ang, off, Ws, use)


def _eval(P, sl: _Slots, l, n, free_t, t_fixed, jac=True):  # noqa: E741
    """Residuals ``(e_a, e_o)`` (N, 6), cost (N,), Jacobians ``(J_a, J_o)`` (N, 6, p), model."""
    x, y, g = P[:, 0], P[:, 1], P[:, 2]
    r = np.hypot(x, y)
    phi = np.arctan2(y, x)
    t = P[:, 3:5] if free_t else t_fixed
    lm = line_model(phi, r, g - phi, l, n, t, derivatives=jac)
    ea = np.where(sl.use, _wrap(sl.angle - lm.alpha), 0.0)
    eo = np.where(sl.use, sl.offset - lm.offset, 0.0)
    wa, wb, wo = sl.W
    cost = np.sum(wa * ea * ea + 2.0 * wb * ea * eo + wo * eo * eo, axis=1)
    if not jac:
        return (ea, eo), cost, None, lm
    da, do = lm.d_alpha, lm.d_offset
    dag, dog = lm.d_alpha_phi_gamma, lm.d_offset_phi_gamma
    rs = np.maximum(r, 1e-300)[:, None]
    cphi, sphi = (x[:, None] / rs), (y[:, None] / rs)
    # d/dx = -sin(phi) (d/dphi|gamma / theta) + cos(phi) d/dtheta; d/dy likewise; d/dgamma = d/dpsi
    cols_a = [-sphi * dag + cphi * da[1], cphi * dag + sphi * da[1], da[2]]
    cols_o = [-sphi * dog + cphi * do[1], cphi * dog + sphi * do[1], do[2]]
    if free_t:
        zero = np.zeros_like(ea)
        cols_a += [zero, zero]
        cols_o += [np.cos(lm.alpha), np.sin(lm.alpha)]
    m = sl.use[..., None]
    Ja = np.stack(cols_a, -1) * m
    Jo = np.stack(cols_o, -1) * m
    return (ea, eo), cost, (Ja, Jo), lm


def _normal_equations(J, W, e=None):
    """``H = J^T W J`` (N, p, p) and, with residuals, ``g = J^T W e`` (N, p)."""
    Ja, Jo = J
    WJa, WJo = _weighted_jacobian(J, W)
    H = np.matmul(np.swapaxes(Ja, 1, 2), WJa) + np.matmul(np.swapaxes(Jo, 1, 2), WJo)
    if e is None:
        return H, None
    g = np.sum(WJa * e[0][..., None] + WJo * e[1][..., None], axis=1)
    return H, g


def _init_known_t(feats: LineFeatures, t: NDArray, l: float, n: float):  # noqa: E741
    """Initial (x, y, gamma) and matches from the centroid and the edge directions."""
    cen, ok = _pair_centroid(feats.angle, feats.offset, feats.valid)
    rel = cen - t
    theta = theta_from_centroid_radius(np.hypot(rel[:, 0], rel[:, 1]), l, n)
    phi = np.arctan2(rel[:, 1], rel[:, 0])
    c = np.cos(theta)[:, None]
    A = feats.angle - phi[:, None]
    a = np.arctan2(np.sin(A) / c, np.cos(A))
    z = np.sum(np.where(feats.valid, np.exp(1j * (6.0 * a - np.pi)), 0.0), axis=1)
    psi0 = np.angle(z) / 6.0
    # Measured distances from the centroid against the model's: a candidate psi puts each line
    # on a slab; the projection factor c / sqrt(cos^2 a + c^2 sin^2 a) depends on a alone.
    dmeas = feats.offset - np.cos(feats.angle) * cen[:, :1] - np.sin(feats.angle) * cen[:, 1:]
    proj = c / np.sqrt(np.cos(a) ** 2 + (c * np.sin(a)) ** 2)
    sn = np.sin(theta) / n
    lT = (l * sn / np.sqrt(1.0 - sn * sn))[:, None]
    best_err = np.full(theta.shape, np.inf)
    best_psi = psi0
    best_j = None
    for k in range(2):
        psi = psi0 + k * np.pi / 3.0
        j = np.mod(np.rint((a - psi[:, None] - _BETA[0]) / (np.pi / 3.0)), 6).astype(int)
        j = np.where(feats.valid, j, 0)
        h = l * _SQRT_HALF + lT * np.cos(_MU[j] + psi[:, None])
        err = np.where(feats.valid, (dmeas - h * proj) ** 2, 0.0).sum(1)
        better = err < best_err
        best_err = np.where(better, err, best_err)
        best_psi = np.where(better, psi, best_psi)
        best_j = j if best_j is None else np.where(better[:, None], j, best_j)
    j = np.where(feats.valid, best_j, -1)
    counts = np.zeros((j.shape[0], 7), dtype=int)
    np.add.at(counts, (np.arange(j.shape[0])[:, None], j), 1)
    ok &= ~np.any(counts[:, :6] > 1, axis=1) & np.isfinite(best_err)
    th = np.maximum(theta, 1e-9)
    P = np.stack([th * np.cos(phi), th * np.sin(phi), best_psi + phi], -1)
    return P, j, ok


def _init_free_t(feats: LineFeatures, l: float, n: float):  # noqa: E741
    """Initial (x, y, gamma, tx, ty) by a coarse grid over the tilt (shape only); slow path."""
    cen, ok = _pair_centroid(feats.angle, feats.offset, feats.valid)
    N, m = feats.angle.shape
    dmeas = feats.offset - (np.cos(feats.angle) * cen[:, :1] + np.sin(feats.angle) * cen[:, 1:])
    th_grid = np.deg2rad(np.arange(1.0, 62.0, 2.0))
    ph_grid = np.deg2rad(np.arange(0.0, 360.0, 6.0))
    TH, PH = (g.ravel() for g in np.meshgrid(th_grid, ph_grid))
    best_err = np.full(N, np.inf)
    best = np.zeros((N, 3))
    for i in range(N):
        if not ok[i]:
            continue
        v = feats.valid[i]
        ang = feats.angle[i, v]
        A = ang[None, :] - PH[:, None]
        a = np.arctan2(np.sin(A) / np.cos(TH)[:, None], np.cos(A))
        psi0 = np.angle(np.sum(np.exp(1j * (6.0 * a - np.pi)), 1)) / 6.0
        for k in range(2):
            psi = psi0 + k * np.pi / 3.0
            lm = line_model(PH, TH, psi, l, n, None, derivatives=False)
            j = np.mod(np.rint((a - psi[:, None] - _BETA[0]) / (np.pi / 3.0)), 6).astype(int)
            dm = np.take_along_axis(lm.distance, j, 1)
            am = np.take_along_axis(lm.alpha, j, 1)
            err = ((dmeas[i, v][None] - dm) ** 2 + (l * _wrap(ang[None] - am)) ** 2).sum(1)
            g = int(np.argmin(err))
            if err[g] < best_err[i]:
                best_err[i] = err[g]
                best[i] = (PH[g], TH[g], psi[g])
    phi, theta, psi = best.T
    C = centroid_radius(theta, l, n)
    t = cen - C[:, None] * np.stack([np.cos(phi), np.sin(phi)], -1)
    P = np.stack([theta * np.cos(phi), theta * np.sin(phi), psi + phi, t[:, 0], t[:, 1]], -1)
    j, conflict = _slots_from_pose(feats.angle, feats.valid, phi, theta, psi)
    return P, j, ok & ~conflict & np.isfinite(best_err)


def _solve(H: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched ``H x = g`` with zero steps where H is singular."""
    try:
        return np.linalg.solve(H, g[..., None])[..., 0]
    except np.linalg.LinAlgError:
        out = np.zeros_like(g)
        for k in range(g.shape[0]):
            try:
                out[k] = np.linalg.solve(H[k], g[k])
            except np.linalg.LinAlgError:
                pass
        return out


def _gauss_newton2(P, sl, l, n, free_t, t, tol):  # noqa: E741
    """Two Gauss-Newton steps with one Jacobian (the fast path); flags rows needing the LM.

    The second step reuses the first Jacobian (chord method): from an initial error ``e`` the
    first step leaves ``O(e^2)``, the second ``O(e^3)``; a second step below ``tol`` proves
    convergence. The covariance uses the Jacobian at the start, off by ``O(e)`` relative.
    """
    e0, c0, J0, _ = _eval(P, sl, l, n, free_t, t)
    H, g = _normal_equations(J0, sl.W, e0)
    eye = 1e-300 * np.eye(P.shape[1])
    P1 = P + _solve(H + eye, g)
    e1, c1, _, _ = _eval(P1, sl, l, n, free_t, t, jac=False)
    WJa, WJo = _weighted_jacobian(J0, sl.W)
    g1 = np.sum(WJa * e1[0][..., None] + WJo * e1[1][..., None], axis=1)
    step = _solve(H + eye, g1)
    P2 = P1 + step
    # Residuals at P2 linearised from P1 (exact to second order in the step, below tol).
    e2 = tuple(e - np.einsum("nmp,np->nm", Jx, step) for e, Jx in zip(e1, J0, strict=True))
    wa, wb, wo = sl.W
    c2 = np.sum(wa * e2[0] ** 2 + 2.0 * wb * e2[0] * e2[1] + wo * e2[1] ** 2, axis=1)
    good = np.isfinite(c1) & (c1 <= c0 * (1.0 + 1e-6) + 1e-12)
    good &= np.max(np.abs(step[:, :3]), axis=1) < tol
    return P2, c2, J0, e2, good


def _weighted_jacobian(J, W):
    Ja, Jo = J
    wa, wb, wo = (w[..., None] for w in W)
    return wa * Ja + wb * Jo, wb * Ja + wo * Jo


def _levenberg_marquardt(P, sl, l, n, free_t, t, max_iter, tol):  # noqa: E741
    """Vectorised, damped LM (the safe path); returns P, cost, J, e, iterations, converged."""
    N, p = P.shape
    lam = np.full(N, 1e-3)
    e, cost, J, _ = _eval(P, sl, l, n, free_t, t)
    iters = np.zeros(N, dtype=int)
    done = np.zeros(N, dtype=bool)
    eye = np.eye(p)
    for _ in range(max_iter):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        sa = sl.rows(act)
        Ja = (J[0][act], J[1][act])
        H, g = _normal_equations(Ja, sa.W, (e[0][act], e[1][act]))
        diag = np.diagonal(H, axis1=1, axis2=2)
        step = _solve(H + (lam[act, None] * diag + 1e-300)[:, :, None] * eye, g)
        Pn = P[act] + step
        en, cn, Jn, _ = _eval(Pn, sa, l, n, free_t, None if t is None else t[act])
        better = np.isfinite(cn) & (cn <= cost[act] * (1.0 + 1e-12) + 1e-300)
        ia = act[better]
        P[ia], cost[ia] = Pn[better], cn[better]
        for full, part in ((e[0], en[0]), (e[1], en[1]), (J[0], Jn[0]), (J[1], Jn[1])):
            full[ia] = part[better]
        lam[act] = np.where(better, np.maximum(lam[act] * 0.1, 1e-9), lam[act] * 10.0)
        iters[act] += 1
        small = np.max(np.abs(step[:, :3]), axis=1) < tol
        done[act] = (small & better) | (lam[act] > 1e6)
    converged = done & (lam <= 1e6)
    return P, cost, J, e, iters, converged


def _fit(P, sl, l, n, free_t, t, max_iter, tol):  # noqa: E741
    """Gauss-Newton fast path, LM fallback on the rows where it did not settle."""
    N, p = P.shape
    P2, cost, J, e, good = _gauss_newton2(P, sl, l, n, free_t, t, tol)
    iters = np.full(N, 2)
    bad = np.flatnonzero(~good)
    if bad.size:
        Pb, cb, Jb, eb, it, cv = _levenberg_marquardt(
            P[bad].copy(), sl.rows(bad), l, n, free_t, None if t is None else t[bad], max_iter,
            tol)
        P2[bad], cost[bad] = Pb, cb
        for full, part in zip(J + e, Jb + eb, strict=True):
            full[bad] = part
        iters[bad] += it
        good[bad] = cv
    return P2, cost, J, e, iters, good


# ---------------------------------------------------------------------------------------------
# Fast path: known apex position, 6 columns, rows whose matching and convergence are proven.
# It runs in a (line, row) layout, so that sums over a row's lines are contiguous additions;
# it takes sin/cos of the measured angles once and of per-row scalars only; each measured line
# carries the constants of its model line (no scattering into slots); the weights are whitened
# (W = G^T G per line). Rows it cannot prove are handed to the general path unchanged.
# ---------------------------------------------------------------------------------------------

#: cos(mu_j + psi) = parity_j cos(beta_j + psi): line j bounds its own side (mu = beta) for
#: even j, the point-reflected twin (mu = beta + 180 deg) for odd j.
_PAR6 = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
assert np.allclose(np.cos(_MU), _PAR6 * np.cos(_BETA))
assert np.allclose(np.sin(_MU), _PAR6 * np.sin(_BETA))
#: Model line of slot index ``k + 4 - k1`` (k in -3..2 the rounded body sector, k1 in {0, 1}
#: the 60-degree candidate), and its constants.
_J7 = np.mod(np.arange(7) - 4, 6)
_CB7, _SB7, _PAR7 = np.cos(_BETA)[_J7], np.sin(_BETA)[_J7], _PAR6[_J7]
_P87 = 8.0 ** _J7
#: sum over the used lines of 8^j: a hexagon, or a parallelogram missing slab (s, s + 3).
_SLOT_SUMS = tuple([float(np.sum(8.0 ** np.arange(6)))]
                   + [float(np.sum(8.0 ** np.arange(6)) - 8.0**s - 8.0 ** (s + 3))
                      for s in range(3)])
#: A measured line is accepted by the fast path when its body azimuth is within this angle
#: times cos(theta) of its model line's: its image azimuth is then within half of it, so each
#: opposite pair is within 25 degrees of opposite (the general path's test) and the cyclic order
#: of the lines is the model's.
_FAST_DEV = np.deg2rad(12.5)
#: Rows per block of the fast path (its work arrays stay in the L2 cache).
FAST_CHUNK = 4096


@functools.lru_cache(maxsize=32)
def _theta_table(l: float, n: float):  # noqa: E741
    """theta(r) (the inverse of :func:`centroid_radius`) on a uniform grid of r, with its
    spacing: linear interpolation is good to ~1e-9 rad, enough for a starting point."""
    r = np.linspace(0.0, float(centroid_radius(1.5, l, n)), 20001)
    return theta_from_centroid_radius(r, l, n), r[1]


def _theta_lookup(r, l, n):  # noqa: E741
    """theta with C(theta) = r by linear interpolation in :func:`_theta_table` (clipped to
    [0, 1.5] rad as :func:`theta_from_centroid_radius`)."""
    tab, dr = _theta_table(float(l), float(n))
    u = np.minimum(r * (1.0 / dr), len(tab) - 1.0)
    u[~(u >= 0.0)] = 0.0  # NaN (rows rejected by the caller)
    i = np.minimum(u.astype(np.intp), len(tab) - 2)
    f = u - i
    return tab[i] * (1.0 - f) + tab[i + 1] * f


def _sym3_inverse(h00, h01, h02, h11, h12, h22):
    """Inverse of symmetric 3x3 matrices given by their (N,) entries, scaled to a unit
    diagonal first (as :func:`_safe_inverse`); the six entries and the scaled determinant."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s0, s1, s2 = 1.0 / np.sqrt(h00), 1.0 / np.sqrt(h11), 1.0 / np.sqrt(h22)
        b, c, e = h01 * (s0 * s1), h02 * (s0 * s2), h12 * (s1 * s2)
        a11, a12, a13 = 1.0 - e * e, c * e - b, b * e - c
        a22, a23, a33 = 1.0 - c * c, b * c - e, 1.0 - b * b
        det = a11 + b * a12 + c * a13
        idet = 1.0 / det
        inv = (a11 * (idet * s0 * s0), a12 * (idet * s0 * s1), a13 * (idet * s0 * s2),
               a22 * (idet * s1 * s1), a23 * (idet * s1 * s2), a33 * (idet * s2 * s2))
    return inv, det


def _sym3_apply(inv, g0, g1, g2):
    i00, i01, i02, i11, i12, i22 = inv
    return (i00 * g0 + i01 * g1 + i02 * g2, i01 * g0 + i11 * g1 + i12 * g2,
            i02 * g0 + i12 * g1 + i22 * g2)


class _FastLines:
    """Measured lines of a block in (6, N) layout: cos/sin of the angle, offset, whitening
    factors ``G = [[g11, g12], [0, g22]]`` (zero for unused lines; ``g12`` None when all are
    zero), the model line's cos/sin(beta_j) and parity."""

    __slots__ = ("cm", "sm", "o", "g11", "g12", "g22", "cb", "sb", "par")


def _fast_eval(L, x, y, g, l, n, t, jac):  # noqa: E741
    """Residuals ``(e_a, e_o)`` (6, N), whitened cost (N,), cos(theta) (N,) and, with ``jac``,
    the whitened Jacobian ``(J1, J2)`` (3 columns of (6, N) each) w.r.t. ``(x, y, gamma)`` of
    the lines ``L`` at poses ``(x, y, gamma)``; ``t`` the apex (2, N), None for the origin."""
    mul = np.multiply
    th = np.sqrt(x * x + y * y)
    flat = th <= 0.0
    rs = np.where(flat, 1.0, th)
    cphi = np.where(flat, 1.0, x / rs)
    sphi = y / rs
    cg, sg = np.cos(g), np.sin(g)
    cpsi = cg * cphi + sg * sphi
    spsi = sg * cphi - cg * sphi
    c, s = np.cos(th), np.sin(th)
    sn = s / n
    cn = np.sqrt(1.0 - sn * sn)
    T = sn / cn
    C = l * (s - T * c)
    lT = l * T
    # Model body azimuths a = beta_j + psi.
    ca = L.cb * cpsi
    ca -= mul(L.sb, spsi)
    sa = L.sb * cpsi
    sa += mul(L.cb, spsi)
    csa = sa * c
    irq = ca * ca
    irq += mul(csa, csa)
    np.sqrt(irq, out=irq)
    np.divide(1.0, irq, out=irq)  # 1 / sqrt(cos^2 a + c^2 sin^2 a)
    pca = L.par * ca
    h = pca * lT
    h += l * _SQRT_HALF
    # Angle residual: measured direction relative to phi against (cos a, c sin a).
    cAm = L.cm * cphi
    cAm += mul(L.sm, sphi)
    sAm = L.sm * cphi
    sAm -= mul(L.cm, sphi)
    num = sAm * ca
    num -= mul(cAm, csa)
    cAm *= ca
    sAm *= csa
    cAm += sAm
    ea = np.arctan2(num, cAm, out=num)
    # Offset residual: o = (C cos a + c h) / sqrt(q) (+ u . t).
    if t is None:
        om = C * ca
    else:
        p1 = cphi * t[0] + sphi * t[1]
        p2 = cphi * t[1] - sphi * t[0]
        om = (C + p1) * ca
        om += mul(p2, csa)
    om += mul(h, c)
    om *= irq
    eo = np.subtract(L.o, om, out=om)
    r1 = L.g11 * ea
    if L.g12 is not None:
        r1 += mul(L.g12, eo)
    r2 = L.g22 * eo
    cost = np.add.reduce(r1 * r1, 0)
    r2 *= r2
    cost += np.add.reduce(r2, 0)
    if not jac:
        return ea, eo, cost, c, None
    iq = irq * irq
    A_a = iq * c  # d A / d psi
    saca = sa * ca
    A_t = saca * iq
    A_t *= -s  # d A / d theta
    ssa = sa * sa
    one_minus_c_th = 2.0 * np.sin(0.5 * th) ** 2 / np.maximum(th, 1e-300)
    da_pg = ssa * (-(1.0 + c))
    da_pg += 1.0
    da_pg *= iq
    da_pg *= one_minus_c_th  # (d A / d phi at fixed gamma) / theta
    dist_iq = h * c
    dist_iq *= irq
    dist_iq *= iq  # dist / q
    Tp = c / (n * cn**3)
    Cp = l * (c - Tp * c + T * s)
    # dist_p = c h_p / sqrt(q) - dist q_a / (2 q), h_p = -lT par sa, q_a = -2 s^2 sa ca
    dist_p = L.par * sa
    dist_p *= irq
    dist_p *= -(c * lT)
    dist_p += mul(saca * (s * s), dist_iq)
    # dist_t = (h_t c - h s) / sqrt(q) - dist q_t / (2 q), h_t = l T' par ca, q_t = -2 c s sa^2
    dist_t = pca * (l * Tp * c)
    dist_t -= mul(h, s)
    dist_t *= irq
    ssa *= c * s
    ssa *= dist_iq
    dist_t += ssa
    CsA = csa * irq
    CsA *= C  # C sin A
    cosA = ca * irq
    inv_th = 1.0 / np.maximum(th, 1e-300)
    do_pg = CsA * A_a
    do_pg -= dist_p
    do_pg *= inv_th
    if t is None:
        pc = np.negative(CsA, out=CsA)
    else:
        sinA = csa * irq
        pt = p2 * cosA
        pt -= mul(p1, sinA)
        do_pg += mul(pt, da_pg)
        pc = np.subtract(pt, CsA, out=pt)
    o_psi = pc * A_a
    o_psi += dist_p
    o_th = cosA * Cp
    o_th += mul(pc, A_t)
    o_th += dist_t
    # Columns d/dx = -sin(phi) d_pg + cos(phi) d/dtheta, d/dy likewise, d/dgamma = d/dpsi.
    ms = -sphi
    Ja_x = da_pg * ms
    Ja_x += mul(A_t, cphi)
    Ja_y = da_pg * cphi
    Ja_y += mul(A_t, sphi)
    Jo_x = do_pg * ms
    Jo_x += mul(o_th, cphi)
    Jo_y = do_pg * cphi
    Jo_y += mul(o_th, sphi)
    J1 = [L.g11 * Ja_x, L.g11 * Ja_y, L.g11 * A_a]
    if L.g12 is not None:
        for a_, b_ in zip(J1, (Jo_x, Jo_y, o_psi), strict=True):
            a_ += mul(L.g12, b_)
    J2 = [L.g22 * Jo_x, L.g22 * Jo_y, L.g22 * o_psi]
    Jraw = (Ja_x, Ja_y, A_a, Jo_x, Jo_y, o_psi)
    return ea, eo, cost, c, (J1, J2, Jraw)


def _invert_block_fast(features, cube, t_xy, tol, misfit_check, scale_mm, dest=None):
    """The fast path of :func:`invert_lines` on one block (known apex, 6 columns).

    Returns the result of every row and a mask of the rows it proved (model lines unique, in
    opposite pairs, unchanged at the solution; two Gauss-Newton steps converged; covariance
    regular); the other rows' entries are to be replaced by the general path's. ``dest``
    (optional) holds the arrays ``R``, ``cov`` and ``normal`` to fill in place.
    """
    l, n = float(cube.l), float(cube.n)  # noqa: E741
    N = features.angle.shape[0]
    t = np.broadcast_to(np.asarray(t_xy, float), (N, 2))
    tT = None if not np.any(t) else np.ascontiguousarray(t.T)
    # Whitened weights of the lines (W = cov^-1 = G^T G) and validity, (6, N).
    cov = features.cov
    # (All (6, N) arrays C-contiguous: the sums over a row's lines run over the outer axis.)
    caa, cao, coo = (cov[:, :, i, k].T.copy() for i, k in ((0, 0), (0, 1), (1, 1)))
    ang = features.angle.T.copy()  # copies, C order: modified below
    L = _FastLines()
    L.o = features.offset.T.copy()
    with np.errstate(invalid="ignore", divide="ignore"):
        det = caa * coo - cao * cao
        v = np.ascontiguousarray(features.valid.T) & (det > 0) & (caa > 0) & (coo > 0)
        allv = bool(v.all())
        if not allv:
            ang[~v] = 0.0
            L.o[~v] = 0.0
            caa, cao, coo = (np.where(v, a_, z) for a_, z in ((caa, 1.0), (cao, 0.0), (coo, 1.0)))
            det = np.where(v, det, 1.0)
        # W = [[coo, -cao], [-cao, caa]] / det; g11 = sqrt(W00), g12 = W01 / g11,
        # g22 = sqrt(W11 - g12^2) = sqrt(1 / coo).
        g11 = np.sqrt(coo / det)
        g22 = np.sqrt(1.0 / coo)
        diag = not np.any(cao)
        g12 = None if diag else (-cao / det) / g11
        if not allv:
            g11 *= v
            g22 *= v
            if g12 is not None:
                g12 *= v
    L.g11, L.g12, L.g22 = g11, g12, g22
    vf = v.astype(float)
    cnt = np.add.reduce(vf, 0)
    L.cm, L.sm = np.cos(ang), np.sin(ang)
    # Centroid of a centrally symmetric polygon: sum_i u_i (u_i . c - o_i) = 0, since the
    # distances of a pair's lines cancel (no pairing needed).
    wcm = L.cm if allv else vf * L.cm
    wsm = L.sm if allv else vf * L.sm
    red = np.add.reduce
    suu, suv, svv = red(wcm * L.cm, 0), red(wcm * L.sm, 0), red(wsm * L.sm, 0)
    bu, bv = red(wcm * L.o, 0), red(wsm * L.o, 0)
    detc = suu * svv - suv * suv
    okc = detc > 1e-6
    idc = 1.0 / np.where(okc, detc, 1.0)
    cx, cy = (svv * bu - suv * bv) * idc, (suu * bv - suv * bu) * idc
    rx, ry = cx - t[:, 0], cy - t[:, 1]
    r = np.sqrt(rx * rx + ry * ry)
    # Below rounding (theta ~ 1e-12 rad) the azimuth is that of noise: take phi = theta = 0,
    # as the general path does for an exactly centred polygon (the 60-degree candidates then
    # tie, and the first is kept).
    rpos = r > 1e-12 * l
    rr = np.where(rpos, r, 1.0)
    cphi, sphi = np.where(rpos, rx / rr, 1.0), np.where(rpos, ry / rr, 0.0)
    theta0 = np.where(rpos, _theta_lookup(r, l, n), 0.0)  # theta = 0 below rounding
    c0, s0 = np.cos(theta0), np.sin(theta0)
    # Body azimuths a of the measured lines at (phi0, theta0): (cos A, sin A / c) normalised.
    cA = L.cm * cphi
    cA += L.sm * sphi
    sAc = L.sm * cphi
    sAc -= L.cm * sphi
    sAc *= 1.0 / c0
    bn = cA * cA
    bn += sAc * sAc
    np.sqrt(bn, out=bn)
    cA /= bn
    sAc /= bn
    cosa, sina = cA, sAc
    # psi modulo 60 deg from the mean of exp(6 i a) (the original's angle(z) / 6).
    c2 = cosa * cosa
    c2 -= sina * sina
    s2 = cosa * sina
    s2 *= 2.0
    c2s, s2s = c2 * c2, s2 * s2
    s6 = 3.0 * c2s
    s6 -= s2s
    s6 *= s2
    c6 = 3.0 * s2s
    np.subtract(c2s, c6, out=c6)
    c6 *= c2
    if not allv:
        s6 *= vf
        c6 *= vf
    psi0 = np.arctan2(-red(s6, 0), -red(c6, 0)) / 6.0
    cp0, sp0 = np.cos(psi0), np.sin(psi0)
    sb = sina * cp0
    sb -= cosa * sp0
    cb = cosa * cp0
    cb += sina * sp0
    kf = np.arctan2(sb, cb)
    kf -= np.pi / 6.0
    kf *= 3.0 / np.pi
    k = np.rint(kf)
    kf -= k
    np.abs(kf, out=kf)
    dev_ok = kf < (_FAST_DEV * 3.0 / np.pi) * c0
    # The candidates psi0 and psi0 + 60 deg by the distances d of the lines from the centroid:
    # d = (l / sqrt 2 + lT parity cos a) proj, proj = c / sqrt(cos^2 a + c^2 sin^2 a) = c bn;
    # the parity (-1)^k of the sector is sin(3 b), b = a - psi0 (nearly +-1).
    sn = s0 / n
    lT0 = l * sn / np.sqrt(1.0 - sn * sn)
    bn *= c0  # proj
    D = L.cm * cx
    D += L.sm * cy
    np.subtract(L.o, D, out=D)
    D -= (l * _SQRT_HALF) * bn
    E = sb * sb
    E *= -4.0
    E += 3.0
    E *= sb
    E *= cosa
    E *= bn
    E *= lT0
    if not allv:
        E *= vf
    sde = red(D * E, 0)
    k1 = sde < 0.0
    ki = (k + 4.0 - k1).astype(np.intp)
    acc = okc & np.isfinite(sde) & np.isfinite(r) & np.all(dev_ok if allv else dev_ok | ~v, axis=0)
    S = red(_P87[ki] if allv else vf * _P87[ki], 0)
    acc &= (S == _SLOT_SUMS[0]) | (S == _SLOT_SUMS[1]) | (S == _SLOT_SUMS[2]) | (
        S == _SLOT_SUMS[3])
    L.cb, L.sb, L.par = _CB7[ki], _SB7[ki], _PAR7[ki]
    th0 = np.maximum(theta0, 1e-9)
    x0, y0 = th0 * cphi, th0 * sphi
    g0 = psi0 + np.where(k1, np.pi / 3.0, 0.0) + np.arctan2(sphi, cphi)

    # Two Gauss-Newton steps sharing one Jacobian (as _gauss_newton2).
    ea, eo, cost0, _, (J1, J2, Jr) = _fast_eval(L, x0, y0, g0, l, n, tT, True)
    H = {}
    for p in range(3):
        for q in range(p, 3):
            a_ = J1[p] * J1[q]
            a_ += J2[p] * J2[q]
            H[p, q] = red(a_, 0)
    inv, detn = _sym3_inverse(H[0, 0], H[0, 1], H[0, 2], H[1, 1], H[1, 2], H[2, 2])

    def gradient(ea, eo):
        r1 = L.g11 * ea
        if L.g12 is not None:
            r1 += L.g12 * eo
        r2 = L.g22 * eo
        out = []
        for p in range(3):
            a_ = J1[p] * r1
            a_ += J2[p] * r2
            out.append(red(a_, 0))
        return out

    d0, d1, d2 = _sym3_apply(inv, *gradient(ea, eo))
    x1, y1, g1 = x0 + d0, y0 + d1, g0 + d2
    ea, eo, cost1, c1, _ = _fast_eval(L, x1, y1, g1, l, n, tT, False)
    gv = gradient(ea, eo)
    d0, d1, d2 = _sym3_apply(inv, *gv)
    x, y, g = x1 + d0, y1 + d1, g1 + d2
    # Cost at the second step, linearised from the first: c1 - g . d (exact for e1 - J d).
    cost = np.maximum(cost1 - (gv[0] * d0 + gv[1] * d1 + gv[2] * d2), 0.0)
    eo -= Jr[3] * d0
    eo -= Jr[4] * d1
    eo -= Jr[5] * d2
    with np.errstate(invalid="ignore"):
        acc &= np.isfinite(cost1) & (cost1 <= cost0 * (1.0 + 1e-6) + 1e-12)
        acc &= np.maximum(np.maximum(np.abs(d0), np.abs(d1)), np.abs(d2)) < tol
        acc &= np.abs(detn) > 1e-14
        # Matching unchanged at the solution: every line's body azimuth within 30 deg (with a
        # margin) of its model line's, since |d(image azimuth)/d(body azimuth)| >= cos(theta).
        np.abs(ea, out=ea)
        same = ea < (0.9 * np.pi / 6.0) * c1
        acc &= np.all(same if allv else same | ~v, axis=0)

    # Results.
    theta = np.sqrt(x * x + y * y)
    phi = np.arctan2(y, x)
    cth, sth = np.cos(theta), np.sin(theta)
    tpos = theta > 0
    tr = np.where(tpos, theta, 1.0)
    cf, sf = np.where(tpos, x / tr, 1.0), np.where(tpos, y / tr, 0.0)
    cg, sg = np.cos(g), np.sin(g)
    cps, sps = cg * cf + sg * sf, sg * cf - cg * sf
    R = np.empty((N, 3, 3)) if dest is None else dest["R"]
    R[:, 0, 0] = cf * cth * cps - sf * sps
    R[:, 0, 1] = -cf * cth * sps - sf * cps
    R[:, 0, 2] = cf * sth
    R[:, 1, 0] = sf * cth * cps + cf * sps
    R[:, 1, 1] = -sf * cth * sps + cf * cps
    R[:, 1, 2] = sf * sth
    R[:, 2, 0] = -sth * cps
    R[:, 2, 1] = sth * sps
    R[:, 2, 2] = cth
    sn = sth / n
    lT = l * sn / np.sqrt(1.0 - np.minimum(sn * sn, 1.0))
    aperture = theta < np.pi / 2
    for mu in SIDE_NORMAL_AZIMUTHS:
        aperture &= l * _SQRT_HALF + lT * (np.cos(mu) * cps - np.sin(mu) * sps) > 0
    status = np.where(aperture, OK, NO_APERTURE)
    used = cnt.astype(int)
    dof = np.maximum(2 * used - 3, 1)
    i00, i01, i02, i11, i12, i22 = inv
    r2 = np.maximum(theta, 1e-300)
    kx0, ky0 = -y / r2**2, x / r2**2  # d phi / d(x, y)
    kx1, ky1 = x / r2, y / r2  # d theta / d(x, y)
    cov = np.empty((N, 3, 3)) if dest is None else dest["cov"]
    cov[:, 0, 0] = kx0 * (i00 * kx0 + i01 * ky0) + ky0 * (i01 * kx0 + i11 * ky0)
    cov[:, 0, 1] = cov[:, 1, 0] = kx0 * (i00 * kx1 + i01 * ky1) + ky0 * (i01 * kx1 + i11 * ky1)
    cov[:, 1, 1] = kx1 * (i00 * kx1 + i01 * ky1) + ky1 * (i01 * kx1 + i11 * ky1)
    cov[:, 0, 2] = cov[:, 2, 0] = kx0 * i02 + ky0 * i12
    cov[:, 1, 2] = cov[:, 2, 1] = kx1 * i02 + ky1 * i12
    cov[:, 2, 2] = i22
    eo *= eo
    if not allv:
        eo *= vf
    residual = np.sqrt(red(eo, 0) / np.maximum(used, 1))
    if misfit_check:
        bad = (cost / dof > MISFIT_CHI2) & (residual > 0.05 * scale_mm)
        status = np.where((status == OK) & bad, MISFIT, status)
    sig_theta = np.sqrt(np.maximum(cov[:, 1, 1], 0.0))
    status = np.where((status == OK) & (theta < 3.0 * sig_theta), THETA_ZERO, status)
    # Canonical angles (as angles_from_rotation(R), which the flat rows use).
    pc = np.mod(phi, 2.0 * np.pi)
    pc[pc >= 2.0 * np.pi] = 0.0
    gc = canonical_gamma(g)
    flat = theta < CONVENTIONS_THETA_ZERO
    if np.any(flat):
        pf, tf, gf = angles_from_rotation(R[flat])
        pc[flat], gc[flat] = pf, gf
        theta = theta.copy()
        theta[flat] = tf
    good = (status == OK) | (status == THETA_ZERO) | (status == AMBIGUOUS_TILT)
    if not good.all():
        nan = np.where(good, 0.0, np.nan)
        pc, theta, gc = pc + nan, theta + nan, gc + nan
        R += nan[:, None, None]
    normal = np.empty((N, 3)) if dest is None else dest["normal"]
    normal[...] = R[:, :, 2]
    line_index = np.where(v, _J7[ki], -1).T
    res = InversionResult(
        phi=pc, theta=theta, gamma=gc, R=R, normal=normal, cov=cov, t_xy=np.array(t),
        residual_mm=residual, chi2=cost, dof=dof, edges_used=used, line_index=line_index,
        iterations=np.full(N, 2), status=status.astype(int),
    )
    return res, acc


#: Rows per block of the vectorised inversion (keeps the work arrays in cache).
CHUNK = 4096


def invert_lines(
    features: LineFeatures,
    cube: CubeCorner | None = None,
    t_xy: ArrayLike | None = (0.0, 0.0),
    max_iter: int = 40,
    tol: float = 1e-8,
    misfit_check: bool = True,
    scale_mm: float = 1.0,
) -> InversionResult:
    """Orientation of a batch of measured polygons by weighted least squares over their lines.

    Parameters
    ----------
    features : LineFeatures
        Measured lines (4 or 6 valid per row, in opposite pairs, any order).
    cube : CubeCorner, optional
        Default the seed's (l = 12.1 mm, n = 1.51).
    t_xy : array_like, shape (2,) or (N, 2), or None
        Known world xy of the apex, mm (default the origin); ``None`` fits it too (then the
        tilt sign is ambiguous, see the module docstring; slower initialisation).
    max_iter : int
        Iterations at most of the damped fallback (Levenberg-Marquardt).
    tol : float
        Converged when the last Gauss-Newton step is below this (radians); the error left is
        of the order of its square.
    misfit_check : bool
        Flag fits whose weighted residual is far above the lines' covariances
        (chi^2/dof > :data:`MISFIT_CHI2`) and whose RMS residual exceeds ``scale_mm``/20.
    scale_mm : float
        Length scale of the misfit test: the pixel size of the image, mm.

    Returns
    -------
    InversionResult
    """
    cube = cube or CubeCorner()
    N, m = features.angle.shape
    if t_xy is not None and m == 6:
        return _invert_known_t(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm)
    if N > CHUNK:
        tb = None if t_xy is None else np.broadcast_to(np.asarray(t_xy, float), (N, 2))
        parts = [
            _invert_block(
                LineFeatures(features.angle[i:i + CHUNK], features.offset[i:i + CHUNK],
                             features.cov[i:i + CHUNK], features.valid[i:i + CHUNK]),
                cube, None if tb is None else tb[i:i + CHUNK], max_iter, tol, misfit_check,
                scale_mm)
            for i in range(0, N, CHUNK)
        ]
        return InversionResult(**{f: np.concatenate([getattr(r, f) for r in parts])
                                  for f in _RESULT_FIELDS})
    return _invert_block(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm)


_RESULT_FIELDS = ("phi", "theta", "gamma", "R", "normal", "cov", "t_xy", "residual_mm", "chi2",
                  "dof", "edges_used", "line_index", "iterations", "status")


def _invert_known_t(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm):
    """Known apex: the fast path block by block, the general path for the rows it leaves."""
    N = features.angle.shape[0]
    if N == 0:
        return _invert_block(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm)
    t = np.broadcast_to(np.asarray(t_xy, float), (N, 2))
    out = None
    if N > FAST_CHUNK:
        out = InversionResult(
            phi=np.empty(N), theta=np.empty(N), gamma=np.empty(N), R=np.empty((N, 3, 3)),
            normal=np.empty((N, 3)), cov=np.empty((N, 3, 3)), t_xy=np.array(t),
            residual_mm=np.empty(N), chi2=np.empty(N), dof=np.empty(N, int),
            edges_used=np.empty(N, int), line_index=np.empty((N, 6), int),
            iterations=np.empty(N, int), status=np.empty(N, int))
    for i in range(0, N, FAST_CHUNK):
        sl = slice(i, min(i + FAST_CHUNK, N))
        blk = LineFeatures(features.angle[sl], features.offset[sl], features.cov[sl],
                           features.valid[sl])
        dest = None if out is None else {"R": out.R[sl], "cov": out.cov[sl],
                                         "normal": out.normal[sl]}
        res, acc = _invert_block_fast(blk, cube, t[sl], tol, misfit_check, scale_mm, dest)
        if not acc.all():
            rest = np.flatnonzero(~acc)
            sub = LineFeatures(blk.angle[rest], blk.offset[rest], blk.cov[rest],
                               blk.valid[rest])
            rr = _invert_block(sub, cube, t[sl][rest], max_iter, tol, misfit_check, scale_mm)
            for f in _RESULT_FIELDS:
                getattr(res, f)[rest] = getattr(rr, f)
        if out is None:
            return res
        for f in _RESULT_FIELDS:
            if f not in ("R", "cov", "normal", "t_xy"):
                getattr(out, f)[sl] = getattr(res, f)
    return out


def _invert_block(features, cube, t_xy, max_iter, tol, misfit_check, scale_mm):
    """:func:`invert_lines` on one block of rows."""
    l, n = cube.l, cube.n  # noqa: E741
    N, m = features.angle.shape
    free_t = t_xy is None
    valid = features.valid.copy()
    W, wgood = _weights(features.cov, valid)
    valid &= wgood
    feats = LineFeatures(np.where(valid, features.angle, 0.0),
                         np.where(valid, features.offset, 0.0), features.cov, valid)
    if free_t:
        t = None
        P, j, ok = _init_free_t(feats, l, n)
    else:
        t = np.broadcast_to(np.asarray(t_xy, float), (N, 2)).copy()
        P, j, ok = _init_known_t(feats, t, l, n)
    j = np.where(ok[:, None], j, -1)
    p = P.shape[1]
    status = np.where(ok, OK, BAD_INPUT)
    Pfit = P.copy()
    iters = np.zeros(N, dtype=int)
    conv = np.zeros(N, dtype=bool)
    cost = np.full(N, np.inf)
    J = (np.zeros((N, 6, p)), np.zeros((N, 6, p)))
    e = (np.zeros((N, 6)), np.zeros((N, 6)))
    sl = _to_slots(feats, W, j)
    rows = np.flatnonzero(ok)
    for _round in range(3):
        if rows.size == 0:
            break
        tr = None if t is None else t[rows]
        Pr, cr, Jr, er, it, cv = _fit(Pfit[rows], sl.rows(rows), l, n, free_t, tr, max_iter, tol)
        Pfit[rows], cost[rows] = Pr, cr
        for full, part in zip(J + e, Jr + er, strict=True):
            full[rows] = part
        iters[rows] += it
        conv[rows] = cv
        # Re-match the lines at the solution; refit the rows whose matching changed.
        phi = np.arctan2(Pr[:, 1], Pr[:, 0])
        th = np.hypot(Pr[:, 0], Pr[:, 1])
        new_j, conflict = _slots_from_pose(feats.angle[rows], valid[rows], phi, th, Pr[:, 2] - phi)
        changed = np.any(new_j != j[rows], axis=1) & ~conflict
        rows = rows[changed]
        if rows.size:
            j[rows] = new_j[changed]
            sl = _to_slots(feats, W, j)
    status = np.where(ok & ~conv, NO_CONVERGENCE, status)

    # Results.
    x, y, g = Pfit[:, 0], Pfit[:, 1], Pfit[:, 2]
    theta = np.hypot(x, y)
    phi = np.arctan2(y, x)
    R = rotation_matrix(phi, theta, g)
    tfit = Pfit[:, 3:5] if free_t else t
    C = centroid_radius(theta, l, n)
    # Slab half-widths (entrance plane) must be positive for light to return.
    sn = np.sin(theta) / n
    lT = l * sn / np.sqrt(1.0 - np.minimum(sn * sn, 1.0))
    hw = l * _SQRT_HALF + lT[:, None] * np.cos(SIDE_NORMAL_AZIMUTHS + (g - phi)[:, None])
    aperture = np.all(hw > 0, axis=1) & (theta < np.pi / 2)
    status = np.where(ok & conv & ~aperture, NO_APERTURE, status)

    used = sl.use.sum(1)
    H, _ = _normal_equations(J, sl.W)
    dof = np.maximum(2 * used - p, 1)
    cov_p = _safe_inverse(H)
    # (x, y, gamma) -> (phi, theta, gamma)
    r2 = np.maximum(theta, 1e-300)
    K = np.zeros((N, 3, p))
    K[:, 0, 0], K[:, 0, 1] = -y / r2**2, x / r2**2
    K[:, 1, 0], K[:, 1, 1] = x / r2, y / r2
    K[:, 2, 2] = 1.0
    cov = K @ cov_p @ np.swapaxes(K, 1, 2)
    residual = np.sqrt(np.sum(e[1] ** 2, 1) / np.maximum(used, 1))
    if misfit_check:
        bad = (cost / dof > MISFIT_CHI2) & (residual > 0.05 * scale_mm)
        status = np.where(np.isin(status, GOOD_STATUSES) & bad, MISFIT, status)
    sig_theta = np.sqrt(np.maximum(cov[:, 1, 1], 0.0))
    status = np.where((status == OK) & (theta < 3.0 * sig_theta), THETA_ZERO, status)

    if free_t:
        # Report the mirror pose when it needs a smaller apex offset.
        u = np.stack([np.cos(phi), np.sin(phi)], -1)
        t_mirror = tfit + 2.0 * C[:, None] * u
        flip = np.linalg.norm(t_mirror, axis=1) < np.linalg.norm(tfit, axis=1)
        Dm = np.diag([1.0, 1.0, -1.0])
        Rm = Dm @ R @ rotation_matrix(0.0, 0.0, np.pi / 3) @ Dm
        R = np.where(flip[:, None, None], Rm, R)
        tfit = np.where(flip[:, None], t_mirror, tfit)
        status = np.where(status == OK, AMBIGUOUS_TILT, status)
    pc, tc, gc = angles_from_rotation(R)
    good = np.isin(status, GOOD_STATUSES)
    nan = np.where(good, 0.0, np.nan)
    # Line index of each measured line.
    line_index = np.where(ok[:, None] & valid, j, -1)
    return InversionResult(
        phi=pc + nan, theta=tc + nan, gamma=gc + nan, R=R + nan[:, None, None],
        normal=R[:, :, 2] + nan[:, None], cov=cov, t_xy=tfit, residual_mm=residual,
        chi2=cost, dof=dof, edges_used=used, line_index=line_index,
        iterations=iters, status=status.astype(int),
    )


def _safe_inverse(H: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched inverse; NaN where singular."""
    out = np.full_like(H, np.nan)
    scale = np.sqrt(np.abs(np.diagonal(H, axis1=1, axis2=2)))
    good = np.all(scale > 0, axis=1) & np.all(np.isfinite(H), axis=(1, 2))
    if np.any(good):
        s = scale[good]
        Hn = H[good] / (s[:, :, None] * s[:, None, :])
        det = np.linalg.det(Hn)
        ok = np.abs(det) > 1e-14
        inv = np.full_like(Hn, np.nan)
        if np.any(ok):
            inv[ok] = np.linalg.inv(Hn[ok])
        out[good] = inv / (s[:, :, None] * s[:, None, :])
    return out
