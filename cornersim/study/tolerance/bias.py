"""Noise-free bias: the exact image of an imperfect corner, measured, solved as if ideal.

Measurement model (docs/study.md, "Tolerances of real cube corners"):

* The region is the exact returned region of the real corner
  (:func:`solver.forward_cut.returned_region`); its straight pieces are the measured lines
  (a piece's line is exact; pieces on one line merge). Curved pieces (a mount's arc) give no
  line; the solvers get what is left.
* Dihedral errors leave the region as it is (ideal faces, docs/cube_corners.md §6) but each
  sector's light leaves along its own sub-beam: every boundary point ``q`` is the exit of the
  ray entering at ``2 c - q``; that ray is traced exactly through the real faces in its face
  order (:func:`solver.forward_dihedral.sub_beam_exit`), and a telecentric camera focused
  ``defocus`` away sees it displaced by ``defocus * (d_x, d_y) / d_z``
  (:func:`solver.forward_dihedral.telecentric_image`); a sub-beam outside the acceptance
  half-angle is lost. Each edge is then sampled at :data:`SAMPLES` points and fitted by total
  least squares.
* Line covariances are those of an edge fit of length ``L``: perpendicular position
  ``s^2 / L`` at the edge's midpoint, angle ``12 s^2 / L^3`` (the scale ``s`` drops out of a
  noise-free bias), so the lsq solver weighs the edges as it does on an image.
* The seed's method gets the six lines' distances from the centroid of the polygon they bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.conventions import rotation_matrix
from solver.cube_corner import CubeCorner
from solver.errors import SolverError
from solver.forward_cut import face_order, returned_region
from solver.forward_dihedral import ORDERS, sub_beam_exit, telecentric_image
from solver.forward_dihedral_region import ideal_faces
from solver.invert import invert_lines
from solver.invert.features import LineFeatures
from solver.metrics import angle_errors, geodesic_error
from solver.seed_method import solve_paper

#: Points sampled along each edge for the line fit of a displaced (dihedral) boundary.
SAMPLES = 400
#: Pieces whose normals agree to this (rad) and offsets to this (mm) lie on one line.
SAME_LINE_RAD, SAME_LINE_MM = 1e-9, 1e-9
ARCSEC = np.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class Lines:
    """Measured lines of one image: normal azimuth (rad), offset from the origin (mm),
    covariances (m, 2, 2), edge lengths (mm)."""

    angle: NDArray[np.float64]
    offset: NDArray[np.float64]
    cov: NDArray[np.float64]
    length: NDArray[np.float64]


def _edge_cov(angle: float, mid: NDArray, length: float) -> NDArray:
    """Covariance of ``(angle, offset)`` of a box-pixel edge fit of this length (unit scale)."""
    va, vp = 12.0 / length**3, 1.0 / length
    tm = float(np.array([-np.sin(angle), np.cos(angle)]) @ mid)
    return np.array([[va, va * tm], [va * tm, vp + va * tm * tm]])


def _pieces(region) -> list[tuple[float, float, NDArray, NDArray]]:
    """Straight pieces as (normal angle, offset, start, end), world mm, merged per line."""
    out: list[tuple[float, float, NDArray, NDArray]] = []
    corners = region.corners
    k = len(corners)
    # edges hold the straight pieces in corner order; recover each piece's end points
    ends = []
    for i in range(k):
        a, b = corners[i], corners[(i + 1) % k]
        nvec = np.array([b[1] - a[1], a[0] - b[0]])
        if np.linalg.norm(nvec) == 0:
            continue
        ang = float(np.mod(np.arctan2(nvec[1], nvec[0]), 2 * np.pi))
        ends.append((ang, a, b))
    for ang, dist in region.edges:
        n = np.array([np.cos(ang), np.sin(ang)])
        off = dist + float(n @ region.centroid)
        match = [(a, s, e) for a, s, e in ends if abs(np.angle(np.exp(1j * (a - ang)))) < 1e-6
                 and abs(float(n @ s) - off) < 1e-6]
        s, e = (match[0][1], match[0][2]) if match else (None, None)
        for j, (a0, o0, s0, e0) in enumerate(out):
            if (abs(np.angle(np.exp(1j * (a0 - ang)))) < SAME_LINE_RAD
                    and abs(o0 - off) < SAME_LINE_MM):
                pts = np.array([s0, e0, s, e])
                t = pts @ np.array([-n[1], n[0]])
                out[j] = (a0, o0, pts[np.argmin(t)], pts[np.argmax(t)])
                break
        else:
            out.append((ang, off, s, e))
    return out


def _displaced(R: NDArray, cube: CubeCorner, region, pts: NDArray, defocus: float,
               acceptance: float) -> tuple[NDArray, NDArray]:
    """Image points of boundary points ``pts`` (exits) under the sub-beam model; kept mask."""
    geo = region.geometry
    entry = 2.0 * region.centroid - pts
    u = geo.to_body(entry) - geo.B
    order = face_order(geo, u / np.linalg.norm(u, axis=1)[:, None])
    out = np.empty_like(pts)
    kept = np.ones(len(pts), bool)
    for faces in ORDERS:
        sel = np.all(order == np.array(faces), axis=1)
        if not np.any(sel):
            continue
        x, d = sub_beam_exit(R, cube, entry[sel], faces)
        Pb = geo.to_body(x)  # the exit point on the (tilted) entrance face, body frame
        z = np.column_stack([Pb, cube.l + Pb @ geo.q]) @ R[2]
        # From its exit to the focal plane (the axis point's plane, world z = R[2] . (0,0,l),
        # plus the defocus): the beam's tilt times that distance.
        shift, ok = telecentric_image(d, (cube.l * R[2, 2] + defocus - z)[:, None], acceptance)
        out[sel], kept[sel] = x + shift, ok
    return out, kept


def measure(R: NDArray, cube: CubeCorner, defocus: float = 0.0,
            acceptance_deg: float = 90.0) -> Lines:
    """The measured lines of ``cube``'s exact image at rotation ``R`` (module docstring)."""
    # The ideal faces' region, whose boundary is then displaced through the real faces
    # (the exact region of solver.forward_dihedral_region is already displaced).
    region = returned_region(R, ideal_faces(cube))
    pieces = _pieces(region)
    dihedral = any(v != 0.0 for v in cube.dihedral_errors_arcsec)
    ang, off, cov, length = [], [], [], []
    for a, o, s, e in pieces:
        if s is None:
            raise SolverError("a straight piece without its end corners")
        L = float(np.linalg.norm(e - s))
        if dihedral:
            f = (np.arange(SAMPLES) + 0.5) / SAMPLES
            pts, kept = _displaced(R, cube, region, s + f[:, None] * (e - s), defocus,
                                   acceptance_deg)
            pts = pts[kept]
            if len(pts) < 2:
                continue
            mid = pts.mean(axis=0)
            _, _, vt = np.linalg.svd(pts - mid)
            nrm = vt[1] if vt[1] @ np.array([np.cos(a), np.sin(a)]) > 0 else -vt[1]
            a, o = float(np.arctan2(nrm[1], nrm[0])), float(nrm @ mid)
            L = L * len(pts) / SAMPLES
        else:
            mid = 0.5 * (s + e)
        ang.append(a)
        off.append(o)
        cov.append(_edge_cov(a, mid, L))
        length.append(L)
    return Lines(np.array(ang), np.array(off), np.array(cov).reshape(-1, 2, 2), np.array(length))


def solve_lsq(lines: Lines, assumed: CubeCorner) -> NDArray | None:
    """Rotation from the lsq solver (apex on the axis), or None where it fails."""
    if len(lines.angle) not in (4, 6):
        return None
    feats = LineFeatures.from_arrays(lines.angle[None], lines.offset[None], lines.cov[None])
    r = invert_lines(feats, assumed, (0.0, 0.0), misfit_check=False)
    return r.R[0] if bool(r.ok[0]) else None


def _polygon_centroid(angle: NDArray, offset: NDArray) -> NDArray:
    """Area centroid of the convex polygon bounded by these lines (sorted by angle)."""
    o = np.argsort(np.mod(angle, 2 * np.pi))
    a, c = angle[o], offset[o]
    k = len(a)
    v = []
    for i in range(k):
        j = (i + 1) % k
        A = np.array([[np.cos(a[i]), np.sin(a[i])], [np.cos(a[j]), np.sin(a[j])]])
        v.append(np.linalg.solve(A, [c[i], c[j]]))
    v = np.array(v)
    x, y = v[:, 0], v[:, 1]
    cr = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = 0.5 * cr.sum()
    return np.array([np.sum((x + np.roll(x, -1)) * cr), np.sum((y + np.roll(y, -1)) * cr)]) / (
        6.0 * area)


def solve_seed(lines: Lines, assumed: CubeCorner) -> NDArray | None:
    """Rotation from the seed's method on the six lines, or None (not a hexagon, no root)."""
    if len(lines.angle) != 6:
        return None
    o = np.argsort(np.mod(lines.angle, 2 * np.pi))
    a, off = lines.angle[o], lines.offset[o]
    c = _polygon_centroid(a, off)
    dist = off - (np.cos(a) * c[0] + np.sin(a) * c[1])
    sol = solve_paper(a[None], dist[None], assumed, c[None])
    if not bool(sol.ok[0]):
        return None
    return rotation_matrix(sol.phi[0], sol.theta[0], sol.gamma[0])


def errors_arcsec(R_ref: NDArray, R_est: NDArray) -> dict[str, float]:
    """Geodesic and per-angle differences ``estimate - reference``, arcsec."""
    from solver.conventions import angles_from_rotation

    ref = angles_from_rotation(R_ref)
    est = angles_from_rotation(R_est)
    e = angle_errors(ref, est)
    out = {"geodesic": float(geodesic_error(R_ref, R_est)) / ARCSEC}
    out.update({k: float(v) / ARCSEC for k, v in e.items()})
    return out
