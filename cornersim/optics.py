"""Image formation through the telecentric lens: diffraction, defocus, pixel integration.

A pure function on arrays. The input is a supersampled image on a grid of pitch
``d = p / k`` (object space, mm): mean irradiance per sub-pixel for incoherent light, or the
complex field (amplitude whose ``|.|^2`` is irradiance) for coherent light. The output is the
mean irradiance over each pixel's active area, pitch ``p``, float64.

Model (docs/optics.md). Each sub-pixel is a point source of weight ``value * d^2`` at its
centre. The spectrum of the zero-padded image is multiplied by the transfer function (the
incoherent OTF, or for coherent light the amplitude transfer function, followed by ``|.|^2``)
and by the transfer ``sinc(a fx) sinc(a fy)`` of the pixel's centred square active area of
side ``a = p sqrt(fill_factor)``; the result, band-limited to ``2 NA / lambda``, is sampled at
the pixel centres. Because ``d <= lambda / (4 NA)`` (:func:`supersampling_factor`), every step
is exact for the point-source model: the only errors are wrap-around (see
:func:`padding_mm`) and the depth slicing.

Defocus: sub-pixels at depth ``z`` (mm from the focus plane, > 0 farther from the lens) are
binned into slices ``m = round(z / dz)`` with ``dz = system.depth_step_mm``; each slice is
filtered with the transfer function at its centre ``m dz`` (``m = 0`` is exactly the in-focus
transfer). Intensities of slices add (incoherent); fields add before ``|.|^2`` (coherent).
The pupil-edge phase error of any sub-pixel is at most ``system.slice_phase_rad``, which
bounds the relative L2 error of the filtered image by the same number.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import fft as sfft

from cornersim.errors import CornersimError
from solver.optics import OpticalSystem, coherent_atf, otf_grid


def supersampling_factor(system: OpticalSystem, pixel_mm: float, margin: float = 2.0) -> int:
    """Sub-pixels per pixel (each axis) for :func:`form_image`.

    The detected intensity is band-limited to ``2 NA / lambda`` (both illuminations), so the
    sub-pitch must satisfy Nyquist for it, ``p / k <= lambda / (4 NA)``; ``margin`` (>= 1)
    tightens that to ``lambda / (4 NA margin)`` so that the point-source model of each
    sub-pixel is fine against the PSF (its dipole error shrinks like ``d^2``):

        k = max(1, ceil(margin * 4 NA p / lambda)).

    Parameters
    ----------
    system : OpticalSystem
    pixel_mm : float
        Pixel pitch in object space, mm (> 0).
    margin : float
        Oversampling of the intensity band, >= 1.
    """
    if not (math.isfinite(pixel_mm) and pixel_mm > 0):
        raise CornersimError(f"pixel pitch must be > 0 mm, got {pixel_mm!r}")
    if not (math.isfinite(margin) and margin >= 1.0):
        raise CornersimError(f"supersampling margin must be >= 1, got {margin!r}")
    need = margin * 4.0 * system.na * pixel_mm / system.wavelength_mm
    return max(1, math.ceil(need - 1e-9))


def padding_mm(system: OpticalSystem, wrap_tol: float = 1e-3, depth_mm: float = 0.0) -> float:
    """Dark margin (mm) added around the frame before the FFT so that wrap-around is small.

    The periodic copies of the frame lie at least the margin ``E`` away. A point's in-focus PSF
    holds the fraction ``J0(v)^2 + J1(v)^2 ~ 2 / (pi v)`` of its energy beyond ``v = k NA r``,
    so copies farther than ``E = lambda / (pi^2 NA wrap_tol)`` bring back at most ``wrap_tol``
    of the image's energy (incoherent; for coherent light the same fraction bounds the field
    energy). The geometric defocus blur ``2 |z| NA`` is added. At NA 0.0087, 632.8 nm and
    ``wrap_tol = 1e-3``: 7.4 mm.

    Parameters
    ----------
    system : OpticalSystem
    wrap_tol : float
        Largest fraction of energy allowed to wrap around, in (0, 1).
    depth_mm : float
        Largest ``|z|`` of the depth map, mm.
    """
    if not (0.0 < wrap_tol < 1.0):
        raise CornersimError(f"wrap tolerance must be in (0, 1), got {wrap_tol!r}")
    lam = system.wavelength_mm
    return lam / (math.pi**2 * system.na * wrap_tol) + 2.0 * abs(depth_mm) * system.na


def _fast_pixels(n_pix: int, extra: int, k: int) -> int:
    """Smallest padded pixel count ``>= n_pix + extra`` whose sub-pixel count is FFT-fast."""
    m = n_pix + extra
    while sfft.next_fast_len(m * k) != m * k:
        m += 1
    return m


def _check(field: ArrayLike, depth: ArrayLike | None, system: OpticalSystem, pixel_mm: float,
           k: int, fill_factor: float) -> tuple[NDArray, NDArray | None]:
    if not isinstance(k, int | np.integer) or k < 1:
        raise CornersimError(f"supersampling factor must be an integer >= 1, got {k!r}")
    if not (math.isfinite(pixel_mm) and pixel_mm > 0):
        raise CornersimError(f"pixel pitch must be > 0 mm, got {pixel_mm!r}")
    if pixel_mm / k > system.wavelength_mm / (4.0 * system.na) * (1.0 + 1e-12):
        raise CornersimError(f"sub-pitch {pixel_mm / k:.4g} mm exceeds lambda/(4 NA) = "
                             f"{system.wavelength_mm / (4 * system.na):.4g} mm: raise k")
    if not (0.0 < fill_factor <= 1.0):
        raise CornersimError(f"fill factor must be in (0, 1], got {fill_factor!r}")
    arr = np.asarray(field)
    dtype = np.complex128 if system.coherent else np.float64
    if not system.coherent and np.iscomplexobj(arr):
        raise CornersimError("incoherent illumination needs a real irradiance image")
    arr = arr.astype(dtype, copy=False)
    if arr.ndim != 2 or arr.shape[0] % k or arr.shape[1] % k or arr.size == 0:
        raise CornersimError(f"image shape {arr.shape} is not a 2-D multiple of k = {k}")
    if not np.isfinite(arr).all():
        raise CornersimError("image has non-finite values")
    if not system.coherent and (arr < 0).any():
        raise CornersimError("irradiance must be >= 0")
    if depth is None or not system.defocus:
        return arr, None
    dep = np.asarray(depth, dtype=np.float64)
    if dep.shape != arr.shape:
        raise CornersimError(f"depth map shape {dep.shape} differs from image {arr.shape}")
    if not np.isfinite(dep).all():
        raise CornersimError("depth map has non-finite values")
    return arr, dep


def form_image(field: ArrayLike, system: OpticalSystem, pixel_mm: float, k: int,
               depth_mm: ArrayLike | None = None, fill_factor: float = 1.0,
               pad_mm: float | None = None, keep_padding: bool = False,
               subpixel_means: bool = True) -> NDArray[np.float64]:
    """The pixel image of a supersampled irradiance image or field.

    Parameters
    ----------
    field : array_like, shape (H k, W k)
        Incoherent: mean irradiance per sub-pixel (>= 0). Coherent: complex field per
        sub-pixel (``|field|^2`` is irradiance).
    system : OpticalSystem
    pixel_mm : float
        Pixel pitch in object space, mm.
    k : int
        Sub-pixels per pixel along each axis; the sub-pitch ``pixel_mm / k`` must be at most
        ``lambda / (4 NA)`` (see :func:`supersampling_factor`).
    depth_mm : array_like, shape (H k, W k), optional
        Defocus of each sub-pixel, mm (> 0 farther from the lens). Ignored when
        ``system.defocus`` is False; None images everything in focus.
    fill_factor : float
        Active area fraction of a pixel, (0, 1]: a centred square of side ``p sqrt(ff)``.
    pad_mm : float, optional
        Dark margin around the frame, mm; default :func:`padding_mm` with ``wrap_tol = 1e-3``
        and the depth map's largest ``|z|``.
    keep_padding : bool
        Return the whole padded pixel grid (the frame centred in it) instead of the frame.
    subpixel_means : bool
        The input holds sub-pixel means (a box-filtered render): the sub-pixel box's transfer
        ``sinc(d fx) sinc(d fy)`` (>= sinc(1/4)^2 = 0.95 in the band at margin 2) is divided
        out, so the sub-pixel size adds no blur. False: the input holds point samples.

    Returns
    -------
    ndarray of float64, shape (H, W)
        Mean irradiance over each pixel's active area. With ``fill_factor = 1`` and
        ``keep_padding`` the incoherent image's energy ``sum * p^2`` equals the input's
        ``sum * d^2`` to round-off.
    """
    arr, dep = _check(field, depth_mm, system, pixel_mm, k, fill_factor)
    d = pixel_mm / k
    h_pix, w_pix = arr.shape[0] // k, arr.shape[1] // k
    zmax = 0.0 if dep is None else float(np.abs(dep).max())
    pad = padding_mm(system, depth_mm=zmax) if pad_mm is None else float(pad_mm)
    if not (math.isfinite(pad) and pad >= 0):
        raise CornersimError(f"padding must be >= 0 mm, got {pad_mm!r}")
    extra = math.ceil(pad / pixel_mm)
    ny, nx = _fast_pixels(h_pix, extra, k), _fast_pixels(w_pix, extra, k)
    oy, ox = (ny - h_pix) // 2, (nx - w_pix) // 2
    big = np.zeros((ny * k, nx * k), dtype=arr.dtype)
    window = (slice(oy * k, (oy + h_pix) * k), slice(ox * k, (ox + w_pix) * k))

    if dep is None:
        slices = [(0.0, None)]
    else:
        m = np.rint(dep / system.depth_step_mm).astype(np.int64)
        slices = [(float(mi) * system.depth_step_mm, m == mi) for mi in np.unique(m)]

    fy = sfft.fftfreq(ny * k, d)[:, None]
    fxr = sfft.rfftfreq(nx * k, d)[None, :]
    if system.coherent:
        fx = sfft.fftfreq(nx * k, d)[None, :]
        fr = np.hypot(fx, fy)
        box = np.sinc(d * fx) * np.sinc(d * fy) if subpixel_means else 1.0
        spec = np.zeros(big.shape, dtype=np.complex128)
        for z, mask in slices:
            big[window] = arr if mask is None else np.where(mask, arr, 0.0)
            spec += sfft.fft2(big) * (coherent_atf(fr, system, z) / box)
        ispec = sfft.rfft2(np.abs(sfft.ifft2(spec)) ** 2)
    else:
        box = np.sinc(d * fxr) * np.sinc(d * fy) if subpixel_means else 1.0
        ispec = np.zeros((ny * k, nx * k // 2 + 1), dtype=np.complex128)
        for z, mask in slices:
            big[window] = arr if mask is None else np.where(mask, arr, 0.0)
            ispec += sfft.rfft2(big) * (otf_grid(fxr, fy, system, z) / box)
    a = pixel_mm * math.sqrt(fill_factor)
    j0 = (k - 1) // 2
    shift = ((k - 1) / 2.0 - j0) * d          # 0 for odd k, d/2 for even k
    ispec *= np.sinc(a * fxr) * np.sinc(a * fy)
    if shift:
        ispec *= np.exp(2j * math.pi * shift * (fxr + fy))
    img = sfft.irfft2(ispec, s=big.shape)[j0::k, j0::k]
    if keep_padding:
        return np.ascontiguousarray(img, dtype=np.float64)
    return np.ascontiguousarray(img[oy:oy + h_pix, ox:ox + w_pix], dtype=np.float64)
