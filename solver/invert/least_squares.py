"""Weighted least squares over the matched lines: Gauss-Newton, then Levenberg-Marquardt.

The fit runs over the tilt vector ``(x, y) = theta (cos phi, sin phi)`` and ``gamma`` (smooth
at ``theta = 0``, where ``phi`` is undefined) and, with a free apex position, ``t = (t_x, t_y)``.
Everything is vectorised over the batch; the damped iteration is written out by hand because
no library solves a batch of small independent problems at once.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from solver.invert.line_model import line_model
from solver.invert.matching import Slots, wrap


def evaluate(P, sl: Slots, l, n, free_t, t_fixed, jac=True, border=0.0):  # noqa: E741
    """Residuals ``(e_a, e_o)`` (N, 6), cost (N,), Jacobians ``(J_a, J_o)`` (N, 6, p), model
    (``border``: the entrance face's border, mm, :func:`solver.invert.line_model.line_model`)."""
    x, y, g = P[:, 0], P[:, 1], P[:, 2]
    r = np.hypot(x, y)
    phi = np.arctan2(y, x)
    t = P[:, 3:5] if free_t else t_fixed
    lm = line_model(phi, r, g - phi, l, n, t, derivatives=jac, border=border)
    ea = np.where(sl.use, wrap(sl.angle - lm.alpha), 0.0)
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


def weighted_jacobian(J, W):
    """``W J`` line by line: the rows ``(W_aa J_a + W_ao J_o, W_ao J_a + W_oo J_o)``."""
    Ja, Jo = J
    wa, wb, wo = (w[..., None] for w in W)
    return wa * Ja + wb * Jo, wb * Ja + wo * Jo


def normal_equations(J, W, e=None):
    """``H = J^T W J`` (N, p, p) and, with residuals, ``g = J^T W e`` (N, p)."""
    Ja, Jo = J
    WJa, WJo = weighted_jacobian(J, W)
    H = np.matmul(np.swapaxes(Ja, 1, 2), WJa) + np.matmul(np.swapaxes(Jo, 1, 2), WJo)
    if e is None:
        return H, None
    g = np.sum(WJa * e[0][..., None] + WJo * e[1][..., None], axis=1)
    return H, g


def solve(H: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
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


def safe_inverse(H: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched inverse, scaled to a unit diagonal first; NaN where singular."""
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


def gauss_newton2(P, sl, l, n, free_t, t, tol, border=0.0):  # noqa: E741
    """Two Gauss-Newton steps with one Jacobian; flags rows needing the damped fallback.

    The second step reuses the first Jacobian (chord method): from an initial error ``e`` the
    first step leaves ``O(e^2)``, the second ``O(e^3)``; a second step below ``tol`` proves
    convergence. The covariance uses the Jacobian at the start, off by ``O(e)`` relative.
    """
    e0, c0, J0, _ = evaluate(P, sl, l, n, free_t, t, border=border)
    H, g = normal_equations(J0, sl.W, e0)
    eye = 1e-300 * np.eye(P.shape[1])
    P1 = P + solve(H + eye, g)
    e1, c1, _, _ = evaluate(P1, sl, l, n, free_t, t, jac=False, border=border)
    WJa, WJo = weighted_jacobian(J0, sl.W)
    g1 = np.sum(WJa * e1[0][..., None] + WJo * e1[1][..., None], axis=1)
    step = solve(H + eye, g1)
    P2 = P1 + step
    # Residuals at P2 linearised from P1 (exact to second order in the step, below tol).
    e2 = tuple(e - np.einsum("nmp,np->nm", Jx, step) for e, Jx in zip(e1, J0, strict=True))
    wa, wb, wo = sl.W
    c2 = np.sum(wa * e2[0] ** 2 + 2.0 * wb * e2[0] * e2[1] + wo * e2[1] ** 2, axis=1)
    good = np.isfinite(c1) & (c1 <= c0 * (1.0 + 1e-6) + 1e-12)
    good &= np.max(np.abs(step[:, :3]), axis=1) < tol
    return P2, c2, J0, e2, good


def levenberg_marquardt(P, sl, l, n, free_t, t, max_iter, tol, border=0.0):  # noqa: E741
    """Vectorised, damped LM (the safe path); returns P, cost, J, e, iterations, converged."""
    N, p = P.shape
    lam = np.full(N, 1e-3)
    e, cost, J, _ = evaluate(P, sl, l, n, free_t, t, border=border)
    iters = np.zeros(N, dtype=int)
    done = np.zeros(N, dtype=bool)
    settled = np.zeros(N, dtype=bool)
    eye = np.eye(p)
    for _ in range(max_iter):
        act = np.flatnonzero(~done)
        if act.size == 0:
            break
        sa = sl.rows(act)
        Ja = (J[0][act], J[1][act])
        H, g = normal_equations(Ja, sa.W, (e[0][act], e[1][act]))
        diag = np.diagonal(H, axis1=1, axis2=2)
        step = solve(H + (lam[act, None] * diag + 1e-300)[:, :, None] * eye, g)
        Pn = P[act] + step
        en, cn, Jn, _ = evaluate(Pn, sa, l, n, free_t, None if t is None else t[act],
                                 border=border)
        better = np.isfinite(cn) & (cn <= cost[act] * (1.0 + 1e-12) + 1e-300)
        ia = act[better]
        P[ia], cost[ia] = Pn[better], cn[better]
        for full, part in ((e[0], en[0]), (e[1], en[1]), (J[0], Jn[0]), (J[1], Jn[1])):
            full[ia] = part[better]
        # A step below tol with little damping (lambda <= 1: at least half the Gauss-Newton
        # step along every scaled direction) is convergence whether or not it lowered the
        # cost: at the minimum the cost's rounding (~1e-10 relative with offsets of mm and
        # sigmas of 1e-5 mm) can make it look worse, and rejecting it only raised the damping
        # until the row was given up (a rendered image with its apex 0.1 mm off the axis).
        small = np.max(np.abs(step[:, :3]), axis=1) < tol
        settled[act] = small & (better | (lam[act] <= 1.0))
        lam[act] = np.where(better, np.maximum(lam[act] * 0.1, 1e-9), lam[act] * 10.0)
        iters[act] += 1
        done[act] = settled[act] | (lam[act] > 1e6)
    converged = done & (settled | (lam <= 1e6))
    return P, cost, J, e, iters, converged


def fit(P, sl, l, n, free_t, t, max_iter, tol, border=0.0):  # noqa: E741
    """Gauss-Newton fast path, LM fallback on the rows where it did not settle.

    Returns the parameters (N, p), cost (N,), Jacobian and residuals at the solution,
    iterations (N,) and a converged flag (N,).
    """
    N, p = P.shape
    P2, cost, J, e, good = gauss_newton2(P, sl, l, n, free_t, t, tol, border)
    iters = np.full(N, 2)
    bad = np.flatnonzero(~good)
    if bad.size:
        Pb, cb, Jb, eb, it, cv = levenberg_marquardt(
            P[bad].copy(), sl.rows(bad), l, n, free_t, None if t is None else t[bad], max_iter,
            tol, border)
        P2[bad], cost[bad] = Pb, cb
        for full, part in zip(J + e, Jb + eb, strict=True):
            full[bad] = part
        iters[bad] += it
        good[bad] = cv
    return P2, cost, J, e, iters, good
