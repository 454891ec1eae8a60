"""Parameters of the EMVA 1288 camera model: :class:`SensorParams`, their ranges and checks.

Every parameter has a unit in its name (``_e`` electrons, ``_dn`` digital numbers, ``_px``
pixels of the image, ``_mm``, ``_nm``, ``_s``). :func:`validate_params` runs on construction,
so a :class:`SensorParams` always holds an allowed, consistent camera.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cornersim import schema
from cornersim.errors import CornersimError
from cornersim.schema import param

#: Planck constant (J s) and speed of light (m/s), exact SI values.
PLANCK_J_S = 6.626_070_15e-34
LIGHT_SPEED_M_S = 299_792_458.0

#: Largest mean photon count per pixel the Poisson sampler is asked for.
MAX_MEAN_PHOTONS = 1e15

PSF_KINDS = ("none", "gaussian", "airy")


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

    name: str = param(str, "custom", "short name (preset name or TOML file stem)")
    description: str = param(str, "", "what camera this models")
    photons_per_pixel: float | None = param(float, None, "photons per pixel at irradiance 1.0",
                                            lo=0.0, hi=MAX_MEAN_PHOTONS, optional=True)
    beam_power_w: float | None = param(float, None, "illuminating beam power", unit="W", lo=0.0,
                                       hi=1e3, lo_open=True, optional=True)
    beam_area_mm2: float | None = param(float, None, "illuminating beam cross-section",
                                        unit="mm^2", lo=0.0, lo_open=True, optional=True)
    wavelength_nm: float = param(float, 632.8, "wavelength", unit="nm", lo=100.0, hi=20000.0)
    pixel_pitch_mm: float = param(float, 0.02, "pixel pitch in object space", unit="mm", lo=0.0,
                                  hi=10.0, lo_open=True)
    exposure_time_s: float = param(float, 1e-3, "exposure time", unit="s", lo=0.0, hi=1e4,
                                   lo_open=True)
    quantum_efficiency: float = param(float, 0.6, "quantum efficiency", lo=0.0, hi=1.0)
    fill_factor: float = param(float, 1.0, "fill factor", lo=0.0, hi=1.0, lo_open=True)
    dark_current_e_per_s: float = param(float, 0.0, "mean dark current", unit="e-/s", lo=0.0,
                                        hi=1e9)
    dark_noise_e: float = param(float, 0.0, "temporal dark noise", unit="e-", lo=0.0, hi=1e6)
    saturation_capacity_e: float = param(float, 10_500.0, "saturation capacity", unit="e-", lo=1.0,
                                         hi=1e12)
    system_gain_dn_per_e: float = param(float, 0.38, "system gain K", unit="DN/e-", lo=0.0, hi=1e6,
                                        lo_open=True)
    black_offset_dn: float = param(float, 0.0, "black offset", unit="DN", lo=0.0, hi=65535.0)
    bits: int = param(int, 12, "ADC bit depth", lo=1, hi=16)
    dsnu_e: float = param(float, 0.0, "dark signal non-uniformity", unit="e-", lo=0.0, hi=1e6)
    prnu_percent: float = param(float, 0.0, "photo-response non-uniformity", unit="%", lo=0.0,
                                hi=100.0)
    sensor_seed: int = param(int, 0, "seed of the fixed-pattern maps", lo=0, hi=2**63 - 1)
    psf: str = param(str, "none", "optics PSF", choices=PSF_KINDS)
    psf_sigma_px: float = param(float, 0.0, "Gaussian PSF sigma", unit="px", lo=0.0, hi=256.0)
    f_number: float | None = param(float, None, "object-side working f-number", lo=0.0, hi=1e4,
                                   lo_open=True, optional=True)
    noise_free: bool = param(bool, False, "mean response only, float32")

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


def validate_params(p: SensorParams) -> None:
    """Check every parameter's type and range and their consistency.

    Raises
    ------
    CornersimError
        Naming the first offending parameter.
    """
    schema.validate(p, name="sensor parameter '{key}'")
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
