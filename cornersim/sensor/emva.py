"""EMVA 1288 (release 4.0, linear camera) estimates from frames.

All inputs are DN frames (any numeric dtype); all photon counts are mean photons per pixel
area. The estimators follow the standard's equations:

* temporal statistics from a pair of frames A, B at one exposure (removes the fixed pattern):
  ``mu_y = (<y_A> + <y_B>) / 2``, ``sigma_y^2 = <((y_A - <y_A>) - (y_B - <y_B>))^2> / 2``;
* system gain K: slope of ``sigma_y^2 - sigma_y.dark^2`` against ``mu_y - mu_y.dark``, a line
  through the origin fitted from 0 to 70 % of saturation;
* responsivity R = K eta: slope of ``mu_y - mu_y.dark`` against ``mu_p`` over the same range;
* saturation: the point of maximum temporal variance, ``mu_e.sat = eta mu_p.sat``; and the
  full well from the plateau of the mean signal, ``(max mu_y - mu_y.dark) / K``;
* temporal dark noise ``sigma_d = sqrt(sigma_y.dark^2 - 1/12) / K`` (1/12 DN^2: quantisation);
* dark current: slope of ``mu_y.dark`` (and of ``sigma_y.dark^2``) against exposure time;
* DSNU and PRNU from stacks of L frames: the spatial variance of the mean frame less the
  temporal part ``sigma_y.stack^2 / L``; ``DSNU = s_y.dark / K`` (e-),
  ``PRNU = sqrt(s_y^2 - s_y.dark^2) / (mu_y - mu_y.dark)`` (%).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cornersim.errors import CornersimError

#: Variance of uniform quantisation noise (DN^2).
QUANTISATION_VAR_DN2 = 1.0 / 12.0

Pair = tuple[np.ndarray, np.ndarray]


def temporal_mean_var(frame_a: np.ndarray, frame_b: np.ndarray) -> tuple[float, float]:
    """Mean (DN) and temporal variance (DN^2) from two frames taken at the same exposure."""
    a = np.asarray(frame_a, dtype=np.float64)
    b = np.asarray(frame_b, dtype=np.float64)
    if a.shape != b.shape:
        raise CornersimError(f"frame pair shapes differ: {a.shape} and {b.shape}")
    ma, mb = a.mean(), b.mean()
    var = 0.5 * float(np.mean(((a - ma) - (b - mb)) ** 2))
    return 0.5 * float(ma + mb), var


def _fit_through_origin(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.dot(x, y) / np.dot(x, x))


def _fit_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Least-squares slope and intercept."""
    slope, intercept = np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)
    return float(slope), float(intercept)


@dataclass(frozen=True)
class PhotonTransfer:
    """Result of :func:`photon_transfer`.

    Attributes
    ----------
    system_gain_dn_per_e : float
        K (DN/e-).
    responsivity_dn_per_photon : float
        R = K eta (DN/photon).
    quantum_efficiency : float
        eta = R / K.
    dark_noise_e : float
        sigma_d (e-), from the mean dark temporal variance of the series.
    saturation_capacity_e : float
        mu_e.sat = eta mu_p.sat (e-), mu_p.sat at the maximum of the temporal variance (the
        EMVA definition; it lies a few shot-noise sigmas below the physical full well).
    full_well_e : float
        ``(max mu_y - mu_y.dark) / K`` (e-): the charge at which the signal plateaus, the
        physical full well when the series reaches beyond saturation.
    saturation_index : int
        Index of the level of maximum temporal variance.
    fit : numpy.ndarray
        Boolean mask of the levels used in the K and R fits.
    mu_y, var_y, mu_y_dark, var_y_dark : numpy.ndarray
        Per-level temporal statistics (DN, DN^2).
    """

    system_gain_dn_per_e: float
    responsivity_dn_per_photon: float
    quantum_efficiency: float
    dark_noise_e: float
    saturation_capacity_e: float
    full_well_e: float
    saturation_index: int
    fit: np.ndarray
    mu_y: np.ndarray
    var_y: np.ndarray
    mu_y_dark: np.ndarray
    var_y_dark: np.ndarray


def photon_transfer(mu_p: Sequence[float], bright: Sequence[Pair], dark: Sequence[Pair],
                    fit_fraction: float = 0.7) -> PhotonTransfer:
    """EMVA 1288 photon-transfer analysis of a series of flat-field frame pairs.

    Parameters
    ----------
    mu_p : sequence of float
        Mean photons per pixel at each level (increasing).
    bright : sequence of (ndarray, ndarray)
        One pair of flat-field frames per level.
    dark : sequence of (ndarray, ndarray)
        One dark pair per level (same exposure time), or a single pair for all.
    fit_fraction : float
        Upper end of the fit range as a fraction of the saturation signal (EMVA: 0.7).
    """
    mu_p = np.asarray(mu_p, dtype=np.float64)
    if len(bright) != mu_p.size or mu_p.size < 3:
        raise CornersimError("photon transfer needs >= 3 levels and one bright pair per level")
    if len(dark) not in (1, mu_p.size):
        raise CornersimError("photon transfer needs one dark pair, or one per level")
    stats = np.array([temporal_mean_var(a, b) for a, b in bright])
    dstats = np.array([temporal_mean_var(a, b) for a, b in dark])
    if len(dark) == 1:
        dstats = np.repeat(dstats, mu_p.size, axis=0)
    mu_y, var_y = stats[:, 0], stats[:, 1]
    mu_d, var_d = dstats[:, 0], dstats[:, 1]
    sat = int(np.argmax(var_y))
    signal = mu_y - mu_d
    fit = (np.arange(mu_p.size) <= sat) & (signal <= fit_fraction * signal[sat]) & (mu_p > 0)
    if fit.sum() < 2:
        raise CornersimError("photon transfer: fewer than 2 levels below 70 % of saturation")
    gain = _fit_through_origin(signal[fit], (var_y - var_d)[fit])
    resp = _fit_through_origin(mu_p[fit], signal[fit])
    eta = resp / gain
    dark_var = float(np.mean(var_d)) - QUANTISATION_VAR_DN2
    return PhotonTransfer(
        system_gain_dn_per_e=gain,
        responsivity_dn_per_photon=resp,
        quantum_efficiency=eta,
        dark_noise_e=float(np.sqrt(max(dark_var, 0.0))) / gain,
        saturation_capacity_e=eta * float(mu_p[sat]),
        full_well_e=float(np.max(signal)) / gain,
        saturation_index=sat,
        fit=fit,
        mu_y=mu_y,
        var_y=var_y,
        mu_y_dark=mu_d,
        var_y_dark=var_d,
    )


@dataclass(frozen=True)
class DarkCurrent:
    """Result of :func:`dark_current`.

    Attributes
    ----------
    from_mean_e_per_s : float
        Dark current from the slope of the mean dark signal (e-/s).
    from_variance_e_per_s : float
        Dark current from the slope of the dark temporal variance (e-/s).
    dark_noise_e : float
        sigma_d (e-) extrapolated to zero exposure time.
    offset_dn : float
        Mean dark signal extrapolated to zero exposure time (DN).
    """

    from_mean_e_per_s: float
    from_variance_e_per_s: float
    dark_noise_e: float
    offset_dn: float


def dark_current(exposure_s: Sequence[float], dark: Sequence[Pair],
                 system_gain_dn_per_e: float) -> DarkCurrent:
    """Dark current and read noise from dark frame pairs at several exposure times."""
    t = np.asarray(exposure_s, dtype=np.float64)
    if len(dark) != t.size or t.size < 2:
        raise CornersimError("dark current needs >= 2 exposure times and one pair per time")
    stats = np.array([temporal_mean_var(a, b) for a, b in dark])
    k = float(system_gain_dn_per_e)
    slope_mu, offset = _fit_line(t, stats[:, 0])
    slope_var, var0 = _fit_line(t, stats[:, 1])
    return DarkCurrent(
        from_mean_e_per_s=slope_mu / k,
        from_variance_e_per_s=slope_var / k**2,
        dark_noise_e=float(np.sqrt(max(var0 - QUANTISATION_VAR_DN2, 0.0))) / k,
        offset_dn=offset,
    )


def _spatial_var(stack: np.ndarray) -> tuple[float, float]:
    """Mean (DN) and spatial variance (DN^2) of a stack's mean frame, less its temporal part."""
    s = np.asarray(stack, dtype=np.float64)
    if s.ndim != 3 or s.shape[0] < 2:
        raise CornersimError("a non-uniformity stack must be (L >= 2, rows, columns)")
    n_frames = s.shape[0]
    mean_frame = s.mean(axis=0)
    temporal = float(s.var(axis=0, ddof=1).mean())  # sigma_y.stack^2
    measured = float(mean_frame.var(ddof=1))  # s_y.measured^2
    return float(mean_frame.mean()), measured - temporal / n_frames


@dataclass(frozen=True)
class NonUniformity:
    """Result of :func:`nonuniformity`.

    Attributes
    ----------
    dsnu_e : float
        DSNU_1288 = s_y.dark / K (e-).
    prnu_percent : float
        PRNU_1288 = sqrt(s_y^2 - s_y.dark^2) / (mu_y - mu_y.dark) (%).
    """

    dsnu_e: float
    prnu_percent: float


def nonuniformity(dark_stack: np.ndarray, bright_stack: np.ndarray,
                  system_gain_dn_per_e: float) -> NonUniformity:
    """DSNU and PRNU from a dark and a bright (about 50 % saturation) stack of L frames."""
    mu_d, s2_d = _spatial_var(dark_stack)
    mu_b, s2_b = _spatial_var(bright_stack)
    if mu_b <= mu_d:
        raise CornersimError("PRNU needs a bright stack brighter than the dark stack")
    return NonUniformity(
        dsnu_e=float(np.sqrt(max(s2_d, 0.0))) / system_gain_dn_per_e,
        prnu_percent=100.0 * float(np.sqrt(max(s2_b - s2_d, 0.0))) / (mu_b - mu_d),
    )
