"""The Cramér–Rao bound of a labelled sample: the sensor's noise terms and one bound per label.

The bound is :mod:`solver.crb`'s (pixel coverage of the exact forward model at the label's
apex position, or its image through the label's diffraction-limited optics where the label has
them, the levels ``A`` and ``B`` as nuisance parameters) with the apex position a nuisance too
(``apex``, :data:`FREE_APEX`: how the solver's default ``lsq`` solves) or known
(:data:`KNOWN_APEX`: ``--apex-on-axis``, and the methods ``paper`` and ``edge-lines``, which
take the apex on the axis), with the sample's own sensor: shot noise, read noise with DSNU,
dark current, PRNU and quantisation. The light level ``A`` is the electrons of a lit pixel:
the median of the lit part (above half the maximum) of the sample's irradiance, times the
sensor's electrons at unit irradiance. Used by ``cornersim validate``, ``cornersim score``
and the pixel-size study.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: Standard deviation of the Gaussian closest to the Airy core, in units of lambda N.
AIRY_GAUSSIAN_SIGMA = 0.42
#: The kinds of bound (the reports' ``bound_apex``): the apex position fitted or known.
FREE_APEX, KNOWN_APEX = "free", "known"


def bound_apex(method: str, apex_on_axis: bool = False) -> str:
    """The kind of bound that matches a solve: :data:`FREE_APEX` for ``lsq`` (its default
    fits the apex), :data:`KNOWN_APEX` with ``apex_on_axis`` or for the methods that take the
    apex on the axis (``paper``, ``edge-lines``)."""
    return FREE_APEX if method == "lsq" and not apex_on_axis else KNOWN_APEX


def blur_sigma_px(sensor: dict[str, Any] | None) -> float:
    """The optics blur the solver's edge model should assume for a sensor block, pixels.

    A Gaussian PSF is passed as it is; an Airy PSF as its closest Gaussian,
    ``sigma = 0.42 lambda N`` (converted to pixels with the sensor's pixel pitch).
    """
    params = (sensor or {}).get("parameters", {})
    if params.get("psf") == "gaussian":
        return float(params.get("psf_sigma_px", 0.0))
    if params.get("psf") == "airy":
        sigma_mm = AIRY_GAUSSIAN_SIGMA * params["wavelength_nm"] * 1e-6 * params["f_number"]
        return sigma_mm / params["pixel_pitch_mm"]
    return 0.0


def noise_terms(sensor: Any) -> dict[str, float]:
    """Per-pixel noise of a sensor in electrons for :func:`solver.crb.fisher_bound`.

    Parameters
    ----------
    sensor : cornersim.sensor.SensorParams
        The sensor as used (after any exposure scale).

    Returns
    -------
    dict
        ``read_e`` (read noise with DSNU, e- RMS), ``dark_e`` (dark electrons per pixel),
        ``prnu`` (a fraction) and ``quant_e`` (quantisation step, e- per DN).
    """
    return {
        "read_e": math.hypot(sensor.dark_noise_e, sensor.dsnu_e),
        "dark_e": sensor.dark_current_e_per_s * sensor.exposure_time_s,
        "prnu": sensor.prnu_percent / 100.0,
        "quant_e": 1.0 / sensor.system_gain_dn_per_e,
    }


def lit_level(irradiance: NDArray) -> float:
    """Median irradiance of the lit pixels (above half the maximum); 0 for a dark image."""
    img = np.asarray(irradiance)
    lit = img[img > 0.5 * float(img.max())] if img.size else img
    return float(np.median(lit)) if lit.size else 0.0


def label_bound(label: dict[str, Any], level: float, bound: bool = True,
                apex: str = FREE_APEX) -> dict[str, Any]:
    """The bound of one dataset sample from its label and its light level.

    Parameters
    ----------
    label : dict
        The sample's label (pose ``R``, ``pixel_mm``, ``width``, ``height``,
        ``image_center_mm``, ``l_mm``, ``n``, the ``sensor`` block and, where the image is
        diffraction-limited, the ``optics`` block: the bound is then taken through those
        optics, with the face's defocus and, for coherent light, the ghost's phase
        ``ghost_phase_rad``, :func:`solver.crb_optics.optics_image_jacobian`).
    level : float
        The lit level of the sample's irradiance (:func:`lit_level` of its linear EXR).
    bound : bool
        Compute the bound (False: only ``bright_e``, ``sigma`` None).
    apex : str
        :data:`FREE_APEX` (default): the apex position is a nuisance parameter, as the solver's
        default fits it; :data:`KNOWN_APEX`: it is known (the solver's ``--apex-on-axis``).
        Either way the image is the one with the label's apex (``t_mm``).

    Returns
    -------
    dict
        ``bright_e`` (electrons of a lit pixel) and ``sigma`` (the bounds scored like errors,
        radians: ``phi`` (NaN below 1 degree of tilt), ``theta``, ``gamma``, ``geodesic``,
        ``normal``), or ``sigma`` None where there is no bound: a noise-free sensor (no noise,
        no finite bound) or an image with no lit pixel; ``apex``, the kind of bound.
    """
    from cornersim.sensor import SensorParams
    from solver.crb import fisher_bound, image_jacobian
    from solver.cube_corner import CubeCorner
    from solver.optics import OpticalSystem
    from solver.pixel_grid import PixelGrid
    from solver.sidecar import label_values

    if apex not in (FREE_APEX, KNOWN_APEX):
        raise ValueError(f"apex must be {FREE_APEX!r} or {KNOWN_APEX!r}, got {apex!r}")
    free = apex == FREE_APEX
    block = label["sensor"]
    sensor = SensorParams(**block["parameters"])
    bright_e = float(level) * float(block["electrons_at_unit_irradiance"])
    if not bound or sensor.noise_free or not bright_e > 0:
        return {"bright_e": bright_e, "sigma": None, "apex": apex}
    cx, cy = label["image_center_mm"]
    grid = PixelGrid(int(label["width"]), int(label["height"]), float(label["pixel_mm"]),
                     float(cx), float(cy))
    fields = label_values(label).get("optics")
    system = OpticalSystem(**fields) if fields is not None else None
    t_xy = np.asarray(label.get("t_mm", (0.0, 0.0))[:2], float)
    block_o = label.get("optics") or {}
    # The coherent ghost's phase, where it interferes with the primary (the renders' label).
    phase = block_o.get("ghost_phase_rad") if block_o.get("ghost_interferes") else None
    jac = image_jacobian(np.asarray(label["R"], float), grid,
                         CubeCorner(float(label["l_mm"]), float(label["n"])), t_xy=t_xy,
                         translation=free, optics=system, ghost_phase=phase)
    blur = None if system is not None else blur_sigma_px(block)
    bound = fisher_bound(jac, bright_e, **noise_terms(sensor), blur=blur, free_translation=free)
    return {"bright_e": bright_e, "sigma": bound.sigmas(), "apex": apex}
