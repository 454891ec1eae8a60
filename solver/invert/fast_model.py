"""Kernels of the fast path: line model and whitened residuals in a (line, row) layout.

The fast path (:mod:`solver.invert.fast`) keeps every (6, N) array C-contiguous, so that the
sums over a row's lines run over the outer axis; it takes sin/cos of the measured angles once
and of per-row scalars only, and each measured line carries the constants of its model line.
The arithmetic is that of :func:`solver.invert.line_model.line_model`, written in place.
"""

from __future__ import annotations

import functools

import numpy as np

from solver.invert.line_model import centroid_radius, slab_half_width, theta_from_centroid_radius


@functools.lru_cache(maxsize=32)
def theta_table(l: float, n: float):  # noqa: E741
    """theta(r) (the inverse of :func:`centroid_radius`) on a uniform grid of r, with its
    spacing: linear interpolation is good to ~1e-9 rad, enough for a starting point."""
    r = np.linspace(0.0, float(centroid_radius(1.5, l, n)), 20001)
    return theta_from_centroid_radius(r, l, n), r[1]


def theta_lookup(r, l, n):  # noqa: E741
    """theta with C(theta) = r by linear interpolation in :func:`theta_table` (clipped to
    [0, 1.5] rad as :func:`theta_from_centroid_radius`)."""
    tab, dr = theta_table(float(l), float(n))
    u = np.minimum(r * (1.0 / dr), len(tab) - 1.0)
    u[~(u >= 0.0)] = 0.0  # NaN (rows rejected by the caller)
    i = np.minimum(u.astype(np.intp), len(tab) - 2)
    f = u - i
    return tab[i] * (1.0 - f) + tab[i + 1] * f


def sym3_inverse(h00, h01, h02, h11, h12, h22):
    """Inverse of symmetric 3x3 matrices given by their (N,) entries, scaled to a unit
    diagonal first (as :func:`solver.invert.least_squares.safe_inverse`); returns the six
    entries and the scaled determinant."""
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


def sym3_apply(inv, g0, g1, g2):
    """``inv @ (g0, g1, g2)`` for symmetric 3x3 ``inv`` given by its six entries."""
    i00, i01, i02, i11, i12, i22 = inv
    return (i00 * g0 + i01 * g1 + i02 * g2, i01 * g0 + i11 * g1 + i12 * g2,
            i02 * g0 + i12 * g1 + i22 * g2)


class FastLines:
    """Measured lines of a block in (6, N) layout: cos/sin of the angle, offset, whitening
    factors ``G = [[g11, g12], [0, g22]]`` (zero for unused lines; ``g12`` None when all are
    zero), the model line's cos/sin(beta_j) and parity."""

    __slots__ = ("cm", "sm", "o", "g11", "g12", "g22", "cb", "sb", "par")


def fast_eval(L, x, y, g, l, n, t, jac, border=0.0):  # noqa: E741
    """Residuals ``(e_a, e_o)`` (6, N), whitened cost (N,), cos(theta) (N,) and, with ``jac``,
    the whitened Jacobian ``(J1, J2)`` (3 columns of (6, N) each) w.r.t. ``(x, y, gamma)`` of
    the lines ``L`` at poses ``(x, y, gamma)``; ``t`` the apex (2, N), None for the origin;
    ``border`` the entrance face's border, mm (:func:`solver.invert.line_model.slab_half_width`)."""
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
    h = slab_half_width(l, lT, pca, border)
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

