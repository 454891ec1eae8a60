"""Optics point-spread function, applied to the irradiance image before pixel integration.

Two PSFs are available:

* ``gaussian``: standard deviation ``psf_sigma_px`` in **pixels** of the image. Applied as a
  separable convolution (OpenCV ``sepFilter2D``) whose taps are the Gaussian sampled at
  integer pixel offsets, truncated at ``max(1, ceil(4 sigma))`` pixels and normalised to unit
  sum.
* ``airy``: the diffraction-limited PSF of a circular pupil, ``(2 J1(x) / x)**2`` with
  ``x = pi r / (lambda N)``, ``N`` the object-side working f-number (``1 / (2 NA)``) and ``r``
  in object space (mm). The kernel is integrated over each pixel (supersampled), truncated at
  the radius holding 99.5 % of the energy of the infinite Airy pattern, normalised to unit sum,
  and applied by FFT (``scipy.signal.fftconvolve``).

Edge handling (both): the image is extended by half-sample mirror reflection (``numpy.pad``
mode ``"symmetric"``) by the kernel radius. For a kernel that is symmetric under ``x -> -x``
and ``y -> -y`` this folds the light the PSF would carry across a border back into the image,
so the total flux of the image is conserved exactly (up to float round-off) and nothing wraps
around. When the light lies further than the kernel radius from every border this is the same
as a dark surround.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import j1 as bessel_j1  # Bessel J1 of the Airy pattern (public name)

from cornersim.errors import CornersimError
from cornersim.sensor.params import SensorParams

#: Fraction of the infinite Airy pattern's energy inside the truncated kernel.
AIRY_ENERGY = 0.995

#: Largest kernel radius (pixels) the PSF may need.
MAX_RADIUS_PX = 512


def gaussian_taps(sigma_px: float) -> np.ndarray:
    """Normalised 1-D Gaussian taps of standard deviation ``sigma_px`` (pixels)."""
    if not (sigma_px > 0 and math.isfinite(sigma_px)):
        raise CornersimError(f"Gaussian PSF sigma must be > 0 pixels, got {sigma_px!r}")
    radius = max(1, math.ceil(4.0 * sigma_px))
    if radius > MAX_RADIUS_PX:
        raise CornersimError(f"Gaussian PSF sigma {sigma_px} px too large "
                             f"(radius {radius} > {MAX_RADIUS_PX} px)")
    k = np.arange(-radius, radius + 1, dtype=np.float64)
    taps = np.exp(-0.5 * (k / sigma_px) ** 2)
    return taps / taps.sum()


def airy_radius_px(wavelength_nm: float, f_number: float, pixel_pitch_mm: float) -> int:
    """Kernel radius (pixels) holding :data:`AIRY_ENERGY` of the Airy pattern.

    Outside ``x`` the Airy pattern holds ``J0(x)**2 + J1(x)**2 ~ 2 / (pi x)`` of its energy,
    so the radius is ``x = 2 / (pi (1 - AIRY_ENERGY))`` in units of ``lambda N / pi``.
    """
    x = 2.0 / (math.pi * (1.0 - AIRY_ENERGY))
    r_mm = x * wavelength_nm * 1e-6 * f_number / math.pi
    radius = max(1, math.ceil(r_mm / pixel_pitch_mm))
    if radius > MAX_RADIUS_PX:
        raise CornersimError(f"Airy PSF too wide for the pixel pitch (radius {radius} > "
                             f"{MAX_RADIUS_PX} px): lower 'f_number'")
    return radius


def airy_kernel(wavelength_nm: float, f_number: float, pixel_pitch_mm: float) -> np.ndarray:
    """Pixel-integrated, truncated and normalised 2-D Airy kernel (odd square, sum 1).

    Parameters
    ----------
    wavelength_nm : float
        Wavelength (nm).
    f_number : float
        Object-side working f-number ``1 / (2 NA)``.
    pixel_pitch_mm : float
        Object-space pixel pitch (mm).
    """
    radius = airy_radius_px(wavelength_nm, f_number, pixel_pitch_mm)
    core_px = wavelength_nm * 1e-6 * f_number / pixel_pitch_mm  # x = pi at this radius
    sub = int(min(16, max(1, math.ceil(4.0 / core_px))))  # >= 4 samples across lambda N
    offsets = (np.arange(sub) + 0.5) / sub - 0.5
    grid = (np.arange(-radius, radius + 1)[:, None] + offsets[None, :]).ravel()
    r_px = np.hypot(grid[:, None], grid[None, :])
    x = np.pi * r_px / core_px
    with np.errstate(invalid="ignore", divide="ignore"):
        amp = np.where(x > 1e-8, 2.0 * bessel_j1(x) / np.where(x > 1e-8, x, 1.0), 1.0)
    intensity = amp**2
    n = 2 * radius + 1
    kernel = intensity.reshape(n, sub, n, sub).sum(axis=(1, 3))
    return kernel / kernel.sum()


def psf_kernel(params: SensorParams) -> np.ndarray | None:
    """The 2-D PSF kernel of ``params`` (odd square, sum 1), or None for ``psf = "none"``."""
    if params.psf == "none":
        return None
    if params.psf == "gaussian":
        taps = gaussian_taps(params.psf_sigma_px)
        return np.outer(taps, taps)
    if params.f_number is None:
        raise CornersimError("sensor parameter 'f_number' is required for psf = 'airy'")
    return airy_kernel(params.wavelength_nm, params.f_number, params.pixel_pitch_mm)


def _reflect(index: np.ndarray, n: int) -> np.ndarray:
    """Map indices onto ``[0, n)`` by half-sample mirror reflection (``numpy.pad`` "symmetric")."""
    period = 2 * n
    m = np.mod(index, period)
    return np.where(m < n, m, period - 1 - m)


def convolve_separable(image: np.ndarray, taps: np.ndarray,
                       rows: slice | None = None) -> np.ndarray:
    """Convolve columns and rows with symmetric 1-D ``taps``; mirror-padded edges.

    OpenCV's :func:`cv2.sepFilter2D` with ``BORDER_REFLECT`` (``fedcba|abcdef``, the
    ``numpy.pad`` "symmetric" rule, repeated for kernels wider than the image). The rows
    above and below ``rows`` that the taps reach are gathered by the same mirror rule first.

    Parameters
    ----------
    image : numpy.ndarray
        2-D image.
    taps : numpy.ndarray
        Odd-length symmetric taps (sum 1).
    rows : slice, optional
        Compute only these output rows (the result is identical to slicing the full output).

    Returns
    -------
    numpy.ndarray
        float32 for a float32 image (float32 arithmetic), else float64.
    """
    import cv2

    dtype = np.float32 if image.dtype == np.float32 else np.float64
    w = np.ascontiguousarray(taps, dtype=dtype)
    r = (len(taps) - 1) // 2
    h = image.shape[0]
    start, stop, _ = (rows or slice(None)).indices(h)
    src = np.asarray(image)[_reflect(np.arange(start - r, stop + r), h)].astype(dtype, copy=False)
    out = cv2.sepFilter2D(np.ascontiguousarray(src), -1, w, w, borderType=cv2.BORDER_REFLECT)
    return out[r : r + stop - start]


def convolve_fft(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Convolve with a centred odd 2-D ``kernel`` by FFT; mirror-padded edges, float64.

    :func:`scipy.signal.fftconvolve` (``mode="valid"``, fast FFT lengths) on the image padded
    by the kernel radius with ``numpy.pad`` mode "symmetric".
    """
    from scipy.signal import fftconvolve

    r = (kernel.shape[0] - 1) // 2
    padded = np.pad(np.asarray(image, dtype=np.float64), r, mode="symmetric")
    return fftconvolve(padded, np.asarray(kernel, dtype=np.float64), mode="valid")


def apply_psf_rows(image: np.ndarray, params: SensorParams, rows: slice) -> np.ndarray:
    """Rows ``rows`` of the Gaussian-blurred ``image`` (the same values as :func:`apply_psf`)."""
    if params.psf != "gaussian":
        raise CornersimError(f"row-wise PSF is only available for 'gaussian', not {params.psf!r}")
    return convolve_separable(image, gaussian_taps(params.psf_sigma_px), rows)


def apply_psf(image: np.ndarray, params: SensorParams) -> np.ndarray:
    """Blur the irradiance ``image`` with the optics PSF of ``params`` (flux-conserving).

    Parameters
    ----------
    image : numpy.ndarray
        2-D irradiance.
    params : SensorParams
        Sensor whose ``psf`` settings apply.

    Returns
    -------
    numpy.ndarray
        The blurred image (the input itself for ``psf = "none"``).
    """
    if params.psf == "none":
        return image
    if params.psf == "gaussian":
        return convolve_separable(image, gaussian_taps(params.psf_sigma_px))
    kernel = psf_kernel(params)
    return image if kernel is None else convolve_fft(image, kernel)
