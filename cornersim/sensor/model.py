"""EMVA 1288 linear camera model: the pure numpy noise chain (:func:`sense`).

Parameters are in :mod:`cornersim.sensor.params`, the fixed-pattern maps in
:mod:`cornersim.sensor.fixed_pattern`, the optics PSF in :mod:`cornersim.sensor.psf`.

The chain for one pixel, in order (symbols of the EMVA 1288 standard, release 4.0):

1. irradiance ``E`` (relative: 1.0 is the lossless return of the whole beam) is blurred by the
   optics PSF (:mod:`cornersim.sensor.psf`);
2. mean photons on the pixel ``mu_p = E * photons_per_pixel_at_unit_irradiance``; the fill
   factor scales them to the photons collected, ``mu_p * fill_factor``;
3. photon count ``n_p ~ Poisson(mu_p * fill_factor * g_ij)`` (shot noise);
4. photo-electrons ``n_e ~ Binomial(n_p, eta)``: binomial thinning by the quantum efficiency;
   the fixed PRNU gain map ``g_ij`` (mean 1) multiplies the mean photons of step 3, which
   gives the same distribution as thinning by ``eta * g_ij``;
5. dark-current electrons ``n_d ~ Poisson(dark_current * t_exp)``;
6. the well clips the charge: ``q = min(n_e + n_d, saturation_capacity)``;
7. readout adds the fixed DSNU offset map (electrons) and Gaussian read noise ``sigma_d``;
8. the ADC: ``y = round(K * (q + DSNU_ij + noise) + black_offset)``, clipped to
   ``[0, 2**bits - 1]`` DN (rounding adds 1/12 DN^2 of quantisation noise, no dither).

With ``noise_free`` every random term and the rounding are dropped: the output is the float32
mean of the same chain (expected electrons, clipped, times K plus the offset).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from cornersim.errors import CornersimError
from cornersim.sensor.fixed_pattern import FixedPattern, fixed_pattern
from cornersim.sensor.params import MAX_MEAN_PHOTONS, SensorParams
from cornersim.sensor.psf import apply_psf, apply_psf_rows

#: Row bands a frame is split into for the temporal noise (fixed, so output does not depend on
#: the number of CPU cores; each band has its own child generator).
_BANDS = 8

#: Below this mean, dark-current electrons are drawn event by event (exact, and much faster).
_SPARSE_DARK_MEAN = 1.0


def check_irradiance(irradiance: Any) -> np.ndarray:
    """Return ``irradiance`` as a 2-D float array after checking it.

    Raises
    ------
    CornersimError
        If it is not a non-empty 2-D real array of finite, non-negative values.
    """
    try:
        arr = np.asarray(irradiance)
    except (TypeError, ValueError) as exc:
        raise CornersimError(f"irradiance is not an array: {exc}") from None
    if arr.ndim != 2 or arr.size == 0:
        raise CornersimError(f"irradiance must be a non-empty 2-D image, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise CornersimError(f"irradiance must be real numbers, got dtype {arr.dtype}")
    if arr.dtype.kind != "f":
        arr = arr.astype(np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        v, u = np.argwhere(~finite)[0]
        raise CornersimError(f"irradiance has {int((~finite).sum())} non-finite values "
                             f"(NaN or inf), first at pixel (u={u}, v={v})")
    if arr.min() < 0:
        v, u = np.argwhere(arr < 0)[0]
        raise CornersimError(f"irradiance has {int((arr < 0).sum())} negative values, "
                             f"first at pixel (u={u}, v={v}): {float(arr[v, u]):g}")
    return arr


def _band_slices(rows: int) -> list[slice]:
    """Split ``rows`` into at most :data:`_BANDS` contiguous bands."""
    n = min(_BANDS, rows)
    edges = [rows * i // n for i in range(n + 1)]
    return [slice(edges[i], edges[i + 1]) for i in range(n)]


def _dark_electrons(rng: np.random.Generator, mean: float, shape: tuple[int, ...]) -> np.ndarray:
    """Poisson(mean) dark-current electrons per pixel, int64.

    For small means the events are drawn one by one: the total is Poisson(mean * N) and each
    event lands on a uniformly chosen pixel, which gives exactly independent Poisson(mean)
    counts per pixel (Poissonisation of the multinomial) at a cost proportional to the events.
    """
    size = math.prod(shape)
    if mean <= 0:
        return np.zeros(shape, np.int64)
    if mean < _SPARSE_DARK_MEAN:
        events = rng.integers(0, size, size=rng.poisson(mean * size))
        return np.bincount(events, minlength=size).reshape(shape)
    return rng.poisson(mean, size=shape)


def _sense_band(mu: np.ndarray, dark: np.ndarray | None, p: SensorParams,
                rng: np.random.Generator, out: np.ndarray) -> None:
    """Temporal noise, well, readout and ADC for one band; writes ``out`` in place.

    ``mu`` is the mean photon count per pixel, PRNU gain already applied.
    """
    lit = np.count_nonzero(mu)
    if lit > 0.05 * mu.size:  # gathering pays only when most pixels are dark
        electrons = rng.binomial(rng.poisson(mu), p.quantum_efficiency)
    else:
        electrons = np.zeros(mu.shape, np.int64)
        if lit:
            where = np.nonzero(mu)
            electrons[where] = rng.binomial(rng.poisson(mu[where]), p.quantum_efficiency)
    charge = electrons
    dark_mean = p.dark_current_e_per_s * p.exposure_time_s
    if dark_mean > 0:
        charge += _dark_electrons(rng, dark_mean, mu.shape)
    np.minimum(charge, math.floor(p.saturation_capacity_e), out=charge)
    signal = charge.astype(np.float32)
    if dark is not None:
        signal += dark
    if p.dark_noise_e > 0:
        noise = rng.standard_normal(mu.shape, dtype=np.float32)
        noise *= np.float32(p.dark_noise_e)
        signal += noise
    signal *= np.float32(p.system_gain_dn_per_e)
    signal += np.float32(p.black_offset_dn)
    np.rint(signal, out=signal)
    np.clip(signal, 0, p.max_dn, out=signal)
    out[...] = signal


def _mean_response(mu: np.ndarray, fp: FixedPattern, p: SensorParams) -> np.ndarray:
    """Noise-free output: the expected value of each stage, float32 DN, no rounding.

    ``mu`` is the mean photon count per pixel, PRNU gain already applied.
    """
    charge = mu * p.quantum_efficiency + p.dark_current_e_per_s * p.exposure_time_s
    charge = np.minimum(charge, p.saturation_capacity_e)
    if fp.dark_e is not None:
        charge = charge + fp.dark_e
    y = p.system_gain_dn_per_e * charge + p.black_offset_dn
    return np.clip(y, 0, p.max_dn).astype(np.float32)


def sense(irradiance: np.ndarray, params: SensorParams, rng: np.random.Generator,
          pattern: FixedPattern | None = None) -> np.ndarray:
    """Turn an irradiance image into the digital image of the sensor ``params``.

    Parameters
    ----------
    irradiance : numpy.ndarray
        2-D relative irradiance (1.0 = lossless return of the whole beam), finite, >= 0.
    params : SensorParams
        The camera.
    rng : numpy.random.Generator
        Source of the temporal noise of this frame (not used when ``params.noise_free``).
        Eight child seeds are drawn from it, one per row band, so the result depends only on
        its state, not on threads or cores.
    pattern : FixedPattern, optional
        The sensor's fixed-pattern maps; computed with :func:`fixed_pattern` when omitted.

    Returns
    -------
    numpy.ndarray
        Digital numbers, shape of ``irradiance``: uint8 for ``bits <= 8``, else uint16;
        float32 (DN, unrounded) when ``params.noise_free``.

    Raises
    ------
    CornersimError
        For non-finite or negative irradiance, or one so large that the photon count overflows.
    """
    arr = check_irradiance(irradiance)
    if pattern is None:
        pattern = fixed_pattern(params, arr.shape)
    scale = params.photons_at_unit_irradiance * params.fill_factor
    # a unit-sum non-negative PSF cannot raise the maximum, so check before blurring
    gain_max = 1.0 if pattern.gain is None else float(pattern.gain.max())
    peak = float(arr.max()) * scale * gain_max
    if peak > MAX_MEAN_PHOTONS:
        raise CornersimError(f"irradiance too high: {peak:.3g} mean photons in a pixel "
                             f"(at most {MAX_MEAN_PHOTONS:g})")
    if params.psf == "airy":  # FFT over the whole frame, then bands see a PSF-free image
        arr = apply_psf(arr, params)

    def photons(sl: slice) -> np.ndarray:
        """Mean collected photons of the rows ``sl``: PSF, scale and PRNU gain."""
        blurred = apply_psf_rows(arr, params, sl) if params.psf == "gaussian" else arr[sl]
        mu = blurred.astype(np.float64)
        mu *= scale
        np.maximum(mu, 0.0, out=mu)  # FFT round-off can leave -1e-17 beside dark pixels
        if pattern.gain is not None:
            # PRNU as a per-pixel photo-response gain on the collected photons. Thinning
            # Poisson(mu g) by eta is the same distribution as thinning Poisson(mu) by eta g
            # (both Poisson(mu eta g)), and keeps the binomial's probability a scalar.
            mu *= pattern.gain[sl]
        return mu

    if params.noise_free:
        return _mean_response(photons(slice(None)), pattern, params)

    out = np.empty(arr.shape, params.output_dtype)
    seeds = np.random.SeedSequence(rng.integers(0, 2**63, size=4, dtype=np.int64).tolist())
    bands = _band_slices(arr.shape[0])
    rngs = [np.random.Generator(np.random.PCG64(s)) for s in seeds.spawn(len(bands))]

    def run(i: int) -> None:
        sl = bands[i]
        dark = None if pattern.dark_e is None else pattern.dark_e[sl]
        _sense_band(photons(sl), dark, params, rngs[i], out[sl])

    workers = min(len(bands), os.cpu_count() or 1)
    if workers > 1 and arr.size >= 65_536:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, range(len(bands))))
    else:
        for i in range(len(bands)):
            run(i)
    return out


def make_rng(seed: int) -> np.random.Generator:
    """The temporal-noise generator of frame seed ``seed`` (a non-negative integer)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise CornersimError(f"seed must be a non-negative integer, got {seed!r}")
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed))))
