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
:func:`padding_mm`), the depth interpolation and the float32 round-off of ``precision="single"``.

Defocus: the transfer at depth ``z`` is interpolated in depth at Chebyshev nodes over the
depth map's range (:func:`solver.optics.depth_expansion`), ``T(f, z) ~ sum_m c_m(f) T_m(s(z))``
with ``|error| <= depth_tol`` at every frequency, so the spectrum is
``sum_m c_m(f) FFT[T_m(s(z(x))) I(x)]``: one FFT per term (4 at +-5.2 mm and the defaults)
instead of one per depth slice. For coherent light the same acts on the field before
``|.|^2``. The interpolation error bounds the image error by ``4 depth_tol PSF_0(0) E`` at every
pixel (incoherent; ``PSF_0(0) = pi NA^2 / lambda^2``, ``E`` the image energy).

Only the band ``|f| <= cutoff`` of each FFT is kept: the forward transforms run along x over
the frame's rows only, then along y over the band's columns; the band-limited spectrum is
folded onto the pixel grid (the pixel-centre sampling) and inverted there.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import fft as sfft

from cornersim.errors import CornersimError
from solver.optics import (
    DEFAULT_DEPTH_TOL,
    DepthExpansion,
    OpticalSystem,
    OpticsError,
    depth_expansion,
)
from solver.optics import supersampling_factor as _supersampling_factor

PRECISIONS = ("single", "double")


def supersampling_factor(system: OpticalSystem, pixel_mm: float,
                         margin: float | None = None) -> int:
    """:func:`solver.optics.supersampling_factor` (one rule for the renderer and the solver's
    outline fit), a bad value raised as a :class:`CornersimError`."""
    try:
        return _supersampling_factor(system, pixel_mm, margin)
    except OpticsError as exc:
        raise CornersimError(str(exc)) from None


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
    lam = max(mono.wavelength_mm for _, mono in system.monochromatic())  # the widest PSF
    return lam / (math.pi**2 * system.na * wrap_tol) + 2.0 * abs(depth_mm) * system.na


def _fast_pixels(n_pix: int, extra: int, k: int) -> int:
    """Smallest padded pixel count ``>= n_pix + extra`` whose sub-pixel count is FFT-fast."""
    m = n_pix + extra
    while sfft.next_fast_len(m * k) != m * k:
        m += 1
    return m


def _check(field: ArrayLike, depth: ArrayLike | None, system: OpticalSystem, pixel_mm: float,
           k: int, fill_factor: float, single: bool
           ) -> tuple[NDArray, NDArray | None, tuple[float, float]]:
    if not isinstance(k, int | np.integer) or k < 1:
        raise CornersimError(f"supersampling factor must be an integer >= 1, got {k!r}")
    if not (math.isfinite(pixel_mm) and pixel_mm > 0):
        raise CornersimError(f"pixel pitch must be > 0 mm, got {pixel_mm!r}")
    lam = system.band_wavelength_mm
    if pixel_mm / k > lam / (4.0 * system.na) * (1.0 + 1e-12):
        raise CornersimError(f"sub-pitch {pixel_mm / k:.4g} mm exceeds lambda/(4 NA) = "
                             f"{lam / (4 * system.na):.4g} mm: raise k")
    if not (0.0 < fill_factor <= 1.0):
        raise CornersimError(f"fill factor must be in (0, 1], got {fill_factor!r}")
    arr = np.asarray(field)
    if system.coherent:
        dtype = np.complex64 if single else np.complex128
    else:
        dtype = np.float32 if single else np.float64
    if not system.coherent and np.iscomplexobj(arr):
        raise CornersimError("incoherent illumination needs a real irradiance image")
    arr = arr.astype(dtype, copy=False)
    if arr.ndim != 2 or arr.shape[0] % k or arr.shape[1] % k or arr.size == 0:
        raise CornersimError(f"image shape {arr.shape} is not a 2-D multiple of k = {k}")
    if system.coherent:
        if not np.isfinite(arr).all():
            raise CornersimError("image has non-finite values")
    else:
        lo, hi = float(arr.min()), float(arr.max())    # NaN propagates: one check for both
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise CornersimError("image has non-finite values")
        if lo < 0:
            raise CornersimError("irradiance must be >= 0")
    if depth is None or not system.defocus:
        return arr, None, (0.0, 0.0)
    dep = np.asarray(depth)
    if dep.dtype not in (np.float32, np.float64):
        dep = dep.astype(np.float64)
    if dep.shape != arr.shape:
        raise CornersimError(f"depth map shape {dep.shape} differs from image {arr.shape}")
    span = (float(dep.min()), float(dep.max()))     # NaN propagates: one check for both
    if not (math.isfinite(span[0]) and math.isfinite(span[1])):
        raise CornersimError("depth map has non-finite values")
    return arr, dep, span


#: Rows per block of the x-transforms in :func:`_band_spectrum`.
_ROW_BLOCK = 128
#: FFT threads (``workers``): one; two cost more than they saved (many small calls; docs/optics.md).
_WORKERS = 1


def _band(cut: float, n_pix: int, pixel_mm: float) -> int:
    """Largest DFT index ``q`` with ``q / (n_pix p) <= cut`` (frequency spacing ``1 / (n p)``)."""
    return int(math.floor(cut * n_pix * pixel_mm * (1.0 + 1e-12)))


def _signed(b: int) -> NDArray[np.int64]:
    """DFT indices ``-b .. b`` in ascending order."""
    return np.arange(-b, b + 1)


def _fold_axis(a: NDArray, start: int, n: int, axis: int) -> NDArray:
    """Sum of ``a`` (ascending DFT indices from ``start``, along ``axis``) onto indices mod n."""
    a = np.moveaxis(a, axis, 0)
    off = start % n
    reps = -(-(off + a.shape[0]) // n)
    buf = np.zeros((reps * n, *a.shape[1:]), dtype=a.dtype)
    buf[off:off + a.shape[0]] = a
    return np.moveaxis(buf.reshape(reps, n, *a.shape[1:]).sum(axis=0), 0, axis)


def _pixel_samples(spec: NDArray, by: int, bx: int, ny: int, nx: int, q: int) -> NDArray:
    """Every ``q``-th sample of the real image whose DFT on the ``(ny q, nx q)`` grid is zero
    outside the band box: rows ``-by .. by`` (ascending), columns ``0 .. bx`` (half spectrum).

    Sampling is folding the spectrum onto the ``(ny, nx)`` grid, ``(1 / q^2) sum`` over the
    aliases; the half spectrum, doubled beyond ``fx = 0`` (the analytic signal), gives the real
    image as the real part of the inverse.
    """
    h = spec.copy()
    h[:, 1:] *= 2.0
    g = _fold_axis(_fold_axis(h, -by, ny, 0), 0, nx, 1)
    return sfft.ifft2(g, workers=_WORKERS).real / (q * q)


def lit_box(arr: NDArray) -> tuple[slice, slice] | None:
    """Rows and columns of the bounding box of the non-zero elements of a 2-D array (None:
    all dark)."""
    mag = np.abs(arr) if np.iscomplexobj(arr) else arr      # irradiance is >= 0
    nz_rows = np.flatnonzero(mag.max(axis=1) > 0)
    if nz_rows.size == 0:
        return None
    r0, r1 = int(nz_rows[0]), int(nz_rows[-1]) + 1
    nz_cols = np.flatnonzero(mag[r0:r1].max(axis=0) > 0)
    return slice(r0, r1), slice(int(nz_cols[0]), int(nz_cols[-1]) + 1)


def _band_spectrum(arr: NDArray, s2: NDArray | None, coef: NDArray, order: int,
                   shape: tuple[int, int], rows: NDArray, cols: NDArray,
                   box: tuple[slice, slice] | None = None) -> NDArray:
    """``sum_m c_m(f) FFT[T_m(s) arr]`` on the band box ``rows x cols`` of the padded grid.

    ``s2 = 2 s``. The frame sits at the padded grid's origin (zero padding after it: the
    periodic copies are as far apart as with a centred frame). Only the lit sub-pixels'
    bounding box is transformed, at the origin, zero-padded by the FFTs (``n=``); its offset
    ``(r0, c0)`` is the phase ``exp(-2 pi i (q_y r0 / l_y + q_x c0 / l_x))`` on the sum. Per
    row block (in the cache) the terms ``g_m = T_m(s) arr`` follow the Chebyshev recurrence
    ``g_{m+1} = 2 s g_m - g_{m-1}`` and are transformed along x into the band's columns; then
    each term along y into the band's rows. ``box``: the lit box of ``arr``
    (:func:`lit_box`), with ``s2`` already cut to it; None: found here.
    """
    ly, lx = shape
    dtype = np.complex64 if arr.dtype in (np.float32, np.complex64) else np.complex128
    if box is None:
        box = lit_box(arr)
        if box is not None and s2 is not None:
            s2 = s2[box]
    if box is None:
        return np.zeros((rows.size, cols.size), dtype=dtype)
    r0, c0 = box[0].start, box[1].start
    arr = arr[box]
    h = arr.shape[0]
    real = not np.iscomplexobj(arr)
    xbuf = np.empty((order, h, cols.size), dtype=dtype)  # x-transforms, band columns
    for a in range(0, h, _ROW_BLOCK):
        b = min(a + _ROW_BLOCK, h)
        prev = cur = None
        for m in range(order):
            if m == 0:
                g = arr[a:b]
            elif m == 1:
                g = np.multiply(s2[a:b], cur)
                g *= 0.5
            else:
                g = np.multiply(s2[a:b], cur)
                np.subtract(g, prev, out=g)
            if real:
                xbuf[m, a:b] = sfft.rfft(g, n=lx, axis=1, workers=_WORKERS)[:, :cols.size]
            else:
                xbuf[m, a:b] = sfft.fft(g, n=lx, axis=1, workers=_WORKERS)[:, cols % lx]
            prev, cur = cur, g
    acc = None
    at = rows % ly
    for m in range(order):
        term = sfft.fft(xbuf[m], n=ly, axis=0, workers=_WORKERS)[at]
        term *= coef[m]
        if acc is None:
            acc = term
        else:
            acc += term
    acc *= np.exp(-2j * math.pi * rows * (r0 / ly)).astype(dtype)[:, None]
    acc *= np.exp(-2j * math.pi * cols * (c0 / lx)).astype(dtype)[None, :]
    return acc


def form_image(field: ArrayLike, system: OpticalSystem, pixel_mm: float, k: int,
               depth_mm: ArrayLike | None = None, fill_factor: float = 1.0,
               pad_mm: float | None = None, keep_padding: bool = False,
               subpixel_means: bool = True, depth_tol: float = DEFAULT_DEPTH_TOL,
               precision: str = "single") -> NDArray[np.float64]:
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
        Defocus of each sub-pixel, mm (> 0 farther from the lens), float32 or float64 (the
        pipeline's map is float32: half the memory). Ignored when ``system.defocus`` is
        False; None images everything in focus.
    fill_factor : float
        Active area fraction of a pixel, (0, 1]: a centred square of side ``p sqrt(ff)``.
    pad_mm : float, optional
        Dark margin around the frame, mm; default :func:`padding_mm` with ``wrap_tol = 1e-3``
        and the depth map's largest ``|z|``.
    keep_padding : bool
        Return the whole padded pixel grid (the frame centred in it) instead of the frame.
    subpixel_means : bool
        The input holds sub-pixel means (a box-filtered render): the sub-pixel box's transfer
        ``sinc(d fx) sinc(d fy)`` (>= 0.90 in the band at margin 2) is divided out, so the
        sub-pixel size adds no blur. False: the input holds point samples.
    depth_tol : float
        Absolute accuracy of the depth-interpolated transfer function (default 1e-5): every
        pixel's error is at most ``4 depth_tol PSF_0(0) E`` (module docstring).
    precision : str
        ``'single'`` (float32/complex64 FFTs: round-off ~3e-7 of the image's peak, far below
        any sensor's noise; the pipeline's choice) or ``'double'`` (round-off ~1e-13).
        A system with a ``spectrum`` (incoherent) gives ``sum_i w_i`` of the image through
        each node's monochromatic system, with one padding (the longest node's).

    Returns
    -------
    ndarray of float64, shape (H, W)
        Mean irradiance over each pixel's active area. With ``fill_factor = 1`` and
        ``keep_padding`` the incoherent image's energy ``sum * p^2`` equals the input's
        ``sum * d^2`` to round-off.
    """
    if precision not in PRECISIONS:
        raise CornersimError(f"precision must be one of {', '.join(PRECISIONS)}, "
                             f"got {precision!r}")
    if system.spectrum is not None:
        if pad_mm is None:
            zd = 0.0 if depth_mm is None or not system.defocus else float(
                np.max(np.abs(np.asarray(depth_mm, dtype=np.float64))))
            pad_mm = padding_mm(system, depth_mm=zd)
        total = None
        for w, mono in system.monochromatic():
            term = w * form_image(field, mono, pixel_mm, k, depth_mm, fill_factor, pad_mm,
                                  keep_padding, subpixel_means, depth_tol, precision)
            total = term if total is None else total + term
        return total
    single = precision == "single"
    arr, dep, (zlo, zhi) = _check(field, depth_mm, system, pixel_mm, k, fill_factor, single)
    rtype = np.float32 if single else np.float64
    ctype = np.complex64 if single else np.complex128
    d = pixel_mm / k
    h_pix, w_pix = arr.shape[0] // k, arr.shape[1] // k
    zmax = max(abs(zlo), abs(zhi))
    pad = padding_mm(system, depth_mm=zmax) if pad_mm is None else float(pad_mm)
    if not (math.isfinite(pad) and pad >= 0):
        raise CornersimError(f"padding must be >= 0 mm, got {pad_mm!r}")
    if not (0.0 < depth_tol < 1.0):
        raise CornersimError(f"depth tolerance must be in (0, 1), got {depth_tol!r}")
    extra = math.ceil(pad / pixel_mm)
    ny, nx = _fast_pixels(h_pix, extra, k), _fast_pixels(w_pix, extra, k)
    oy, ox = (ny - h_pix) // 2, (nx - w_pix) // 2
    expansion = depth_expansion(system, zlo, zhi, depth_tol)
    box = lit_box(arr)
    s2 = None if expansion.order == 1 or box is None else _twice_scaled(dep[box], expansion,
                                                                       rtype)
    a = pixel_mm * math.sqrt(fill_factor)
    shift = (k - 1) / 2.0 * d        # the pixel centre, from its first sub-pixel's centre

    def freqs(b: int, n: int) -> NDArray[np.float64]:
        return np.arange(-b, b + 1) / (n * pixel_mm)

    bi_y, bi_x = _band(system.pupil_cutoff * 2.0, ny, pixel_mm), \
        _band(system.pupil_cutoff * 2.0, nx, pixel_mm)
    if not system.coherent:
        rows, cols = _signed(bi_y), np.arange(bi_x + 1)
        fy, fx = rows / (ny * pixel_mm), cols / (nx * pixel_mm)
        coef = expansion.grid_coefficients(fy, fx, zmax, rtype)
        spec = _band_spectrum(arr, s2, coef, expansion.order, (ny * k, nx * k), rows, cols,
                              box)
        q = k
    else:
        bc_y, bc_x = _band(system.pupil_cutoff, ny, pixel_mm), \
            _band(system.pupil_cutoff, nx, pixel_mm)
        fy, fx = freqs(bc_y, ny), freqs(bc_x, nx)
        coef = expansion.grid_coefficients(fy, fx, zmax, ctype)
        fspec = _band_spectrum(arr, s2, coef, expansion.order, (ny * k, nx * k), _signed(bc_y),
                               _signed(bc_x), box)
        fspec *= _axis_factor(fy, d if subpixel_means else 0.0, 0.0, shift)[:, None]
        fspec *= _axis_factor(fx, d if subpixel_means else 0.0, 0.0, shift)[None, :]
        # The field on a grid of pitch p / q fine enough for |E|^2 (band 2 NA / lambda).
        q = int(math.floor(4.0 * max(bc_y / ny, bc_x / nx))) + 1
        big = np.zeros((ny * q, nx * q), dtype=ctype)
        big[np.ix_(_signed(bc_y) % (ny * q), _signed(bc_x) % (nx * q))] = fspec
        efield = sfft.ifft2(big, workers=_WORKERS, overwrite_x=True) * (q * q / (k * k))
        inten = (efield.real ** 2 + efield.imag ** 2).astype(rtype, copy=False)
        full = sfft.rfft2(inten, workers=_WORKERS)
        # |E|^2 holds exactly the indices |q| <= 2 b of the field's band b; n q > 4 b keeps
        # them apart from their aliases on the p / q grid.
        bi_y, bi_x = 2 * bc_y, 2 * bc_x
        rows, cols = _signed(bi_y), np.arange(bi_x + 1)
        spec = full[np.ix_(rows % (ny * q), cols)]
        fy, fx = rows / (ny * pixel_mm), cols / (nx * pixel_mm)
        shift = 0.0
    spec *= _axis_factor(fy, 0.0 if system.coherent or not subpixel_means else d, a,
                         shift)[:, None]
    spec *= _axis_factor(fx, 0.0 if system.coherent or not subpixel_means else d, a,
                         shift)[None, :]
    img = _pixel_samples(spec, bi_y, bi_x, ny, nx, q)
    if keep_padding:
        return np.ascontiguousarray(np.roll(img, (oy, ox), axis=(0, 1)), dtype=np.float64)
    return np.ascontiguousarray(img[:h_pix, :w_pix], dtype=np.float64)


def _twice_scaled(dep: NDArray, expansion: DepthExpansion, rtype: type) -> NDArray:
    """``2 s(z)`` of the depth map, computed in place in the working precision."""
    out = dep.astype(rtype)
    if not expansion.system.coherent:
        np.multiply(out, out, out=out)
    span = expansion.v1 - expansion.v0
    out *= 4.0 / span
    out -= 2.0 * (expansion.v0 + expansion.v1) / span
    return out


def _axis_factor(f: NDArray[np.float64], box: float, aperture: float,
                 shift: float) -> NDArray[np.complex128]:
    """``sinc(aperture f) exp(2 pi i shift f) / sinc(box f)`` along one axis."""
    out = np.exp(2j * math.pi * shift * f)
    if aperture:
        out = out * np.sinc(aperture * f)
    if box:
        out = out / np.sinc(box * f)
    return out
