"""The seed paper's orientation method, over the corrected model, kept as a baseline.

The seed (Matveev) measures, in the image of the returned light, the distances ``x_p`` and
``y_p`` from the centroid to two edges and the angle ``gamma_p`` of the lower edge, then solves
``x_p = X(psi, theta)``, ``y_p = X(120 deg - psi, theta)`` by a double bisection and gets
``gamma`` from its equation (5).

Corrections (derived in docs/model.md and proven by the tests against :mod:`solver.raytrace`):

* The printed projection factor ``p`` mixes two axes: the image distance of a line whose
  normal makes the angle ``psi`` with the tilt plane is the entrance-plane distance times
  ``p(psi, theta) = cos(theta) / sqrt(cos^2 psi + sin^2 psi cos^2 theta)`` (area scale over
  the length scale along the line). The displacement term ``d - l cos(psi) tan(theta_n)`` of
  equation (2) is right.
* In this project's conventions the seed's combination ``phi + gamma`` is
  ``psi = 90 deg + gamma - phi`` (the seed measures ``phi`` the other way round and from
  another axis). With it, ``x_p`` belongs to the lower side of the entrance triangle (forward
  line 4), ``y_p`` to the side with body normal 150 deg (line 2), and equations (4)-(5) hold as
  printed: ``gamma = gamma_p + psi - arctan(tan(psi) cos(theta))``.

The bisections follow the seed: brackets of [-15 deg, 75 deg] for both ``psi`` and ``theta``,
halved until narrower than 1 arcsec. A measured hexagon does not say which of its six edges
is the lower side, so :func:`solve_paper` tries the six assignments (the 120-degree symmetry
and the choice between a side and its point-reflected twin) and keeps the one whose third
edge distance fits best. The method needs a hexagon: parallelograms (one slab missing) fail.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import angles_from_rotation, rotation_matrix
from solver.cube_corner import CubeCorner
from solver.forward import PolygonBatch, returned_polygon_batch

#: The seed's bracket for both bisections (radians).
SEED_BRACKET = (np.deg2rad(-15.0), np.deg2rad(75.0))
#: The seed's stopping width: one arcsecond (radians).
SEED_TOLERANCE = np.deg2rad(1.0 / 3600.0)


def bisection_steps(bracket: tuple[float, float], tolerance: float) -> int:
    """Number of halvings that bring ``bracket`` below ``tolerance``: ceil(log2(width / tol))."""
    return int(np.ceil(np.log2((bracket[1] - bracket[0]) / tolerance)))


def projection_factor(psi: ArrayLike, theta: ArrayLike) -> NDArray[np.float64]:
    """Corrected ``p(psi, theta)``: image distance over entrance-plane distance of a line.

    ``psi`` is the angle (radians) between the line's normal and the tilt plane, measured in
    the entrance plane; ``theta`` the tilt.
    """
    psi = np.asarray(psi, float)
    c = np.cos(theta)
    return c / np.sqrt(np.cos(psi) ** 2 + np.sin(psi) ** 2 * c * c)


def corrected_X(psi: ArrayLike, theta: ArrayLike, cube: CubeCorner) -> NDArray[np.float64]:
    """Corrected seed function ``X(psi, theta) = (d - l cos(psi) tan(theta_n)) p(psi, theta)``.

    The image distance (mm) from the centroid to the edge whose entrance-plane normal makes the
    angle ``psi`` with the tilt plane. ``theta_n = arcsin(sin(theta) / n)``. A non-transmitting
    border of the entrance face (``cube.entrance_chamfer_mm``, ``u``) narrows the face: ``d``
    is then ``l / sqrt 2 - u``.
    """
    theta = np.asarray(theta, float)
    theta_n = np.arcsin(np.sin(theta) / cube.n)
    d = cube.inradius - cube.entrance_chamfer_mm
    return (d - cube.l * np.cos(psi) * np.tan(theta_n)) * projection_factor(psi, theta)


def seed_features(batch: PolygonBatch) -> dict[str, NDArray[np.float64]]:
    """The seed's measured values of forward-model polygons.

    Returns
    -------
    dict
        ``x_p`` (mm, distance to the lower side, line 4), ``y_p`` (mm, line 2) and ``gamma_p``
        (radians in [-pi/2, pi/2): the angle of the lower edge against the horizontal, positive
        counter-clockwise).
    """
    gamma_p = np.mod(batch.line_angle[:, 4] - 1.5 * np.pi + 0.5 * np.pi, np.pi) - 0.5 * np.pi
    return {"x_p": batch.line_distance[:, 4], "y_p": batch.line_distance[:, 2], "gamma_p": gamma_p}


def _bisect(f, lo: NDArray, hi: NDArray, steps: int) -> tuple[NDArray, NDArray[np.bool_]]:
    """Vectorised bisection of ``f`` on ``[lo, hi]``: the midpoint and a sign-change flag."""
    f_lo = f(lo)
    ok = np.sign(f_lo) != np.sign(f(hi))
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        same = np.sign(f(mid)) == np.sign(f_lo)
        lo = np.where(same, mid, lo)
        hi = np.where(same, hi, mid)
    return 0.5 * (lo + hi), ok


@dataclass(frozen=True)
class SeedSolution:
    """Result of the seed's double bisection (radians; canonical angles of this project).

    Attributes
    ----------
    phi, theta, gamma : ndarray
        Canonical orientation angles (NaN where the method failed).
    psi : ndarray
        The seed's combined angle ``90 deg + gamma - phi`` as found by the outer bisection.
    theta_raw : ndarray
        The tilt as the inner bisection found it (may be negative inside the seed's bracket).
    ok : ndarray of bool
        Both bisections found a sign change in their brackets.
    iterations : int
        Inner bisection steps taken per solve (outer steps times inner steps), the seed's
        measure of cost.
    """

    phi: NDArray[np.float64]
    theta: NDArray[np.float64]
    gamma: NDArray[np.float64]
    psi: NDArray[np.float64]
    theta_raw: NDArray[np.float64]
    ok: NDArray[np.bool_]
    iterations: int


def solve_seed_features(
    x_p: ArrayLike,
    y_p: ArrayLike,
    gamma_p: ArrayLike,
    cube: CubeCorner,
    bracket: tuple[float, float] = SEED_BRACKET,
    tolerance: float = SEED_TOLERANCE,
) -> SeedSolution:
    """The seed's double bisection for (psi, theta), then equation (5) for gamma.

    Inner: along the line ``psi = alpha``, bisect ``theta`` for ``X(alpha, theta) = x_p``.
    Outer: along that curve, bisect ``alpha`` for ``X(120 deg - alpha, theta_alpha) = y_p``.

    Parameters
    ----------
    x_p, y_p : array_like
        Image distances from the centroid to the lower side and to the 150-degree side, mm.
    gamma_p : array_like
        Angle of the lower edge against the horizontal, radians.
    cube : CubeCorner
    bracket : tuple of float
        Bracket for both bisections, radians (the seed's [-15 deg, 75 deg]).
    tolerance : float
        Stop when the bracket is narrower than this, radians (the seed's 1 arcsec).
    """
    x_p, y_p, gamma_p = np.broadcast_arrays(
        np.asarray(x_p, float), np.asarray(y_p, float), np.asarray(gamma_p, float)
    )
    steps = bisection_steps(bracket, tolerance)
    lo0 = np.full(x_p.shape, bracket[0])
    hi0 = np.full(x_p.shape, bracket[1])

    def theta_on_curve(alpha: NDArray) -> tuple[NDArray, NDArray[np.bool_]]:
        return _bisect(lambda th: corrected_X(alpha, th, cube) - x_p, lo0, hi0, steps)

    def mismatch(alpha: NDArray) -> NDArray:
        theta, _ = theta_on_curve(alpha)
        return y_p - corrected_X(np.deg2rad(120.0) - alpha, theta, cube)

    psi, ok_outer = _bisect(mismatch, lo0, hi0, steps)
    theta, ok_inner = theta_on_curve(psi)
    gamma = gamma_p + psi - np.arctan(np.tan(psi) * np.cos(theta))  # equation (5)
    phi = 0.5 * np.pi + gamma - psi
    ok = ok_outer & ok_inner & np.all(np.isfinite([phi, theta, gamma]), axis=0)
    phi_c, theta_c, gamma_c = angles_from_rotation(rotation_matrix(phi, theta, gamma))
    nan = np.where(ok, 0.0, np.nan)
    return SeedSolution(
        phi_c + nan, theta_c + nan, gamma_c + nan, psi + nan, theta + nan, ok, steps * steps
    )


def solve_paper(
    line_angles: ArrayLike,
    line_distances: ArrayLike,
    cube: CubeCorner,
    centroid: ArrayLike | None = None,
    bracket: tuple[float, float] = SEED_BRACKET,
    tolerance: float = SEED_TOLERANCE,
) -> SeedSolution:
    """The seed's method on a measured hexagon whose edges are not labelled.

    The seed's double bisection (:func:`solve_seed_features`) runs once for each of six
    labellings: any of the three slabs may be the ``x_p`` edge, and the ``y_p`` edge may be
    the slab 120 degrees clockwise of it (the seed's system as printed) or counter-clockwise
    (the same system in ``-psi``, since ``X`` is even in ``psi``). Together they always put one
    candidate ``psi`` inside the seed's bracket. The labelling whose solution predicts the third
    slab's distance best wins.

    The polygon's shape does not distinguish ``(phi, gamma)`` from ``(phi + 180, gamma + 180)``
    (same distances, lines turned by 180 degrees). With ``centroid`` given, the candidate whose
    centroid (apex on the optical axis, t = 0) lies nearer wins; without it the seed's branch,
    ``gamma_p`` in [-90, 90) degrees, is kept.

    Parameters
    ----------
    line_angles : array_like, shape (N, 6)
        Outward normal azimuths (radians) of the six edges, in counter-clockwise order.
    line_distances : array_like, shape (N, 6)
        Their distances from the centroid, mm.
    cube : CubeCorner
    centroid : array_like, shape (N, 2), optional
        Measured polygon centroid in world xy, mm.

    Returns
    -------
    SeedSolution
        ``iterations`` counts the cost of one labelling, as the seed does.
    """
    angles = np.atleast_2d(np.asarray(line_angles, float))
    dist = np.atleast_2d(np.asarray(line_distances, float))
    N = angles.shape[0]
    best_err = np.full(N, np.inf)
    out = {key: np.full(N, np.nan) for key in ("phi", "theta", "gamma", "psi", "theta_raw")}
    iterations = bisection_steps(bracket, tolerance) ** 2
    for r in range(3):
        for s in (1, -1):
            y_edge, third = np.mod(r - 2 * s, 6), np.mod(r + 2 * s, 6)
            sol = solve_seed_features(dist[:, r], dist[:, y_edge], 0.0, cube, bracket, tolerance)
            psi_hat, theta = sol.psi, sol.theta_raw
            err = np.abs(corrected_X(psi_hat + np.deg2rad(120.0), theta, cube) - dist[:, third])
            err = np.where(sol.ok, err, np.inf)
            # Edge r is the lower side (a = 270 deg) of this labelling, psi_x = s psi_hat, so
            # phi - gamma = 90 deg - psi_x. Its downward-pointing line (normal azimuth in
            # [180, 360) deg) is the seed's "lower edge"; its azimuth fixes phi.
            psi_x = s * psi_hat
            beta = psi_x + np.pi
            lower = np.mod(angles[:, r], np.pi) + np.pi
            phi0 = lower - np.arctan2(np.sin(beta) * np.cos(theta), np.cos(beta))
            cands = [(phi0 + flip, phi0 + flip - (0.5 * np.pi - psi_x)) for flip in (0.0, np.pi)]
            choose = np.zeros(N, dtype=bool)  # the seed's branch
            if centroid is not None:
                c = np.atleast_2d(np.asarray(centroid, float))
                miss = [
                    np.linalg.norm(
                        returned_polygon_batch(rotation_matrix(p, theta, g), cube.l, cube.n)
                        .centroid - c, axis=-1)
                    for p, g in cands
                ]
                choose = miss[1] < miss[0]
            phi_sel = np.where(choose, cands[1][0], cands[0][0])
            gam_sel = np.where(choose, cands[1][1], cands[0][1])
            better = err < best_err
            best_err = np.where(better, err, best_err)
            pc, tc, gc = angles_from_rotation(rotation_matrix(phi_sel, theta, gam_sel))
            for key, val in (("phi", pc), ("theta", tc), ("gamma", gc), ("psi", psi_x),
                             ("theta_raw", theta)):
                out[key] = np.where(better, val, out[key])
    ok = np.isfinite(best_err)
    return SeedSolution(out["phi"], out["theta"], out["gamma"], out["psi"], out["theta_raw"], ok,
                        iterations)
