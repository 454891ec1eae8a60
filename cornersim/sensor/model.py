"""EMVA 1288 linear camera model: sensor parameters and the pure numpy sensing kernel.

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

import dataclasses
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from cornersim.errors import CornersimError

#: Planck constant (J s) and speed of light (m/s), exact SI values.
PLANCK_J_S = 6.626_070_15e-34
LIGHT_SPEED_M_S = 299_792_458.0

#: Largest mean photon count per pixel the Poisson sampler is asked for.
MAX_MEAN_PHOTONS = 1e15

#: Row bands a frame is split into for the temporal noise (fixed, so output does not depend on
#: the number of CPU cores; each band has its own child generator).
_BANDS = 8

#: Below this mean, dark-current electrons are drawn event by event (exact, and much faster).
_SPARSE_DARK_MEAN = 1.0

PSF_KINDS = ("none", "gaussian", "airy")


@dataclass(frozen=True)
class _Range:
    """Allowed values of one numeric parameter."""

    kind: type
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    optional: bool = False

    def describe(self) -> str:
        lo = "" if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo:g}"
        hi = "" if self.hi is None else f"{'<' if self.hi_open else '<='} {self.hi:g}"
        return " and ".join(s for s in (lo, hi) if s) or "any value"


#: Validation table: parameter name -> allowed range. Keep in step with :class:`SensorParams`.
RANGES: dict[str, _Range] = {
    "photons_per_pixel": _Range(float, 0.0, MAX_MEAN_PHOTONS, optional=True),
    "beam_power_w": _Range(float, 0.0, 1e3, lo_open=True, optional=True),
    "beam_area_mm2": _Range(float, 0.0, None, lo_open=True, optional=True),
    "wavelength_nm": _Range(float, 100.0, 20000.0),
    "pixel_pitch_mm": _Range(float, 0.0, 10.0, lo_open=True),
    "exposure_time_s": _Range(float, 0.0, 1e4, lo_open=True),
    "quantum_efficiency": _Range(float, 0.0, 1.0),
    "fill_factor": _Range(float, 0.0, 1.0, lo_open=True),
    "dark_current_e_per_s": _Range(float, 0.0, 1e9),
    "dark_noise_e": _Range(float, 0.0, 1e6),
    "saturation_capacity_e": _Range(float, 1.0, 1e12),
    "system_gain_dn_per_e": _Range(float, 0.0, 1e6, lo_open=True),
    "black_offset_dn": _Range(float, 0.0, 65535.0),
    "bits": _Range(int, 1, 16),
    "dsnu_e": _Range(float, 0.0, 1e6),
    "prnu_percent": _Range(float, 0.0, 100.0),
    "sensor_seed": _Range(int, 0, 2**63 - 1),
    "psf_sigma_px": _Range(float, 0.0, 256.0),
    "f_number": _Range(float, 0.0, 1e4, lo_open=True, optional=True),
}


@dataclass(frozen=True)
class SensorParams:
    """Parameters of one camera (sensor, ADC and optics PSF), EMVA 1288 names and units.

    Parameters
    ----------
    name : str
        Short name of the sensor (the preset name, or the TOML file stem).
    description : str
        One line saying what camera this models.
    photons_per_pixel : float or None
        Mean photons per pixel (100 % fill factor) at irradiance 1.0 during one exposure of
        ``exposure_time_s``. Give this, or ``beam_power_w`` and ``beam_area_mm2``.
    beam_power_w : float or None
        Power of the collimated illuminating beam (W), uniform over ``beam_area_mm2``.
    beam_area_mm2 : float or None
        Cross-section of the illuminating beam (mm^2). Irradiance 1.0 then means
        ``beam_power_w / beam_area_mm2``.
    wavelength_nm : float
        Wavelength of the light (nm): photon energy and the Airy PSF.
    pixel_pitch_mm : float
        Pixel pitch in object space (mm), the image's pitch (default 0.02 mm).
    exposure_time_s : float
        Exposure time (s).
    quantum_efficiency : float
        Quantum efficiency eta (electrons per collected photon, 0..1).
    fill_factor : float
        Fraction of the pixel area that collects photons (0..1].
    dark_current_e_per_s : float
        Mean dark current (e-/s per pixel); Poisson distributed.
    dark_noise_e : float
        Temporal dark (read) noise sigma_d (e-, Gaussian), excluding dark-current shot noise.
    saturation_capacity_e : float
        Full-well / saturation capacity (e-): the charge clips here.
    system_gain_dn_per_e : float
        Overall system gain K (DN/e-).
    black_offset_dn : float
        Mean dark level added before quantisation (DN).
    bits : int
        ADC bit depth (1..16): output DN in ``[0, 2**bits - 1]``.
    dsnu_e : float
        Dark signal non-uniformity: standard deviation of the fixed dark-offset map (e-).
    prnu_percent : float
        Photo-response non-uniformity: standard deviation of the fixed gain map (%).
    sensor_seed : int
        Seed of this sensor's fixed-pattern maps (DSNU, PRNU): same seed, same maps.
    psf : str
        Optics PSF: ``"none"``, ``"gaussian"`` (``psf_sigma_px``) or ``"airy"``
        (``wavelength_nm``, ``f_number``, ``pixel_pitch_mm``).
    psf_sigma_px : float
        Standard deviation of the Gaussian PSF (pixels).
    f_number : float or None
        Object-side working f-number of a diffraction-limited lens, ``1 / (2 NA)`` (Airy PSF).
    noise_free : bool
        Drop every random term and the rounding: float32 output of the mean response.
    """

    name: str = "custom"
    description: str = ""
    photons_per_pixel: float | None = None
    beam_power_w: float | None = None
    beam_area_mm2: float | None = None
    wavelength_nm: float = 632.8
    pixel_pitch_mm: float = 0.02
    exposure_time_s: float = 1e-3
    quantum_efficiency: float = 0.6
    fill_factor: float = 1.0
    dark_current_e_per_s: float = 0.0
    dark_noise_e: float = 0.0
    saturation_capacity_e: float = 10_500.0
    system_gain_dn_per_e: float = 0.38
    black_offset_dn: float = 0.0
    bits: int = 12
    dsnu_e: float = 0.0
    prnu_percent: float = 0.0
    sensor_seed: int = 0
    psf: str = "none"
    psf_sigma_px: float = 0.0
    f_number: float | None = None
    noise_free: bool = False

    def __post_init__(self) -> None:
        validate_params(self)

    # -- derived quantities -------------------------------------------------------------
    @property
    def photons_at_unit_irradiance(self) -> float:
        """Mean photons per pixel (100 % fill factor) at irradiance 1.0 in one exposure."""
        if self.photons_per_pixel is not None:
            return float(self.photons_per_pixel)
        if self.beam_power_w is None or self.beam_area_mm2 is None:
            raise CornersimError("sensor needs photons_per_pixel, or beam_power_w and "
                                 "beam_area_mm2")
        photon_energy_j = PLANCK_J_S * LIGHT_SPEED_M_S / (self.wavelength_nm * 1e-9)
        irradiance_w_mm2 = self.beam_power_w / self.beam_area_mm2
        return irradiance_w_mm2 * self.pixel_pitch_mm**2 * self.exposure_time_s / photon_energy_j

    @property
    def electrons_at_unit_irradiance(self) -> float:
        """Mean photo-electrons per pixel at irradiance 1.0 (before the well clips)."""
        return self.photons_at_unit_irradiance * self.fill_factor * self.quantum_efficiency

    @property
    def max_dn(self) -> int:
        """Largest digital number the ADC gives, ``2**bits - 1``."""
        return (1 << self.bits) - 1

    @property
    def output_dtype(self) -> np.dtype:
        """Numpy dtype of :func:`sense`'s output."""
        if self.noise_free:
            return np.dtype(np.float32)
        return np.dtype(np.uint8 if self.bits <= 8 else np.uint16)

    def with_exposure_scale(self, scale: float) -> SensorParams:
        """Return these parameters with the exposure time multiplied by ``scale``.

        The photons (``photons_per_pixel`` or the beam-power route) and the dark-current
        electrons scale with it; the fixed pattern is unchanged.
        """
        if isinstance(scale, bool) or not isinstance(scale, int | float):
            raise CornersimError(f"exposure scale must be a number, got {scale!r}")
        if not (math.isfinite(scale) and scale > 0):
            raise CornersimError(f"exposure scale must be finite and > 0, got {scale!r}")
        changes: dict[str, Any] = {"exposure_time_s": self.exposure_time_s * scale}
        if self.photons_per_pixel is not None:
            changes["photons_per_pixel"] = self.photons_per_pixel * scale
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Parameters as a JSON-ready dict (the TOML keys; None for unset optional ones)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def _check_number(name: str, value: Any, rng: _Range) -> None:
    """Raise CornersimError unless ``value`` is allowed for parameter ``name``."""
    if value is None:
        if rng.optional:
            return
        raise CornersimError(f"sensor parameter '{name}' is required")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CornersimError(f"sensor parameter '{name}' must be a number, got {value!r}")
    if rng.kind is int and not isinstance(value, int):
        raise CornersimError(f"sensor parameter '{name}' must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise CornersimError(f"sensor parameter '{name}' must be finite, got {value!r}")
    bad_lo = rng.lo is not None and (value <= rng.lo if rng.lo_open else value < rng.lo)
    bad_hi = rng.hi is not None and (value >= rng.hi if rng.hi_open else value > rng.hi)
    if bad_lo or bad_hi:
        raise CornersimError(f"sensor parameter '{name}' = {value!r} out of range "
                             f"(must be {rng.describe()})")


def validate_params(p: SensorParams) -> None:
    """Check every parameter's type and range and their consistency.

    Raises
    ------
    CornersimError
        Naming the first offending parameter.
    """
    for name, rng in RANGES.items():
        _check_number(name, getattr(p, name), rng)
    for name in ("name", "description"):
        if not isinstance(getattr(p, name), str):
            raise CornersimError(f"sensor parameter '{name}' must be a string")
    if not isinstance(p.noise_free, bool):
        raise CornersimError("sensor parameter 'noise_free' must be true or false")
    if p.psf not in PSF_KINDS:
        raise CornersimError(f"sensor parameter 'psf' = {p.psf!r} unknown "
                             f"(known: {', '.join(PSF_KINDS)})")
    if p.psf == "gaussian" and p.psf_sigma_px < MIN_GAUSSIAN_SIGMA_PX:
        raise CornersimError(
            f"sensor parameter 'psf_sigma_px' must be >= {MIN_GAUSSIAN_SIGMA_PX} for psf = "
            f"'gaussian' (got {p.psf_sigma_px}): narrower Gaussians are under-sampled on the "
            "pixel grid and would bias edge positions; use psf = 'none'")
    if p.psf == "airy" and p.f_number is None:
        raise CornersimError("sensor parameter 'f_number' is required for psf = 'airy'")
    beam = (p.beam_power_w is not None, p.beam_area_mm2 is not None)
    if p.photons_per_pixel is not None and any(beam):
        raise CornersimError("sensor parameter 'photons_per_pixel' excludes "
                             "'beam_power_w'/'beam_area_mm2': give one photon source")
    if p.photons_per_pixel is None and not all(beam):
        missing = "beam_area_mm2" if beam[0] else "beam_power_w" if beam[1] else "photons_per_pixel"
        raise CornersimError(f"sensor parameter '{missing}' is required (give photons_per_pixel, "
                             "or beam_power_w and beam_area_mm2)")
    if p.photons_at_unit_irradiance > MAX_MEAN_PHOTONS:
        raise CornersimError(f"sensor parameter 'beam_power_w' gives "
                             f"{p.photons_at_unit_irradiance:.3g} photons per pixel "
                             f"(must be <= {MAX_MEAN_PHOTONS:g})")


#: Narrowest Gaussian PSF (pixels) accepted. The sampled taps act on pixel-averaged
#: irradiance, which only approximates blurring before pixel integration: on a straight edge the
#: largest pointwise error against the exact pixel-integrated blurred edge is 8.9 % of the step
#: at 0.5 px, 3.3 % at 0.75 px, 1.6 % at 1 px and 0.5 % at 2 px (docs/sensor.md). Below 0.75 px
#: it is refused; at 0.5 px it biased solved orientations by 10-16 arcsec on smooth poses.
MIN_GAUSSIAN_SIGMA_PX = 0.75


# -- fixed pattern ------------------------------------------------------------------------
@dataclass(frozen=True)
class FixedPattern:
    """Fixed-pattern maps of one sensor for one frame shape.

    Attributes
    ----------
    gain : numpy.ndarray or None
        Relative photo-response per pixel, mean 1 and standard deviation ``prnu_percent / 100``,
        clipped at 0 (None when PRNU is 0).
    dark_e : numpy.ndarray or None
        Dark-signal offset per pixel (e-), mean 0 and standard deviation ``dsnu_e``
        (None when DSNU is 0).
    """

    gain: np.ndarray | None
    dark_e: np.ndarray | None


@lru_cache(maxsize=8)
def _unit_map(sensor_seed: int, stream: int, shape: tuple[int, int]) -> np.ndarray:
    """A standardised Gaussian map (exact sample mean 0, sample std 1), read-only, float32."""
    seq = np.random.SeedSequence(sensor_seed, spawn_key=(1288, stream))
    z = np.random.Generator(np.random.PCG64(seq)).standard_normal(shape)
    if z.size > 1:
        z -= z.mean()
        std = z.std()
        if std > 0:
            z /= std
    out = z.astype(np.float32)
    out.setflags(write=False)
    return out


def fixed_pattern(params: SensorParams, shape: tuple[int, int]) -> FixedPattern:
    """Fixed-pattern maps of the sensor ``params`` for frames of ``shape`` (rows, columns).

    The maps depend only on ``sensor_seed``, the shape and the DSNU / PRNU amplitudes, never on
    the temporal seed: every frame of one sensor shares them. Each map is a white Gaussian field
    standardised to exact sample mean 0 and standard deviation 1, then scaled, so the
    realised DSNU and PRNU equal the configured values.

    Parameters
    ----------
    params : SensorParams
        The sensor.
    shape : tuple of int
        Frame shape (rows, columns).

    Returns
    -------
    FixedPattern
    """
    shape = (int(shape[0]), int(shape[1]))
    gain = dark = None
    if params.prnu_percent > 0:
        prnu = np.float32(params.prnu_percent / 100.0)
        gain = 1.0 + prnu * _unit_map(params.sensor_seed, 0, shape)
        np.maximum(gain, 0.0, out=gain)  # only bites for PRNU of tens of percent
    if params.dsnu_e > 0:
        dark = np.float32(params.dsnu_e) * _unit_map(params.sensor_seed, 1, shape)
    return FixedPattern(gain=gain, dark_e=dark)


# -- kernel -------------------------------------------------------------------------------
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
                             f"first at pixel (u={u}, v={v}): {arr[v, u]!r}")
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
    from cornersim.sensor.psf import apply_psf, apply_psf_rows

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
