"""The pixel-size study: orientation error against pixel pitch, beside the Cramér–Rao bound.

Two instruments: the ideal one (``--optics ideal``, below: box pixels, the geometric image)
and a diffraction-limited telecentric lens (``--optics diffraction``,
:mod:`~cornersim.study.pixel_size.diffraction`; docs/study.md, "Pixel size with diffraction").

For each of ``n`` poses (uniform over the normals with theta <= theta_max, gamma uniform, drawn
from ``(seed, index)`` as in the datasets) and each pixel pitch ``p``, the same physical field
(``field_mm`` square, centred on the ideal polygon's centroid) is rendered with
``W = field_mm / p`` pixels per side, sensed under two exposure rules, solved with the solver's
least-squares method and scored (docs/conventions.md). The bound of every pose and pitch is the
Fisher information of the exact image model (pixel coverage of the forward model's polygon,
:mod:`solver.crb`), with the sensor's noise: shot noise, read noise, DSNU, PRNU, dark current
and quantisation.

Exposure rules
--------------
``electrons_per_pixel``
    A fully lit pixel collects the same charge at every pitch (the sensor preset's photons per
    pixel): the exposure is re-set for each camera so that it fills the same part of its well.
``photons_per_mm2``
    The same illumination and exposure time for every camera: photons per pixel grow as
    ``p^2``. The reference is the largest pitch, where a lit pixel gets the preset's photons, so
    that no pitch saturates; at the largest pitch the two rules coincide.

Optics blur
-----------
The study varies the object-space pitch as a change of magnification in front of one camera.
With the image-side f-number fixed, the object-side PSF then scales with the pitch, i.e. it is
fixed *in pixels*, and every image is the same picture in pixel units; that is what makes the
scaling law below clean. The default is ``psf_sigma_px = 0`` (box pixels only, the pixel itself
being the blur, which is fixed in pixels too): the sensor's Gaussian PSF acts on pixel-averaged
irradiance and is only approximate (docs/sensor.md, "PSF accuracy"); against the solver's
blurred-edge model it gave a noise-free bias of tens to hundreds of arcseconds on polygons of a
few tens of pixels, which would hide the noise. ``psf_sigma_px >= 0.75`` runs a Gaussian
PSF of that many pixels at every pitch. A PSF fixed in mm is not offered: sigma >= 0.75 px at
0.08 mm would be 12 px at 0.005 mm, outside the solver's edge model.

Expected slopes (Fisher information of an edge)
-----------------------------------------------
An edge of length ``L`` (mm) crosses ``N = L / p`` pixel columns. In pixel units the picture is
the same at every pitch, so each column gives the same Fisher information about the edge offset
``s`` (in pixels): ``J_col = k A^2 / sigma_n^2`` with ``A`` the electrons of a lit pixel (the
contrast), ``sigma_n^2`` the noise variance of an edge pixel and ``k`` a number set by the edge
profile. Hence ``var(s_px) = sigma_n^2 / (k A^2 N)`` and in millimetres

    var(s_mm) = p^2 var(s_px) = p^3 sigma_n^2 / (k A^2 L).

The edge's angle has ``var = 12 var(s_px) / N^2``, also ``proportional to p^3 sigma_n^2 / A^2``.
The orientation is a fixed linear function of the lines' offsets (mm) and angles, so every
angle's error has the same exponent:

* constant electrons per pixel: ``A`` and ``sigma_n`` fixed, error ``proportional to p^1.5``;
* constant photons per mm^2, shot-noise limited: ``A = A_ref (p / p_ref)^2`` and
  ``sigma_n^2 ~ A``, so ``var ~ p^3 / A ~ p`` and the error goes as ``p^0.5``. Read noise, DSNU
  and quantisation (fixed per pixel) take over when ``A`` falls towards ``sigma_d^2``; the
  exponent then tends to ``-0.5`` (``var ~ p^3 / A^2``), so the bound's slope falls below 0.5 at
  the smallest pitches. PRNU (variance ``(prnu A)^2``) does the opposite at the largest pitches.

The measured slope follows the bound's, with two departures: the solver leaves out a fixed
number of pixels at every corner (a larger share of the edge at large pitch, so the ratio to the
bound grows with ``p``), and a systematic floor of renderer and edge model that is a fixed
fraction of a pixel (error ``~ p^1``, reported as the noise-free bias) limits the smallest
errors.

Modules
-------
:mod:`~cornersim.study.pixel_size.config`
    :class:`StudyConfig`, the exposure rules, the sensors per rule and the field's layout.
:mod:`~cornersim.study.pixel_size.run`
    :func:`pixel_size_study` (the loop over pitches and poses) and the slope fits.
:mod:`~cornersim.study.pixel_size.report`
    The explanation, the Markdown report, the plot and the output files.
:mod:`~cornersim.study.pixel_size.diffraction`
    ``--optics diffraction``: the bound curves through the optics across NA, their floors and
    the pitch within 10 % of them, and the camera sweep (bounds only, no solving).
:mod:`~cornersim.study.pixel_size.cameras`
    The datasheet camera classes (representative values) and their exposures.
:mod:`~cornersim.study.pixel_size.figures`
    The diffraction plots and their Markdown section.
:mod:`~cornersim.study.pixel_size.cli`
    ``cornersim study pixel-size`` (:func:`register`).
"""

from __future__ import annotations

from cornersim.bounds import lit_level, noise_terms
from cornersim.study.pixel_size.cli import register
from cornersim.study.pixel_size.config import (
    BORDER_PX,
    DEFAULT_SIZES,
    EXPECTED_SLOPE,
    MAX_SIDE_PX,
    NOISE_STREAM,
    RULE_TEXT,
    RULES,
    StudyConfig,
    base_sensor,
    frame_seed,
    layout,
    returned_polygon_from_batch,
    sensor_for,
    study_poses,
    width_px,
)
from cornersim.study.pixel_size.report import (
    JSON_NAME,
    MD_NAME,
    PNG_NAME,
    explain,
    fmt,
    markdown,
    plot,
    write_outputs,
)
from cornersim.study.pixel_size.run import fit_slopes, log_slope, pixel_size_study

__all__ = [
    "BORDER_PX",
    "DEFAULT_SIZES",
    "EXPECTED_SLOPE",
    "JSON_NAME",
    "MAX_SIDE_PX",
    "MD_NAME",
    "NOISE_STREAM",
    "PNG_NAME",
    "RULES",
    "RULE_TEXT",
    "StudyConfig",
    "base_sensor",
    "explain",
    "fit_slopes",
    "fmt",
    "frame_seed",
    "layout",
    "lit_level",
    "log_slope",
    "markdown",
    "noise_terms",
    "pixel_size_study",
    "plot",
    "register",
    "returned_polygon_from_batch",
    "sensor_for",
    "study_poses",
    "width_px",
    "write_outputs",
]
