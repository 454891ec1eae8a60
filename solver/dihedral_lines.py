"""The shift of the six edge lines that known dihedral-angle errors cause, and its removal.

The inversions fit the ideal faces' lines (:func:`solver.forward.returned_polygon`, bit for
bit the corner without its errors). With errors the returned region is the union of the six
face orders' images (:func:`solver.forward_dihedral_region.dihedral_region`): each edge of the
ideal hexagon becomes one or two straight pieces (split where a dark line meets it), each
moved by ~``l delta`` and turned by ~``delta``. An edge fit of the image sees, to first order
in that displacement, the total-least-squares line of the pieces along the edge, each point
weighted alike (a displaced edge changes every pixel it crosses by its displacement).

:func:`line_shifts` gives that line minus the ideal line, per ideal line, at a pose;
:func:`corrected_lines` subtracts it from measured lines, so that the ideal inversion fits
them without the errors' bias. The shift varies slowly with the pose (its derivative is
~``delta`` per radian), so evaluated at the biased solution it is exact to second order: one
correction and one re-inversion suffice (on renders of l = 3 mm corners, a second pass moved
the answer by 0.0008 arcsec at errors (20, -15, 10) arcsec and by 0.018-0.030 arcsec at 40
arcsec; docs/solver.md, "Dihedral-angle errors on rendered images").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import ARCSEC, CubeCorner
from solver.forward import returned_polygon
from solver.forward_cut import returned_region
from solver.forward_dihedral_region import ideal_faces, supported
from solver.imagefit.lines import lines_of_polygon

#: A piece of the exact outline belongs to an ideal line when its normal is within this angle
#: of the line's (rad) and its midpoint this close to it (mm), each plus 4 ``l delta_max``
#: (4 ``delta_max`` for the angle): the pieces move by ~``l delta``, the slits' bridges and the
#: neighbouring edges (>= 30 deg away, or far) are left out.
PIECE_ANGLE_RAD, PIECE_DIST_MM = np.deg2rad(0.5), 0.01


def _wrap(a: ArrayLike) -> NDArray[np.float64]:
    return np.angle(np.exp(1j * np.asarray(a, float)))


def line_shifts(R: ArrayLike, cube: CubeCorner, t_xy: ArrayLike | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The ideal lines at a pose and what the dihedral errors add to each.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        The pose.
    cube : CubeCorner
        The corner with its errors (a straight cut without a mount:
        :func:`solver.forward_dihedral_region.supported`; otherwise the shifts are 0).
    t_xy : array_like, shape (2,), optional
        Apex position, world xy, mm.

    Returns
    -------
    angle : ndarray, shape (m,)
        Normal azimuths of the ideal faces' lines (rad), as :func:`returned_polygon` orders them.
    d_angle : ndarray, shape (m,)
        Normal azimuth of the exact outline's line along each minus the ideal (rad).
    d_offset : ndarray, shape (m,)
        Its offset minus the ideal's (mm; lines ``(cos a, sin a) . w = offset``).
    """
    ideal = ideal_faces(cube)
    ang, off = lines_of_polygon(returned_polygon(R, ideal, t_xy).vertices)
    d_ang, d_off = np.zeros_like(ang), np.zeros_like(off)
    if not supported(cube):
        return ang, d_ang, d_off
    corners = returned_region(R, cube, t_xy).corners
    a, b = corners, np.roll(corners, -1, axis=0)
    d = b - a
    length = np.linalg.norm(d, axis=1)
    keep = length > 0
    a, d, length = a[keep], d[keep], length[keep]
    normal = np.stack([d[:, 1], -d[:, 0]], -1) / length[:, None]
    mid = a + 0.5 * d
    dmax = float(np.max(np.abs(cube.dihedral_errors_arcsec))) * ARCSEC
    tol_a, tol_d = PIECE_ANGLE_RAD + 4.0 * dmax, PIECE_DIST_MM + 4.0 * cube.l * dmax
    for k, (a0, o0) in enumerate(zip(ang, off, strict=True)):
        n0 = np.array([np.cos(a0), np.sin(a0)])
        on = (normal @ n0 > np.cos(tol_a)) & (np.abs(mid @ n0 - o0) < tol_d)
        if not np.any(on):
            continue
        w = length[on]
        p, q = a[on], d[on]
        m1 = np.sum(w[:, None] * (p + 0.5 * q), axis=0) / w.sum()
        # Second moment of each segment x(s) = p + s q, s in [0, 1], times its length.
        m2 = np.einsum("k,ki,kj->ij", w, p, p) + 0.5 * (np.einsum("k,ki,kj->ij", w, p, q)
                                                          + np.einsum("k,ki,kj->ij", w, q, p))
        m2 = (m2 + np.einsum("k,ki,kj->ij", w, q, q) / 3.0) / w.sum()
        _, vec = np.linalg.eigh(m2 - np.outer(m1, m1))
        nrm = vec[:, 0] if vec[:, 0] @ n0 > 0 else -vec[:, 0]
        d_ang[k] = _wrap(np.arctan2(nrm[1], nrm[0]) - a0)
        d_off[k] = float(nrm @ m1) - o0
    return ang, d_ang, d_off


def corrected_lines(angle: ArrayLike, offset: ArrayLike, R: ArrayLike, cube: CubeCorner,
                    t_xy: ArrayLike | None = None
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Measured lines with the dihedral errors' shift at pose ``R`` (apex ``t_xy``) removed.

    Each measured line (NaN entries stay NaN) takes the shift of the ideal line nearest in
    normal azimuth; refit the result with the ideal corner (:func:`line_shifts`).

    Parameters
    ----------
    angle, offset : array_like, shape (m,)
        Measured lines: normal azimuths (rad) and offsets (mm).
    R, cube, t_xy
        As :func:`line_shifts`: the solution of the uncorrected lines and the known corner.

    Returns
    -------
    angle, offset : ndarray, shape (m,)
        The corrected lines.
    """
    ang = np.array(angle, float)
    off = np.array(offset, float)
    ideal, d_ang, d_off = line_shifts(R, cube, t_xy)
    ok = np.isfinite(ang)
    j = np.argmin(np.abs(_wrap(ideal[None, :] - ang[ok, None])), axis=1)
    ang[ok] -= d_ang[j]
    off[ok] -= d_off[j]
    return ang, off
