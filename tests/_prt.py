"""Polarisation ray trace (3 x 3 PRT matrices) of one beam ray through the cube corner: the
vector judge of the scalar two-beam model of the ghost (docs/optics.md).

Each interface multiplies the field by ``P = a_s s s^T + a_p p_out p_in^T + k_out k_in^T`` with
``s = k_in x n / |.|``, ``p = k x s`` (time dependence ``exp(-i omega t)``; in this basis
``r_p = (n2 cos 1 - n1 cos 2) / (n2 cos 1 + n1 cos 2)``, so a perfect conductor is
``r_s = -1, r_p = +1``). The back faces are glass against ``back`` (1.0: air, TIR; a complex
metal index; or ``"conductor"``). Float64/complex128, one ray at a time.

``python -m tests._prt`` prints the ghost's visibility and extra phase for a few poses and
exit points (the table in docs/optics.md).
"""

from __future__ import annotations

import numpy as np

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner, edge_directions
from solver.forward import refracted_direction_body


def fresnel(ci: float, n1: complex, n2: complex) -> tuple[complex, ...]:
    """``(r_s, r_p, t_s, t_p)`` from medium n1 to n2 at incidence cosine ``ci``; the
    transmitted cosine has Im >= 0 (evanescent waves decay)."""
    ct = np.sqrt(complex(1.0 - (n1 / n2) ** 2 * (1.0 - ci * ci)))
    if ct.imag < 0:
        ct = -ct
    rs = (n1 * ci - n2 * ct) / (n1 * ci + n2 * ct)
    rp = (n2 * ci - n1 * ct) / (n2 * ci + n1 * ct)
    ts = 2 * n1 * ci / (n1 * ci + n2 * ct)
    tp = 2 * n1 * ci / (n2 * ci + n1 * ct)
    return rs, rp, ts, tp


def _prt(k_in, k_out, eta, a_s, a_p):
    s = np.cross(k_in, eta)
    if np.linalg.norm(s) < 1e-12:  # normal incidence: any s
        s = np.cross(k_in, [1.0, 0.0, 0.0] if abs(k_in[0]) < 0.9 else [0.0, 1.0, 0.0])
    s = s / np.linalg.norm(s)
    return (a_s * np.outer(s, s) + a_p * np.outer(np.cross(k_out, s), np.cross(k_in, s))
            + np.outer(k_out, k_in))


def path_matrix(R, cube: CubeCorner, xy, trips: int, back="air"):
    """World PRT matrix of the beam ray at world xy (apex at the origin) to its ``trips``-th
    exit, its exit direction and its face sequence (``"0"``-``"2"`` back faces, ``"E"`` an
    internal reflection at the entrance face)."""
    e = edge_directions() @ R.T
    tri = cube.l * np.sqrt(3.0) * e
    N, n = R[:, 2], cube.n
    d = np.array([0.0, 0.0, -1.0])
    o = np.array([xy[0], xy[1], 10.0 * cube.l])
    p = o + ((tri[0] - o) @ N) / (d @ N) * d
    ci = -d @ N
    _, _, ts, tp = fresnel(ci, 1.0, n)
    dt = d / n + (ci / n - np.sqrt(1.0 - (1.0 - ci * ci) / n**2)) * N
    M = _prt(d, dt, N, ts, tp)
    d = dt
    normals = np.vstack([-e, N[None]])
    offsets = np.concatenate([np.zeros(3), [N @ tri[0]]])
    arrivals, order = 0, []
    for _ in range(8 * trips + 8):
        rate = normals @ d
        dist = np.where(rate > 0, (offsets - normals @ p) / np.where(rate > 0, rate, 1.0), np.inf)
        f = int(np.argmin(dist))
        p = p + dist[f] * d
        nf = normals[f]
        ci = d @ nf
        if f == 3:
            rs, rp, ts, tp = fresnel(ci, n, 1.0)
            arrivals += 1
            if arrivals == trips:
                st = n * np.sqrt(1.0 - ci * ci)
                dout = n * d + (np.sqrt(1.0 - st * st) - n * ci) * nf
                return _prt(d, dout, nf, ts, tp) @ M, dout, "".join(order)
            order.append("E")
        elif back == "conductor":
            rs, rp = -1.0, 1.0
            order.append(str(f))
        else:
            rs, rp, _, _ = fresnel(ci, n, 1.0 if back == "air" else back)
            order.append(str(f))
        dr = d - 2.0 * ci * nf
        M = _prt(d, dr, nf, rs, rp) @ M
        d = dr
    raise RuntimeError("the ray did not leave")


def ghost_coherence(pose_deg, l=2.0, n=1.51, q_body_xy=(0.0, 0.0), back="air"):  # noqa: E741
    """Unpolarised two-beam terms of the primary and the ghost leaving at the body point
    ``(q, l)`` of the entrance face: ``sqrt(I_g / I_p)``, the visibility
    ``V = |<E_p, E_g>| / sqrt(I_p I_g)`` and the extra phase ``psi = arg <E_p, E_g>`` beyond
    ``k * OPD`` (averages over two orthogonal input polarisations), and the face sequences.
    None when either ray does not return along +z."""
    R = rotation_matrix(*np.deg2rad(pose_deg))
    cube = CubeCorner(l, n)
    d = refracted_direction_body(R, n)
    B = l * d / d[2]
    Bp = np.array([-B[0], -B[1], l])
    Q = np.array([q_body_xy[0], q_body_xy[1], l])
    Mp, dp, op = path_matrix(R, cube, (R @ (2 * B - Q))[:2], 1, back)
    Mg, dg, og = path_matrix(R, cube, (R @ (4 * B - 2 * Bp - Q))[:2], 3, back)
    if abs(dp[2] - 1.0) > 1e-9 or abs(dg[2] - 1.0) > 1e-9:
        return None
    ins = np.eye(3)[:2]
    Ep, Eg = [Mp @ v for v in ins], [Mg @ v for v in ins]
    Ip = sum(np.vdot(a, a).real for a in Ep)
    Ig = sum(np.vdot(a, a).real for a in Eg)
    cross = sum(np.vdot(a, b) for a, b in zip(Ep, Eg, strict=True))
    return {"sqrt_g": float(np.sqrt(Ig / Ip)), "V": float(abs(cross) / np.sqrt(Ip * Ig)),
            "psi_rad": float(np.angle(cross)), "primary": op, "ghost": og}


if __name__ == "__main__":
    from cornersim.render.coatings import metal_index

    backs = {"tir": "air", "silver": metal_index("silver", 632.8),
             "aluminium": metal_index("aluminium", 632.8), "conductor": "conductor"}
    for pose in [(10.0, 0.5, 0.0), (10.0, 8.0, 0.0), (130.0, 8.0, 25.0), (200.0, 15.0, -30.0)]:
        for name, back in backs.items():
            rows = []
            for q in [(0.05, 0.02), (-0.3, 0.1), (0.2, -0.35), (0.0, 0.4), (-0.25, -0.25)]:
                r = ghost_coherence(pose, q_body_xy=q, back=back / 1.51 if name in (
                    "silver", "aluminium") else back)
                if r is not None:
                    rows.append(f"{r['primary']}/{r['ghost']}: V {r['V']:.3f} "
                                f"psi {np.degrees(r['psi_rad']):+.1f} deg")
            print(pose, name, "; ".join(rows))
