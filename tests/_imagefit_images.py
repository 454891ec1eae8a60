"""Diffraction-limited test images made independently of :mod:`solver.imagefit`.

Route: exact coverage (solver.raster) on a grid ``FINE`` times finer than the pixels, zero
padded, FFT, multiplied by the analytic transfer of a circular pupil, inverse FFT, binned
``FINE x FINE`` to pixels. Incoherent: the fine coverage already carries the fine box, and a
``FINE x FINE`` bin of fine boxes is the pixel's box, so the binned image is the pixel
integral. Coherent: the fine box is divided out of the field's spectrum (it must not filter
the field), ``|field|^2`` is sampled on the fine grid (its Nyquist frequency is above the
intensity's bandwidth ``2 NA / lambda``), the fine box is applied to the intensity's spectrum
and the result binned.
"""

from __future__ import annotations

import numpy as np
import scipy.fft as sfft

from solver.pixel_grid import PixelGrid
from solver.raster import coverage

WAVELENGTH_MM = 632.8e-6
FINE = 4


def otf_circular(fx, fy, na, wavelength=WAVELENGTH_MM):
    """Incoherent OTF of an aberration-free circular pupil, (2/pi)(acos v - v sqrt(1 - v^2))."""
    v = np.minimum(np.hypot(fx, fy) / (2.0 * na / wavelength), 1.0)
    return (2.0 / np.pi) * (np.arccos(v) - v * np.sqrt(1.0 - v * v))


def atf_circular(fx, fy, na, wavelength=WAVELENGTH_MM):
    """Coherent amplitude transfer of a circular pupil: 1 inside NA / lambda, 0 outside."""
    return (np.hypot(fx, fy) <= na / wavelength).astype(float)


def diffraction_image(vertices, grid: PixelGrid, na: float, coherent: bool = False,
                      fft_size: int = 4096, fine: int = FINE, strips=None):
    """Noise-free unit-level image of a polygon through a circular pupil (independent route).

    ``fft_size`` fine samples make the (periodic) FFT's period; ``fine`` sub-pixels per pixel.
    ``strips``: dark strips ``(normal, offset, half_width)`` taken out of the polygon (a
    chamfered corner's bands, :func:`solver.edge_lines.band_image.coverage_less_strips`).
    """
    W, H, p = grid.width, grid.height, grid.pixel_mm
    pf = p / fine
    fine_args = (W * fine, H * fine, pf, (grid.center_x, grid.center_y))
    if strips:
        from solver.edge_lines.band_image import coverage_less_strips

        cov = coverage_less_strips(vertices, strips, lambda piece: coverage(piece, *fine_args))
    else:
        cov = coverage(vertices, *fine_args)
    n = max(fft_size, sfft.next_fast_len(2 * max(W, H) * fine, real=True))
    buf = np.zeros((n, n))
    buf[:H * fine, :W * fine] = cov
    fx = sfft.rfftfreq(n, pf)[None, :]
    fy = sfft.fftfreq(n, pf)[:, None]
    if coherent:
        box = np.sinc(fx * pf) * np.sinc(fy * pf)
        spec = sfft.rfft2(buf, workers=-1) * atf_circular(fx, fy, na) / box
        field = sfft.irfft2(spec, s=(n, n), workers=-1)  # real: the ATF is symmetric
        inten = sfft.rfft2(field * field, workers=-1) * box
        img = sfft.irfft2(inten, s=(n, n), workers=-1)
    else:
        img = sfft.irfft2(sfft.rfft2(buf, workers=-1) * otf_circular(fx, fy, na), s=(n, n),
                          workers=-1)
    img = img[:H * fine, :W * fine]
    return img.reshape(H, fine, W, fine).mean(axis=(1, 3))


def hexagon(radius_mm: float = 3.0, shift=(0.013, -0.021)):
    """An irregular convex hexagon about ``2 radius`` across (world mm, ccw)."""
    ang = np.deg2rad([5.0, 62.0, 118.0, 183.0, 245.0, 301.0])
    r = radius_mm * np.array([1.0, 0.967, 1.017, 0.983, 1.033, 0.973])
    return np.stack([r * np.cos(ang), r * np.sin(ang)], -1) + np.asarray(shift)


def transfer(na: float, coherent: bool):
    """The pupil's transfer callable and its cutoff (cycles/mm)."""
    if coherent:
        return (lambda fx, fy: atf_circular(fx, fy, na)), na / WAVELENGTH_MM
    return (lambda fx, fy: otf_circular(fx, fy, na)), 2.0 * na / WAVELENGTH_MM
