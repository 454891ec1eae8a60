"""Results of an inversion: status codes, their messages and :class:`InversionResult`."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
from numpy.typing import NDArray

#: Status codes of an inversion (index into :data:`STATUS_TEXT`).
OK = 0
THETA_ZERO = 1  # a valid result whose tilt is consistent with 0: phi is undefined
AMBIGUOUS_TILT = 2  # free apex position: the mirror pose fits as well (result still valid)
BAD_INPUT = 3
NO_APERTURE = 4
MISFIT = 5
NO_CONVERGENCE = 6
EXCESS_RESIDUAL = 7  # a valid result whose line residuals exceed their noise (sigma scaled)

STATUS_TEXT = {
    OK: "ok",
    THETA_ZERO: "tilt consistent with zero: phi is undefined (reported as fitted)",
    AMBIGUOUS_TILT: "apex position free: the mirror pose (phi + 180, theta, gamma + 60 deg) "
    "fits equally and its apex offset is not excluded; the one with the smaller apex offset "
    "is reported",
    BAD_INPUT: "need 4 or 6 finite edge lines in opposite pairs",
    NO_APERTURE: "no orientation of this cube corner returns light with these edges",
    MISFIT: "the edges do not fit the cube-corner model (residual too large: wrong pixel "
    "size, l, n or image centre, or not a cube-corner image)",
    NO_CONVERGENCE: "the least-squares fit did not converge",
    EXCESS_RESIDUAL: "the edge lines do not fit within their noise (chi-square test, p < 1e-6): "
    "the corner departs from the ideal model (dihedral-angle errors, blur or optics not "
    "modelled, l or n slightly off); sigma is scaled by sqrt(chi2/dof)",
}

#: Statuses whose orientation is valid.
GOOD_STATUSES = (OK, THETA_ZERO, AMBIGUOUS_TILT, EXCESS_RESIDUAL)

#: Misfit test: chi^2 per degree of freedom above this AND rms residual above 1/20 of the
#: pixel size (``scale_mm``).
MISFIT_CHI2 = 50.0
#: Fraction of ``scale_mm`` the RMS offset residual must exceed for a misfit.
MISFIT_MIN_MM_FRACTION = 0.05
#: False-alarm probability of the chi-square test of the line residuals against their
#: covariances (:data:`EXCESS_RESIDUAL`): chi^2 above its (1 - this) quantile at ``dof``.
RESIDUAL_ALPHA = 1e-6
#: ... and RMS offset residual above this fraction of ``scale_mm`` (the pixel): a noise-free
#: image's line covariances are only the measurement's numerical floor (1e-6 of the
#: contrast), which no model error of 1e-3 pixel would pass.
RESIDUAL_FLOOR_FRACTION = 1e-3


@dataclass
class InversionResult:
    """Orientation estimates of a batch (radians, mm).

    Attributes
    ----------
    phi, theta, gamma : ndarray, shape (N,)
        Canonical angles (gamma in [-60, 60) deg); NaN where the status is not good.
    R : ndarray, shape (N, 3, 3)
    normal : ndarray, shape (N, 3)
        Entrance normal ``R @ z``.
    cov : ndarray, shape (N, 3, 3)
        Covariance of ``(phi, theta, gamma)`` propagated from the lines' covariances.
    t_xy : ndarray, shape (N, 2)
        Apex position (given or fitted), mm.
    t_cov : ndarray, shape (N, 2, 2)
        Covariance of the fitted apex position, mm^2 (zero where it was given).
    residual_mm : ndarray, shape (N,)
        RMS over the used lines of the offset residual (mm, perpendicular to the line).
    chi2 : ndarray, shape (N,)
        Weighted sum of squared residuals; ``dof`` its degrees of freedom (2 per used line
        minus the fitted parameters).
    p_value : ndarray, shape (N,)
        Probability of a chi^2 at least this large from the lines' noise alone (the test of
        :data:`EXCESS_RESIDUAL`).
    edges_used : ndarray of int, shape (N,)
    line_index : ndarray of int, shape (N, m)
        Model line ``j`` matched to each measured line (-1 where unused).
    iterations : ndarray of int, shape (N,)
    status : ndarray of int, shape (N,)
        One of the module's status codes; :meth:`message` gives the text.
    """

    phi: NDArray[np.float64]
    theta: NDArray[np.float64]
    gamma: NDArray[np.float64]
    R: NDArray[np.float64]
    normal: NDArray[np.float64]
    cov: NDArray[np.float64]
    t_xy: NDArray[np.float64]
    t_cov: NDArray[np.float64]
    residual_mm: NDArray[np.float64]
    chi2: NDArray[np.float64]
    dof: NDArray[np.int_]
    p_value: NDArray[np.float64]
    edges_used: NDArray[np.int_]
    line_index: NDArray[np.int_]
    iterations: NDArray[np.int_]
    status: NDArray[np.int_]
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Where the orientation is valid."""
        return np.isin(self.status, GOOD_STATUSES)

    @property
    def sigma(self) -> NDArray[np.float64]:
        """Standard deviations of ``(phi, theta, gamma)``, radians, shape (N, 3)."""
        return np.sqrt(np.maximum(np.diagonal(self.cov, axis1=-2, axis2=-1), 0.0))

    def message(self, i: int) -> str:
        """Human-readable status of entry ``i``."""
        return STATUS_TEXT[int(self.status[i])]

    @classmethod
    def empty(cls, n: int, m: int) -> InversionResult:
        """Uninitialised arrays for ``n`` rows of ``m`` measured lines (filled block-wise)."""
        return cls(
            phi=np.empty(n), theta=np.empty(n), gamma=np.empty(n), R=np.empty((n, 3, 3)),
            normal=np.empty((n, 3)), cov=np.empty((n, 3, 3)), t_xy=np.empty((n, 2)),
            t_cov=np.empty((n, 2, 2)),
            residual_mm=np.empty(n), chi2=np.empty(n), dof=np.empty(n, int), p_value=np.empty(n),
            edges_used=np.empty(n, int), line_index=np.empty((n, m), int),
            iterations=np.empty(n, int), status=np.empty(n, int))


#: The per-row array fields of :class:`InversionResult` (all but ``extra``).
RESULT_FIELDS = tuple(f.name for f in fields(InversionResult) if f.name != "extra")


def concatenate(parts: list[InversionResult]) -> InversionResult:
    """Rows of several results, in order."""
    return InversionResult(**{f: np.concatenate([getattr(r, f) for r in parts])
                              for f in RESULT_FIELDS})
