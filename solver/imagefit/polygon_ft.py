"""Analytic 2-D Fourier transform of a uniform polygon and its derivatives w.r.t. the vertices.

Convention: ``F(f) = integral over the polygon of exp(-2 pi i f . x) dA`` (f in cycles/mm,
x in mm, F in mm^2), so ``F(0)`` is the area.

Formula (divergence theorem, sum over edges). Edge ``e`` runs from ``A_e`` to ``B_e``
(counter-clockwise), ``d_e = B_e - A_e``, midpoint ``M_e``, outward normal times length
``m_e = (d_y, -d_x)``. With ``alpha_e = 2 pi f . d_e`` and ``phi_e = 2 pi f . (M_e - c)``
(``c`` the vertex mean, a numerically convenient origin)::

    F(f) = exp(-2 pi i f . c) * i / (2 pi |f|^2)
           * sum_e (f . m_e) [sinc(alpha_e / 2) exp(-i phi_e) - 1],   sinc(x) = sin(x) / x.

The ``- 1`` adds nothing (``sum_e m_e = 0``) but removes the cancellation at small ``|f|``:
each bracket is then ``O(|f|)`` and computed without loss (``exp(-i phi) - 1`` from
``sin^2(phi / 2)``, ``sinc - 1`` from its series), so the sum is ``O(|f|^2 D^2)`` term by
term; ``F(0)`` is the area exactly. Frequencies perpendicular to an edge (``alpha_e = 0``)
need nothing special: ``sinc(0) = 1``.

Vertex derivatives (shape derivative ``dF = closed integral exp(-2 pi i f . x) (dx . n) ds``
with ``dx`` linear along each edge)::

    dF / dA_e = exp(-2 pi i f . M_e) [sinc(alpha_e / 2) / 2 + i q(alpha_e)] m_e,
    dF / dB_e = exp(-2 pi i f . M_e) [sinc(alpha_e / 2) / 2 - i q(alpha_e)] m_e,
    q(a) = integral_{-1/2}^{1/2} s sin(a s) ds = (2 sin(a / 2) - a cos(a / 2)) / a^2,

and vertex ``j`` (ending edge ``j``, starting edge ``j + 1``) collects both.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.errors import SolverError

#: Below this |x| the series of sinc(x) - 1 is used (its truncation error is < 1e-16).
_SINC_SERIES = 0.3
#: Below this |a| the series of q(a) is used.
_Q_SERIES = 0.2


def _sinc_m1(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """sin(x) / x - 1 without cancellation."""
    out = np.empty_like(x)
    small = np.abs(x) < _SINC_SERIES
    s2 = x[small] ** 2
    out[small] = -s2 / 6.0 * (1.0 - s2 / 20.0 * (1.0 - s2 / 42.0 * (1.0 - s2 / 72.0 * (
        1.0 - s2 / 110.0))))
    b = x[~small]
    out[~small] = np.sin(b) / b - 1.0
    return out


def _q(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """q(a) = int_{-1/2}^{1/2} s sin(a s) ds."""
    out = np.empty_like(a)
    small = np.abs(a) < _Q_SERIES
    s = a[small]
    s2 = s * s
    out[small] = s * (1.0 / 12.0 - s2 / 480.0 + s2 * s2 / 53760.0 - s2 * s2 * s2 / 11612160.0)
    b = a[~small]
    out[~small] = (2.0 * np.sin(0.5 * b) - b * np.cos(0.5 * b)) / (b * b)
    return out


def _check(vertices: ArrayLike) -> NDArray[np.float64]:
    v = np.asarray(vertices, float)
    if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
        raise SolverError("polygon needs at least 3 finite (x, y) vertices")
    return v


def signed_area(vertices: ArrayLike) -> float:
    """Signed area of a polygon (positive counter-clockwise), mm^2."""
    v = _check(vertices)
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def polygon_ft(
    vertices: ArrayLike, fx: ArrayLike, fy: ArrayLike, orientation: float = 1.0
) -> NDArray[np.complex128]:
    """Fourier transform of the indicator of a polygon at frequencies ``(fx, fy)``.

    Parameters
    ----------
    vertices : array_like, shape (k, 2)
        Vertices, mm, counter-clockwise (or clockwise with ``orientation = -1``).
    fx, fy : array_like
        Frequencies, cycles/mm, any (broadcastable) shape.
    orientation : float
        +1 for counter-clockwise vertices, -1 for clockwise ones (the result is multiplied by
        it, so that it is always the transform of the polygon's indicator).

    Returns
    -------
    ndarray of complex
        ``F(fx, fy)``, mm^2.
    """
    F, _ = _ft(vertices, fx, fy, orientation, grad=False)
    return F


def polygon_ft_grad(
    vertices: ArrayLike, fx: ArrayLike, fy: ArrayLike, orientation: float = 1.0
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Fourier transform and its derivatives with respect to the vertex coordinates.

    Returns
    -------
    F : ndarray of complex, shape of the broadcast frequencies
    dF : ndarray of complex, shape (k, 2, ...)
        ``dF[j, c] = dF / d vertices[j, c]`` (mm).
    """
    return _ft(vertices, fx, fy, orientation, grad=True)


def _ft(vertices, fx, fy, orientation, grad):
    v = _check(vertices)
    fx, fy = np.broadcast_arrays(np.asarray(fx, float), np.asarray(fy, float))
    c = v.mean(axis=0)
    w = v - c
    A = w
    B = np.roll(w, -1, axis=0)  # edge e runs from vertex e to vertex e + 1 here
    d = B - A
    mid = 0.5 * (A + B)
    f2 = fx * fx + fy * fy
    zero = f2 == 0.0
    f2s = np.where(zero, 1.0, f2)
    two_pi = 2.0 * np.pi
    acc = np.zeros(fx.shape, complex)
    k = v.shape[0]
    dF = np.zeros((k, 2) + fx.shape, complex) if grad else None
    for e in range(k):
        fm = fx * d[e, 1] - fy * d[e, 0]  # f . m_e
        alpha = two_pi * (fx * d[e, 0] + fy * d[e, 1])
        phi = two_pi * (fx * mid[e, 0] + fy * mid[e, 1])
        s_half = np.sin(0.5 * phi)
        sin_phi = np.sin(phi)
        sm1 = _sinc_m1(0.5 * alpha)
        sinc = 1.0 + sm1
        # sinc * exp(-i phi) - 1 = (sinc - 1) + sinc (cos phi - 1) - i sinc sin phi
        re = sm1 - 2.0 * sinc * s_half * s_half
        im = -sinc * sin_phi
        acc += fm * (re + 1j * im)
        if grad:
            expm = (1.0 - 2.0 * s_half * s_half) - 1j * sin_phi  # exp(-i phi)
            qa = _q(alpha)
            ga = expm * (0.5 * sinc + 1j * qa)  # start vertex (index e)
            gb = expm * (0.5 * sinc - 1j * qa)  # end vertex (index e + 1)
            e1 = (e + 1) % k
            dF[e, 0] += ga * d[e, 1]
            dF[e, 1] -= ga * d[e, 0]
            dF[e1, 0] += gb * d[e, 1]
            dF[e1, 1] -= gb * d[e, 0]
    phase_arg = two_pi * (fx * c[0] + fy * c[1])
    phase = np.cos(phase_arg) - 1j * np.sin(phase_arg)
    F = 1j / (two_pi * f2s) * acc
    area = 0.5 * float(np.sum(w[:, 0] * B[:, 1] - B[:, 0] * w[:, 1]))
    F = np.where(zero, area, F) * phase * orientation
    if grad:
        dF *= phase * orientation
        return F, dF
    return F, None


def _lattice_exp(u: float, k: NDArray[np.int_], L: float):
    """``exp(2 pi i u k / L)`` for the integers ``k``, via a table over their range."""
    k0 = int(k.min())
    table = np.exp(2j * np.pi * u * np.arange(k0, int(k.max()) + 1) / L)
    return table, k - k0


def polygon_ft_lattice(
    vertices: ArrayLike, kx: NDArray[np.int_], ky: NDArray[np.int_], Lx: float, Ly: float,
    orientation: float = 1.0, grad: bool = True,
) -> tuple[NDArray[np.complex128], NDArray[np.complex128] | None]:
    """:func:`polygon_ft_grad` at lattice frequencies ``(kx / Lx, ky / Ly)``, faster.

    Every complex exponential ``exp(-2 pi i f . u)`` of a vertex-dependent point ``u`` factors
    into ``exp(-2 pi i kx u_x / Lx) exp(-2 pi i ky u_y / Ly)``: two look-ups in 1-D tables
    and a product instead of a sine and a cosine per frequency (the sines of the edge
    half-angles ``alpha / 2`` likewise). The small-argument series of ``sinc`` and ``q`` are
    used below ``|alpha| = 0.2``, where the quotients would lose
    digits. ``f = 0`` gives the area. Agreement with :func:`polygon_ft_grad`: round-off
    (tests/test_imagefit_polygon_ft.py).

    Parameters
    ----------
    vertices : array_like, shape (k, 2)
    kx, ky : ndarray of int, shape (n,)
    Lx, Ly : float
        Periods, mm (``f = k / L`` cycles/mm).
    orientation : float
        As in :func:`polygon_ft`.
    grad : bool
        Also the vertex derivatives.

    Returns
    -------
    F : ndarray of complex, shape (n,)
    dF : ndarray of complex, shape (k, 2, n) or None
    """
    v = _check(vertices)
    kx, ky = np.asarray(kx), np.asarray(ky)
    fx, fy = kx / Lx, ky / Ly
    c = v.mean(axis=0)
    w = v - c
    B = np.roll(w, -1, axis=0)
    d = B - w
    k = v.shape[0]
    acc = np.zeros(fx.shape, complex)
    dF = np.zeros((k, 2) + fx.shape, complex) if grad else None

    def expo(u, half=False):  # exp(-2 pi i f . u), or exp(-pi i f . u)
        tx, ix = _lattice_exp(-(0.5 if half else 1.0) * u[0], kx, Lx)
        ty, iy = _lattice_exp(-(0.5 if half else 1.0) * u[1], ky, Ly)
        return tx[ix] * ty[iy]

    # U_j = exp(-i pi f . w_j): exp(i alpha_e / 2) = U_e conj(U_e+1), exp(-i phi_e) = U_e U_e+1.
    U = [expo(w[j], half=True) for j in range(k)]
    for e in range(k):
        e1 = (e + 1) % k
        fm = fx * d[e, 1] - fy * d[e, 0]  # f . m_e
        x = np.pi * (fx * d[e, 0] + fy * d[e, 1])  # alpha / 2
        eh = U[e] * np.conj(U[e1])  # exp(i alpha / 2)
        em = U[e] * U[e1]  # exp(-i phi)
        s_x = eh.imag
        small = np.flatnonzero(np.abs(x) < 0.1)  # |alpha| < 0.2: series for sinc and q
        xs = x.copy()
        xs[small] = 1.0
        sinc = s_x / xs
        xm = x[small]
        x2 = xm * xm
        sinc[small] = 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0))
        acc += fm * (sinc * em - 1.0)
        if grad:
            qa = (s_x - x * eh.real) / (2.0 * xs * xs)
            a = 2.0 * xm
            a2 = a * a
            qa[small] = a * (1.0 / 12.0 - a2 / 480.0 + a2 * a2 / 53760.0
                             - a2 * a2 * a2 / 11612160.0)
            h = 0.5 * sinc * em
            iq = 1j * qa * em
            ga = h + iq
            gb = h - iq
            dF[e, 0] += ga * d[e, 1]
            dF[e, 1] -= ga * d[e, 0]
            dF[e1, 0] += gb * d[e, 1]
            dF[e1, 1] -= gb * d[e, 0]
    f2 = fx * fx + fy * fy
    zero = f2 == 0.0
    phase = expo(c) * orientation
    area = 0.5 * float(np.sum(w[:, 0] * B[:, 1] - B[:, 0] * w[:, 1]))
    F = np.where(zero, area, 1j / (2.0 * np.pi * np.where(zero, 1.0, f2)) * acc) * phase
    if grad:
        dF *= phase
    return F, dF
