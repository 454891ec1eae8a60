"""Orientation from three edge-line slopes, from any source: every root in the domain.

``solve_slopes([m1, m2, m3])`` returns every orientation whose edge lines have these slopes
(``m = dy/dx`` in the image axes, :mod:`solver.edge_lines.model`), best first, each with the
seed's ``(P, Y, R)`` and the project's canonical ``(phi, theta, gamma)``. ``m1, m2, m3`` are
the edges at the seed's roll offsets 0, 120, 240 deg (the project's ``e_0, e_1, e_2``); a
cyclic relabelling is the 120-degree symmetry (``R + 120 deg``).

Two systems:

* refraction-corrected (default): the lines of a solid corner of index ``n`` (the edges seen
  through the entrance face, or the seed's lines CC', DD', EE' of the returned polygon);
  domain: the corner of index ``n`` returns light.
* ``refraction_free=True``: the seed's system (1) exactly as printed (a hollow corner, or
  refraction ignored); domain: the hollow corner returns light.

Slopes alone never distinguish ``R`` from its half-turn about the optical axis
(``(phi + 180, theta, gamma + 180)``), so both are returned; with refraction, tilts far from
the truth can fit too. The apex's image (the polygon's centroid) tells them apart
(:mod:`solver.edge_lines.polygon`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.conventions import angles_from_rotation
from solver.cube_corner import DEFAULT_N
from solver.edge_lines.angles import pyr_from_rotation
from solver.edge_lines.closed_form import (
    DUPLICATE_TOL,
    POLISH_ITERATIONS,
    ROOT_TOL,
    Roots,
    gauss_newton,
    geodesic,
    in_domain,
    orthographic_roots,
    perturb,
    rms_residual,
    select_roots,
)
from solver.edge_lines.model import line_angle_from_slope, model_line_angles, wrap_line_angle
from solver.edge_lines.search import refracted_candidates
from solver.errors import SolverError


@dataclass(frozen=True)
class EdgeLineSolution:
    """One orientation whose edge lines have the given slopes (angles in radians).

    Attributes
    ----------
    rotation : ndarray, shape (3, 3)
        The project's body-to-world rotation.
    P, Y, R : float
        The seed's pitch, yaw and roll (``P``, ``R`` in (-pi, pi], ``Y`` in [-pi/2, pi/2]).
    phi, theta, gamma : float
        The project's canonical angles (``gamma`` in [-pi/3, pi/3)).
    residual : float
        RMS difference of the model's and the given line angles, radians.
    """

    rotation: NDArray[np.float64]
    P: float
    Y: float
    R: float
    phi: float
    theta: float
    gamma: float
    residual: float

    def record(self) -> dict:
        """The JSON object of the CLI: degrees, and the residual in radians."""
        return {"P_deg": math.degrees(self.P), "Y_deg": math.degrees(self.Y),
                "R_deg": math.degrees(self.R), "phi_deg": math.degrees(self.phi),
                "theta_deg": math.degrees(self.theta), "gamma_deg": math.degrees(self.gamma),
                "residual": self.residual}


def check_index(n: float) -> float:
    """``n`` as a float, or a SolverError unless it is a finite index >= 1."""
    n = float(n)
    if not (math.isfinite(n) and n >= 1.0):
        raise SolverError(f"n must be a finite refractive index >= 1, got {n}")
    return n


def roots_batch(alpha: ArrayLike, n: float = DEFAULT_N,
                refraction_free: bool = False) -> list[Roots]:
    """Every root in the domain of each row of line angles (vectorised over rows).

    Parameters
    ----------
    alpha : array_like, shape (N, 3)
        Line angles (radians, modulo 180 deg) of edges 0, 1, 2.
    n : float
        Refractive index of the corrected system (ignored with ``refraction_free``).
    refraction_free : bool
        Solve the seed's system (1) as printed: the closed form, then Newton.

    Returns
    -------
    list of Roots
        One per row.
    """
    alpha = np.atleast_2d(np.asarray(alpha, float))
    if refraction_free:
        R, _ = orthographic_roots(alpha)
        R = gauss_newton(R, alpha[:, None], None, POLISH_ITERATIONS // 2)
        res = rms_residual(R, alpha[:, None], None)
        return [select_roots(R[i], res[i], 1.0) for i in range(alpha.shape[0])]
    n = check_index(n)
    Rs, rs = refracted_candidates(alpha, n)
    return [select_roots(R, r, n) for R, r in zip(Rs, rs, strict=True)]


#: A least-squares minimum of measured lines' residual (weighted by their covariance) stands
#: beside the exact roots when its chi-square is below this: the 99.9 % point of chi-square
#: with one degree of freedom. Near a fold of the lines-to-pose map two roots merge, and
#: noise on the lines can take them past it: the pair becomes complex and what is left is a
#: minimum whose residual is the lines' distance past the fold, one dimension (noise-free
#: lines at a root have chi-square 0).
NEAR_ROOT_CHI2 = 10.83
#: Candidates closer than this (radians, geodesic) polish to the same minimum: one is kept.
NEAR_ROOT_MERGE = 1e-2


def _whitener(cov: NDArray) -> NDArray[np.float64]:
    """``W`` with ``W^T W = cov^-1`` (eigenvalues floored at 1e-300 rad^2)."""
    e, V = np.linalg.eigh(0.5 * (cov + cov.T))
    return (V / np.sqrt(np.maximum(e, 1e-300))).T


def noisy_roots(alpha: ArrayLike, cov: ArrayLike, n: float = DEFAULT_N) -> Roots:
    """The roots of measured line angles and the least-squares minima their noise allows.

    The exact roots (:func:`roots_batch`) and every candidate of the search that is not one,
    polished by Levenberg-Marquardt on the whitened residual ``W (model - alpha)``
    (``W^T W = cov^-1``), kept where its chi-square is below :data:`NEAR_ROOT_CHI2`: the
    pose of lines that noise took just past a fold (two roots merged and left the reals). At
    bench_edge_lines_rendered's pose 19 (204.8, 31.9, -19.1) deg the construction's lines
    of the noisy render had no root within 22 deg of the truth; the minimum there is 736
    arcsec off at chi-square 0.07, against the construction's first-order bound of 2171.

    Parameters
    ----------
    alpha : array_like, shape (3,)
        Line angles of edges 0, 1, 2 (radians, modulo pi).
    cov : array_like, shape (3, 3)
        Their covariance (radians^2), in the order of ``alpha``.
    n : float
        Refractive index.

    Returns
    -------
    Roots
        Roots first (residual 0), then the minima by RMS residual; ``exact`` as the roots'.
    """
    from scipy.optimize import least_squares

    a = np.asarray(alpha, float).ravel()
    n = check_index(n)
    W = _whitener(np.asarray(cov, float))
    Rs, rs = refracted_candidates(a[None], n)
    R, r = Rs[0], rs[0]
    exact = select_roots(R, r, n)
    far = in_domain(R, n) & np.isfinite(r) & (r >= ROOT_TOL)
    starts: list[NDArray] = []
    for i in np.flatnonzero(far)[np.argsort(r[far], kind="stable")]:
        if all(geodesic(R[i], S) > NEAR_ROOT_MERGE for S in starts):
            starts.append(R[i])
    out_R = list(exact.R) if exact.exact else []
    out_r = list(exact.residual) if exact.exact else []
    for R0 in starts:
        def whitened(w: NDArray, R0: NDArray = R0) -> NDArray:
            return W @ wrap_line_angle(model_line_angles(perturb(R0, w), n) - a)

        fit = least_squares(whitened, np.zeros(3), method="lm", xtol=1e-15, ftol=1e-15,
                            gtol=1e-15, max_nfev=400)
        Rm = perturb(R0, fit.x)
        if (2.0 * fit.cost <= NEAR_ROOT_CHI2 and bool(in_domain(Rm, n))
                and all(geodesic(Rm, S) > DUPLICATE_TOL for S in out_R)):
            out_R.append(Rm)
            out_r.append(float(rms_residual(Rm, a, n)))
    if not out_R:
        return exact
    return Roots(np.array(out_R), np.array(out_r), exact.exact)


def solutions_of(roots: Roots) -> list[EdgeLineSolution]:
    """The solutions of one row, best first: roots before non-roots, then smaller residual;
    among roots (equally exact) the smaller tilt first."""
    P, Y, Rr = pyr_from_rotation(roots.R)
    phi, theta, gamma = angles_from_rotation(roots.R)
    sols = [EdgeLineSolution(roots.R[i], float(P[i]), float(Y[i]), float(Rr[i]),
                             float(phi[i]), float(theta[i]), float(gamma[i]),
                             float(roots.residual[i])) for i in range(len(roots.R))]
    return sorted(sols, key=lambda s: (s.residual >= ROOT_TOL,
                                       0.0 if s.residual < ROOT_TOL else s.residual,
                                       round(s.theta, 9), round(s.phi, 9)))


def solve_line_angles(alpha: ArrayLike, n: float = DEFAULT_N,
                      refraction_free: bool = False) -> list[EdgeLineSolution]:
    """Every orientation in the domain whose three edge lines have angles ``alpha`` (radians).

    Raises
    ------
    SolverError
        Unless ``alpha`` holds three finite angles.
    """
    a = np.asarray(alpha, float).ravel()
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise SolverError(f"need three finite line angles, got {a.tolist()}")
    return solutions_of(roots_batch(a[None], n, refraction_free)[0])


def solve_slopes(slopes: ArrayLike, n: float = DEFAULT_N,
                 refraction_free: bool = False) -> list[EdgeLineSolution]:
    """Every orientation in the domain whose edge lines have slopes ``m1, m2, m3`` (dy/dx).

    Parameters
    ----------
    slopes : array_like, shape (3,)
        Slopes of the lines of edges 0, 1, 2 (the seed's m1, m2, m3).
    n : float
        Refractive index of the solid corner (ignored with ``refraction_free``).
    refraction_free : bool
        The seed's system (1) as printed.

    Raises
    ------
    SolverError
        Unless three finite slopes are given and ``n`` is a finite index >= 1.
    """
    m = np.asarray(slopes, float).ravel()
    if m.size != 3:
        raise SolverError(f"need exactly three slopes (m1 m2 m3), got {m.size}")
    if not np.all(np.isfinite(m)):
        raise SolverError(f"slopes must be finite, got {m.tolist()}")
    if not refraction_free:
        check_index(n)
    return solve_line_angles(line_angle_from_slope(m), n, refraction_free)
