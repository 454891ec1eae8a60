"""Fitting one edge: its band of pixels, the area method, Gauss-Newton on the pixel values."""

from __future__ import annotations

import numpy as np

from solver.errors import SolverError
from solver.measure.profile import edge_profile

#: Pixels of the band on each side of an edge (plus three blur sigmas).
BAND_HALF_WIDTH_PX = 4
#: Clearance (pixels) that kept pixels must have from every other edge (corners left out).
CORNER_CLEARANCE_PX = 2.0
#: An edge needs at least this many pixels along it after the corners are left out.
MIN_EDGE_PX = 6.0
#: Pixels left out at both ends of every edge (guards against corners cut by edges too short
#: to be found).
END_TRIM_PX = 6.0


def band_pixels(p0, p1, others, H, W, half_width, clearance):
    """Pixel indices (v, u) of the band along edge p0 -> p1 (continuous (u, v) coordinates),
    corners left out: every kept pixel centre is ``clearance`` inside every other line."""
    d = p1 - p0
    length = np.hypot(*d)
    horizontal = abs(d[0]) >= abs(d[1])
    if horizontal:
        u = np.arange(int(np.floor(min(p0[0], p1[0]))), int(np.ceil(max(p0[0], p1[0]))) + 1)
        vc = p0[1] + (u + 0.5 - p0[0]) * d[1] / d[0]
        span = int(np.ceil(half_width * length / abs(d[0])))
        off = np.arange(-span, span + 1)
        vv = np.floor(vc)[:, None].astype(int) + off[None, :]
        uu = np.broadcast_to(u[:, None], vv.shape)
    else:
        v = np.arange(int(np.floor(min(p0[1], p1[1]))), int(np.ceil(max(p0[1], p1[1]))) + 1)
        uc = p0[0] + (v + 0.5 - p0[1]) * d[0] / d[1]
        span = int(np.ceil(half_width * length / abs(d[1])))
        off = np.arange(-span, span + 1)
        uu = np.floor(uc)[:, None].astype(int) + off[None, :]
        vv = np.broadcast_to(v[:, None], uu.shape)
    uu, vv = np.ascontiguousarray(uu), np.ascontiguousarray(vv)
    cu, cv = uu + 0.5, vv + 0.5
    along = ((cu - p0[0]) * d[0] + (cv - p0[1]) * d[1]) / length
    keep = (along >= END_TRIM_PX) & (along <= length - END_TRIM_PX)
    for nrm, off_ in others:  # inside-distance to each other line >= clearance
        keep &= (off_ - (nrm[0] * cu + nrm[1] * cv)) >= clearance
    # Whole lines (columns / rows) only, so that the area method sees the full transition.
    keep_line = np.all(keep, axis=1)
    keep_line &= np.all((uu >= 0) & (uu < W) & (vv >= 0) & (vv < H), axis=1)
    return uu[keep_line], vv[keep_line], horizontal


def drop_lines(uu, vv, exclude):
    """The band's lines (rows of ``uu``, ``vv``) that meet no pixel of ``exclude`` (H, W)."""
    ok = ~np.asarray(exclude, bool)[vv, uu].any(axis=1)
    return uu[ok], vv[ok]


def line_uv(p0, p1, centre):
    """Outward unit normal and offset (n . (u, v) = o) of the line through p0, p1 (pixels)."""
    d = p1 - p0
    nrm = np.array([d[1], -d[0]]) / np.hypot(*d)
    if nrm @ (centre - p0) > 0:
        nrm = -nrm
    return nrm, float(nrm @ p0)


def fit_edge(uu, vv, vals, horizontal, line0, a, b, s_a, s_b, var_floor, sigma, iterations):
    """Fit one edge in pixel coordinates; returns normal, offset, cov, midpoint, length, n, chi2.

    The model line is ``n(alpha) . (P - m) = delta`` with ``m`` the band's centre point,
    ``n = (cos alpha, sin alpha)`` in (u, v); pixel centres ``P = (u + 0.5, v + 0.5)``.
    """
    cu, cv = uu + 0.5, vv + 0.5
    contrast = a - b
    f = (vals - b) / contrast  # normalised values, (lines, span)
    nrm0, _ = line0
    # Area method: along each column (row) the sum of f is the length covered.
    if horizontal:
        pos = cv[:, 0] - 0.5  # top of the band
        covered = f.sum(axis=1)
        inside_down = nrm0[1] < 0  # outward normal up on screen: interior below (larger v)
        edge_v = np.where(inside_down, pos + f.shape[1] - covered, pos + covered)
        xs, ys = cu[:, 0], edge_v
        slope, icpt = np.polyfit(xs, ys, 1)
        d = np.array([1.0, slope])
        m = np.array([xs.mean(), slope * xs.mean() + icpt])
    else:
        pos = cu[:, 0] - 0.5
        covered = f.sum(axis=1)
        inside_right = nrm0[0] < 0
        edge_u = np.where(inside_right, pos + f.shape[1] - covered, pos + covered)
        ys, xs = cv[:, 0], edge_u
        slope, icpt = np.polyfit(ys, xs, 1)
        d = np.array([slope, 1.0])
        m = np.array([slope * ys.mean() + icpt, ys.mean()])
    nrm = np.array([d[1], -d[0]]) / np.hypot(*d)
    if nrm @ nrm0 < 0:
        nrm = -nrm
    alpha = np.arctan2(nrm[1], nrm[0])
    delta = 0.0
    P = np.stack([cu.ravel() - m[0], cv.ravel() - m[1]], -1)
    y = vals.ravel()
    wx, wy = abs(np.cos(alpha)), abs(np.sin(alpha))
    dvar = s_a * s_a - s_b * s_b
    for _ in range(iterations):
        nn = np.array([np.cos(alpha), np.sin(alpha)])
        tn = np.array([-np.sin(alpha), np.cos(alpha)])
        wx, wy = abs(nn[0]), abs(nn[1])
        s = delta - P @ nn  # positive inside
        F, dF = edge_profile(s, wx, wy, sigma)
        model = b + contrast * F
        var = np.maximum(s_b * s_b + dvar * np.clip(F, 0.0, 1.0), 0.0) + var_floor
        w = 1.0 / var
        r = y - model
        # ds/ddelta = 1, ds/dalpha = -P . tn
        j_d = contrast * dF
        j_a = -contrast * dF * (P @ tn)
        Hm = np.array([[np.sum(w * j_a * j_a), np.sum(w * j_a * j_d)],
                       [np.sum(w * j_a * j_d), np.sum(w * j_d * j_d)]])
        g = np.array([np.sum(w * j_a * r), np.sum(w * j_d * r)])
        try:
            step = np.linalg.solve(Hm, g)
        except np.linalg.LinAlgError as exc:
            raise SolverError("an edge fit failed (degenerate edge)") from exc
        alpha += step[0]
        delta += step[1]
        if max(abs(step[0]) * 100.0, abs(step[1])) < 1e-10:
            break
    nn = np.array([np.cos(alpha), np.sin(alpha)])
    tn = np.array([-np.sin(alpha), np.cos(alpha)])
    wx, wy = abs(nn[0]), abs(nn[1])
    s = delta - P @ nn
    F, dF = edge_profile(s, wx, wy, sigma)
    var = np.maximum(s_b * s_b + dvar * np.clip(F, 0.0, 1.0), 0.0) + var_floor
    w = 1.0 / var
    r = y - b - contrast * F
    j_d = contrast * dF
    j_a = -contrast * dF * (P @ tn)
    Hm = np.array([[np.sum(w * j_a * j_a), np.sum(w * j_a * j_d)],
                   [np.sum(w * j_a * j_d), np.sum(w * j_d * j_d)]])
    cov_ad = np.linalg.inv(Hm)
    chi2 = float(np.sum(w * r * r))
    # n . (P_abs - m) = delta  ->  n . P_abs = delta + n . m = o
    o = delta + float(nn @ m)
    # d o / d alpha = tn . m ; d o / d delta = 1
    T = np.array([[1.0, 0.0], [float(tn @ m), 1.0]])
    cov = T @ cov_ad @ T.T
    t_along = P @ tn
    length = float(t_along.max() - t_along.min()) if t_along.size else 0.0
    foot = m + delta * nn
    return nn, o, cov, foot, length, y.size, chi2
