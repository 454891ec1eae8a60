"""Scoring of orientation estimates against the truth (docs/conventions.md).

One estimate: the geodesic error modulo the 120-degree roll, the normal error and the
per-angle errors (phi only where the true tilt is at least 1 degree, gamma modulo 120 degrees),
from the pure functions of :mod:`solver.metrics`. Many estimates: RMS, 95th percentile and
maximum, in arcseconds. Used by ``cornersim validate`` and the pixel-size study.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from solver.conventions import ARCSEC_PER_RAD, angles_from_rotation, rotation_matrix
from solver.metrics import angle_errors, geodesic_error, normal_error

#: The scored errors, in report order.
METRICS = ("geodesic", "normal", "theta", "phi", "gamma")


def pose_errors(R_true: ArrayLike, R_est: ArrayLike,
                est_angles: tuple[float, float, float]) -> dict[str, float]:
    """Errors of one estimate against the truth, radians.

    Parameters
    ----------
    R_true, R_est : array_like, shape (3, 3)
        True and estimated rotations.
    est_angles : tuple of float
        The estimate's ``(phi, theta, gamma)``, radians (as the solver reports them).

    Returns
    -------
    dict
        ``geodesic``, ``normal``, ``theta``, ``phi`` (NaN where the true tilt is below
        1 degree) and ``gamma`` (modulo 120 degrees); signed where an angle, else >= 0.
    """
    R_true = np.asarray(R_true, float)
    R_est = np.asarray(R_est, float)
    errs = angle_errors(angles_from_rotation(R_true), est_angles)
    return {"geodesic": float(geodesic_error(R_true, R_est)),
            "normal": float(normal_error(R_true, R_est)),
            **{k: float(errs[k]) for k in ("theta", "phi", "gamma")}}


def record_errors(R_true: ArrayLike, record: Mapping[str, Any]) -> dict[str, float]:
    """:func:`pose_errors` of one ``ok`` solve record (``rotation``, ``*_deg``), radians.

    A record without a rotation (a round cut without dark lines: its roll is not observable,
    ``rotation`` and ``gamma_deg`` null) is scored on what it measures: ``phi``, ``theta``
    and the normal, which depends on them alone (``R z``, docs/conventions.md); ``geodesic``
    and ``gamma`` are NaN (not scored).
    """
    if record.get("rotation") is None:
        phi, theta = (float(v) for v in np.deg2rad([record["phi_deg"], record["theta_deg"]]))
        gamma = float(angles_from_rotation(R_true)[2])  # any roll: the normal has none
        errs = pose_errors(R_true, rotation_matrix(phi, theta, gamma), (phi, theta, gamma))
        return {**errs, "geodesic": float("nan"), "gamma": float("nan")}
    est = tuple(np.deg2rad([record["phi_deg"], record["theta_deg"], record["gamma_deg"]]))
    return pose_errors(R_true, record["rotation"], est)


def rms_arcsec(rows: Iterable[Mapping[str, float]],
               metrics: tuple[str, ...] = METRICS) -> dict[str, float | None]:
    """RMS of each metric over rows of errors in radians, in arcsec (None: no finite value).

    NaN entries (phi below 1 degree) are left out.
    """
    rows = list(rows)
    out: dict[str, float | None] = {}
    for m in metrics:
        v = np.array([r[m] for r in rows], float)
        v = v[np.isfinite(v)]
        out[m] = float(np.sqrt(np.mean(v**2)) * ARCSEC_PER_RAD) if v.size else None
    return out


def error_stats(values: ArrayLike) -> dict[str, float | int] | None:
    """RMS, 95th percentile and maximum of ``|values|`` (same unit), with the count.

    Returns
    -------
    dict or None
        ``rms``, ``p95``, ``max``, ``count``; None for no values.
    """
    vals = np.abs(np.asarray(values, float))
    if not vals.size:
        return None
    return {"rms": float(np.sqrt(np.mean(vals**2))), "p95": float(np.percentile(vals, 95)),
            "max": float(vals.max()), "count": int(vals.size)}
