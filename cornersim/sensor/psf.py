"""Optics point-spread function, applied to the irradiance image before pixel integration.

Two PSFs are available:

* ``gaussian``: standard deviation ``psf_sigma_px`` in **pixels** of the image. Applied as a
  separable convolution whose taps are the Gaussian sampled at integer pixel offsets, truncated
  at ``max(1, ceil(4 sigma))`` pixels and normalised to unit sum.
* ``airy``: the diffraction-limited PSF of a circular pupil, ``(2 J1(x) / x)**2`` with
  ``x = pi r / (lambda N)``, ``N`` the object-side working f-number (``1 / (2 NA)``) and ``r``
  in object space (mm). The kernel is integrated over each pixel (supersampled), truncated at
  the radius holding 99.5 % of the energy of the infinite Airy pattern, normalised to unit sum,
  and applied by FFT.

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

from cornersim.errors import CornersimError
from cornersim.sensor.model import SensorParams

#: Fraction of the infinite Airy pattern's energy inside the truncated kernel.
AIRY_ENERGY = 0.995

#: Largest kernel radius (pixels) the PSF may need.
MAX_RADIUS_PX = 512


def bessel_j1(x: np.ndarray) -> np.ndarray:
    """Bessel function of the first kind, order 1, for real ``x >= 0`` (abs. error < 1e-8).

    For ``x <= 25`` the integral ``J1(x) = (1/2pi) int_0^2pi cos(t - x sin t) dt`` is summed by
    the trapezoidal rule on 96 nodes (exponentially convergent for a periodic analytic
    integrand); above 25 Hankel's asymptotic expansion to ``x**-4`` is used.
    """
    x = np.asarray(x, dtype=np.float64)
    out = np.empty_like(x)
    small = x <= 25.0
    if small.any():
        t = np.linspace(0.0, 2.0 * np.pi, 96, endpoint=False)
        xs = x[small]
        acc = np.zeros_like(xs)
        for ti in t:  # 96 vector passes; avoids a (points x nodes) temporary
            acc += np.cos(ti - xs * math.sin(ti))
        out[small] = acc / t.size
    if (~small).any():
        xl = x[~small]
        chi = xl - 0.75 * np.pi
        p = 1.0 + 15.0 / (128.0 * xl**2) - 14175.0 / (98304.0 * xl**4)
        q = 3.0 / (8.0 * xl) - 315.0 / (3072.0 * xl**3)
        out[~small] = np.sqrt(2.0 / (np.pi * xl)) * (p * np.cos(chi) - q * np.sin(chi))
    return out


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
        float32 for a float32 image (sums of at most ``len(taps)`` terms), else float64.
    """
    dtype = np.float32 if image.dtype == np.float32 else np.float64
    w = taps.astype(dtype)
    r = (len(taps) - 1) // 2
    h, width = image.shape
    start, stop, _ = (rows or slice(None)).indices(h)
    src = np.asarray(image)[_reflect(np.arange(start - r, stop + r), h)].astype(dtype, copy=False)
    n = stop - start
    acc = w[0] * src[0:n]
    for k in range(1, len(taps)):
        acc += w[k] * src[k : k + n]
    padded = acc[:, _reflect(np.arange(-r, width + r), width)]
    out = w[0] * padded[:, 0:width]
    for k in range(1, len(taps)):
        out += w[k] * padded[:, k : k + width]
    return out


def _fast_size(n: int) -> int:
    """Smallest 5-smooth integer >= n (a fast FFT length)."""
    while True:
        m = n
        for f in (2, 3, 5):
            while m % f == 0:
                m //= f
        if m == 1:
            return n
        n += 1


def convolve_fft(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Convolve with a centred odd 2-D ``kernel`` by FFT; mirror-padded edges, float64."""
    r = (kernel.shape[0] - 1) // 2
    h, w = image.shape
    padded = np.pad(np.asarray(image, dtype=np.float64), r, mode="symmetric")
    shape = (_fast_size(h + 2 * r), _fast_size(w + 2 * r))
    kpad = np.zeros(shape)
    kpad[: 2 * r + 1, : 2 * r + 1] = kernel
    kpad = np.roll(kpad, (-r, -r), axis=(0, 1))  # centre at index (0, 0)
    spec = np.fft.rfft2(padded, s=shape) * np.fft.rfft2(kpad)
    full = np.fft.irfft2(spec, s=shape)
    return full[r : r + h, r : r + w]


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
