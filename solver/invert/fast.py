"""The fast path: known apex position, 6 columns, rows whose matching and convergence are proven.

It runs in a (line, row) layout, so that sums over a row's lines are contiguous additions; it
takes sin/cos of the measured angles once and of per-row scalars only; each measured line
carries the constants of its model line (no scattering into slots); the weights are whitened
(``W = G^T G`` per line). Two Gauss-Newton steps share one Jacobian; rows it cannot prove are
handed to the general path (:mod:`solver.invert.general`) unchanged. The result goes through
the same :func:`solver.invert.finalise.finalise` as the general path's.
"""

from __future__ import annotations

import numpy as np

from solver.centroid import least_squares_point
from solver.cube_corner import CubeCorner
from solver.invert.fast_model import FastLines, fast_eval, sym3_apply, sym3_inverse, theta_lookup
from solver.invert.features import LineFeatures
from solver.invert.finalise import finalise
from solver.invert.line_model import BETA, PARITY, SQRT_HALF, refraction_lever
from solver.invert.result import OK, InversionResult

#: Model line of slot index ``k + 4 - k1`` (k in -3..2 the rounded body sector, k1 in {0, 1}
#: the 60-degree candidate), and its constants.
_J7 = np.mod(np.arange(7) - 4, 6)
_CB7, _SB7, _PAR7 = np.cos(BETA)[_J7], np.sin(BETA)[_J7], PARITY[_J7]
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


def invert_fast(features: LineFeatures, cube: CubeCorner, t_xy, tol: float, misfit_check: bool,
                scale_mm: float) -> tuple[InversionResult, np.ndarray]:
    """The fast path of :func:`solver.invert.invert_lines` on one block (known apex, 6 columns).

    Returns the result of every row and a mask of the rows it proved (model lines unique, in
    opposite pairs, unchanged at the solution; two Gauss-Newton steps converged; covariance
    regular); the other rows' entries are to be replaced by the general path's.
    """
    l, n = float(cube.l), float(cube.n)  # noqa: E741
    u = float(cube.entrance_chamfer_mm)  # the slabs' border
    N = features.angle.shape[0]
    t = np.broadcast_to(np.asarray(t_xy, float), (N, 2))
    tT = None if not np.any(t) else np.ascontiguousarray(t.T)
    # Whitened weights of the lines (W = cov^-1 = G^T G) and validity, (6, N).
    cov = features.cov
    # (All (6, N) arrays C-contiguous: the sums over a row's lines run over the outer axis.)
    caa, cao, coo = (cov[:, :, i, k].T.copy() for i, k in ((0, 0), (0, 1), (1, 1)))
    ang = features.angle.T.copy()  # copies, C order: modified below
    L = FastLines()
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
    red = np.add.reduce
    # Centre of symmetry from all lines unpaired (solver.centroid).
    cx, cy, detc = least_squares_point(L.cm, L.sm, L.o, None if allv else vf, axis=0)
    okc = detc > 1e-6
    rx, ry = cx - t[:, 0], cy - t[:, 1]
    r = np.sqrt(rx * rx + ry * ry)
    # Below rounding (theta ~ 1e-12 rad) the azimuth is that of noise: take phi = theta = 0,
    # as the general path does for an exactly centred polygon (the 60-degree candidates then
    # tie, and the first is kept).
    rpos = r > 1e-12 * l
    rr = np.where(rpos, r, 1.0)
    cphi, sphi = np.where(rpos, rx / rr, 1.0), np.where(rpos, ry / rr, 0.0)
    theta0 = np.where(rpos, theta_lookup(r, l, n), 0.0)  # theta = 0 below rounding
    c0 = np.cos(theta0)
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
    # d = (l / sqrt 2 - u + lT parity cos a) proj, proj = c / sqrt(cos^2 a + c^2 sin^2 a) = c bn;
    # the parity (-1)^k of the sector is sin(3 b), b = a - psi0 (nearly +-1).
    lT0 = refraction_lever(theta0, l, n)
    bn *= c0  # proj
    D = L.cm * cx
    D += L.sm * cy
    np.subtract(L.o, D, out=D)
    D -= (l * SQRT_HALF - u) * bn  # d - h proj with h = slab_half_width(l, lT0, parity cos a, u)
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
    ea, eo, cost0, _, (J1, J2, Jr) = fast_eval(L, x0, y0, g0, l, n, tT, True, u)
    H = {}
    for p in range(3):
        for q in range(p, 3):
            a_ = J1[p] * J1[q]
            a_ += J2[p] * J2[q]
            H[p, q] = red(a_, 0)
    inv, detn = sym3_inverse(H[0, 0], H[0, 1], H[0, 2], H[1, 1], H[1, 2], H[2, 2])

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

    d0, d1, d2 = sym3_apply(inv, *gradient(ea, eo))
    x1, y1, g1 = x0 + d0, y0 + d1, g0 + d2
    ea, eo, cost1, c1, _ = fast_eval(L, x1, y1, g1, l, n, tT, False, u)
    gv = gradient(ea, eo)
    d0, d1, d2 = sym3_apply(inv, *gv)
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


    # Results, in the general path's layout.
    i00, i01, i02, i11, i12, i22 = inv
    cov_p = np.empty((N, 3, 3))
    cov_p[:, 0, 0], cov_p[:, 1, 1], cov_p[:, 2, 2] = i00, i11, i22
    cov_p[:, 0, 1], cov_p[:, 0, 2], cov_p[:, 1, 2] = i01, i02, i12
    cov_p[:, 1, 0], cov_p[:, 2, 0], cov_p[:, 2, 1] = i01, i02, i12
    eo *= eo
    if not allv:
        eo *= vf
    res = finalise(
        np.stack([x, y, g], -1), t, cov_p, cost, red(eo, 0), cnt.astype(int), np.full(N, OK),
        l, n, misfit_check, scale_mm, line_index=np.where(v, _J7[ki], -1).T,
        iterations=np.full(N, 2), border=u)
    return res, acc
