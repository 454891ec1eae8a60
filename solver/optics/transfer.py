"""Transfer functions of a circular stop, in focus and defocused.

Frequencies ``f`` are object-space spatial frequencies, cycles/mm. The pupil coordinate is
``rho = f / (NA / lambda)`` (1 at the stop's edge). Defocus ``z`` (mm, object space) is
positive for a point *farther from the lens* than the focus plane. With numpy's FFT
convention (a field is synthesised as ``sum U(f) exp(+2 pi i f x)``) and time dependence
``exp(-i omega t)``, the field of such a point reaches the focus plane after a forward
propagation by ``z``: the angular spectrum gains ``exp(i k z cos(theta))``, so after removing
the piston the pupil phase is

    W(rho, z) = -k z (1 - sqrt(1 - rho^2 NA^2))          (exact, default)
    W(rho, z) = -k z rho^2 NA^2 / 2                      (paraxial)

which differ by ``k z rho^4 NA^4 / 8`` (7e-6 rad per mm at NA 0.0087, 632.8 nm). The incoherent
OTF is even in ``z``; the sign matters only for coherent light on complex fields.

A system with a ``spectrum`` (incoherent light only) transfers ``sum_i w_i OTF(f; lambda_i)``:
:func:`otf_incoherent_focus`, :func:`otf_slice` and :func:`otf_grid` sum their monochromatic
values over :meth:`OpticalSystem.monochromatic`, each node with its own wavelength (its own
cutoff and defocus phase). :func:`defocus_phase` and :func:`otf_autocorrelation_fft` are
monochromatic and refuse a spectrum.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import fft as sfft
from scipy.interpolate import CubicSpline
from scipy.special import roots_legendre

from solver.optics.system import OpticalSystem, OpticsError


def _spectral(fn, f, system: OpticalSystem, *args):
    """``sum_i w_i fn(f, system_i, *args)`` over the spectrum's monochromatic systems."""
    total = None
    for w, mono in system.monochromatic():
        term = w * fn(f, mono, *args)
        total = term if total is None else total + term
    return total


def _monochromatic_only(system: OpticalSystem, what: str) -> None:
    if system.spectrum is not None:
        raise OpticsError(f"{what} is monochromatic: give a system without a spectrum")

#: Gauss-Legendre nodes across the chord (the phase difference barely varies along it).
_N_CHORD = 12


def _gauss01(n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Legendre nodes and weights on [0, 1]."""
    x, w = roots_legendre(n)
    return 0.5 * (x + 1.0), 0.5 * w


def defocus_phase(rho: ArrayLike, z: float, system: OpticalSystem) -> NDArray[np.float64]:
    """Pupil phase ``W(rho, z)``, rad, of a point at defocus ``z`` mm (see module docstring).

    Parameters
    ----------
    rho : array_like
        Normalised pupil radius (1 = stop edge); values above 1 are allowed (no clipping).
    z : float
        Defocus, mm; > 0 farther from the lens than the focus plane.
    system : OpticalSystem
        Supplies NA, wavelength and the ``paraxial`` flag (no spectrum).
    """
    _monochromatic_only(system, "the defocus phase")
    r2 = np.asarray(rho, dtype=np.float64) ** 2
    if system.paraxial:
        return -system.wavenumber * z * 0.5 * r2 * system.na**2
    s2 = np.minimum(r2 * system.na**2, 1.0)
    # 1 - sqrt(1 - a) written as a / (1 + sqrt(1 - a)): no cancellation at small a.
    return -system.wavenumber * z * s2 / (1.0 + np.sqrt(1.0 - s2))


def coherent_atf(f: ArrayLike, system: OpticalSystem, z: float = 0.0) -> NDArray[np.complex128]:
    """Amplitude transfer function ``circ(rho) exp(i W(rho, z))`` at radial frequency ``f``.

    Parameters
    ----------
    f : array_like
        Radial spatial frequency ``|f|``, cycles/mm.
    system : OpticalSystem
    z : float
        Defocus, mm.
    """
    rho = np.abs(np.asarray(f, dtype=np.float64)) / system.pupil_cutoff
    inside = rho <= 1.0
    out = np.zeros(rho.shape, dtype=np.complex128)
    out[inside] = np.exp(1j * defocus_phase(rho[inside], z, system))
    return out


def otf_incoherent_focus(f: ArrayLike, system: OpticalSystem) -> NDArray[np.float64]:
    """In-focus incoherent OTF (= MTF) of a circular pupil at radial frequency ``f`` cycles/mm.

    ``(2/pi) (acos v - v sqrt(1 - v^2))`` with ``v = f / (2 NA / lambda)``, 0 for ``v >= 1``.
    """
    if system.spectrum is not None:
        return _spectral(otf_incoherent_focus, f, system)
    v = np.minimum(np.abs(np.asarray(f, dtype=np.float64)) / (2.0 * system.pupil_cutoff), 1.0)
    return (2.0 / math.pi) * (np.arccos(v) - v * np.sqrt(1.0 - v * v))


def _edge_phase(system: OpticalSystem, z: float) -> float:
    return abs(z) * system.edge_phase_per_mm


def otf_slice(f: ArrayLike, system: OpticalSystem, z: float = 0.0) -> NDArray[np.float64]:
    """Incoherent OTF at radial frequency ``f`` (cycles/mm) and defocus ``z`` mm, by quadrature.

    The normalised autocorrelation of the defocused pupil at shift ``s = f lambda / NA``
    (pupil radii), along ``(s, 0)``. With ``h = s / 2`` the overlap is the lens
    ``|y| <= sqrt(1 - (|x| + h)^2)``; by the symmetries ``x -> -x`` (conjugation) and
    ``y -> -y`` the OTF is real and equals

        (4 / pi) int_0^{1-h} int_0^{Y(x)} cos(W(rho+) - W(rho-)) dy dx,
        rho+-^2 = (x +- h)^2 + y^2,  Y(x) = sqrt(1 - (x + h)^2).

    For the paraxial phase the phase difference ``-2 phi s x`` does not depend on ``y`` and the
    inner integral is the chord height. The outer variable is ``x = (1 - h)(1 - u^2)``, which
    turns the chord's square-root end into a smooth integrand; both integrals are
    Gauss-Legendre (error < 1e-12 at any defocus, the node count grows with the edge phase).
    ``z == 0`` returns :func:`otf_incoherent_focus` exactly.
    """
    if system.spectrum is not None:
        return _spectral(otf_slice, f, system, z)
    f = np.abs(np.asarray(f, dtype=np.float64))
    if z == 0.0:
        return otf_incoherent_focus(f, system)
    phi = _edge_phase(system, z)
    nu, wu = _gauss01(40 + int(2.0 * phi))
    nt, wt = _gauss01(_N_CHORD)
    flat = f.ravel()
    out = np.zeros(flat.shape)
    h_all = 0.5 * flat / system.pupil_cutoff
    for start in range(0, flat.size, 256):
        h = h_all[start:start + 256, None, None]
        ok = h[:, 0, 0] < 1.0
        big_x = 1.0 - h
        x = big_x * (1.0 - nu[None, :, None] ** 2)
        y_top = np.sqrt(np.maximum(1.0 - (x + h) ** 2, 0.0))
        y = y_top * nt[None, None, :]
        rp = np.sqrt((x + h) ** 2 + y**2)
        rm = np.sqrt((x - h) ** 2 + y**2)
        inner = (np.cos(defocus_phase(rp, z, system) - defocus_phase(rm, z, system))
                 @ wt) * y_top[..., 0]
        val = (4.0 / math.pi) * (inner * (2.0 * big_x[..., 0] * nu[None, :])) @ wu
        out[start:start + 256] = np.where(ok, val, 0.0)
    return out.reshape(f.shape)


def otf_grid(fx: ArrayLike, fy: ArrayLike, system: OpticalSystem,
             z: float = 0.0) -> NDArray[np.float64]:
    """Incoherent OTF on a 2-D frequency grid (cycles/mm), for the image stage.

    The defocused pupil is rotationally symmetric, so ``OTF(fx, fy) = otf_slice(|f|)``. The
    slice is tabulated at ``v = 1 - w^2`` on a uniform ``w`` grid (the OTF is smooth in ``w``:
    it vanishes like ``w^3`` at the cutoff) and interpolated by a cubic spline (error ~1e-9).
    ``z == 0`` evaluates the analytic in-focus OTF directly.
    """
    if system.spectrum is not None:
        total = None
        for w, mono in system.monochromatic():
            term = w * otf_grid(fx, fy, mono, z)
            total = term if total is None else total + term
        return total
    fr = np.hypot(np.asarray(fx, dtype=np.float64), np.asarray(fy, dtype=np.float64))
    if z == 0.0:
        return otf_incoherent_focus(fr, system)
    fc = 2.0 * system.pupil_cutoff
    w = np.linspace(0.0, 1.0, 513 + 32 * int(_edge_phase(system, z)))
    table = otf_slice(fc * (1.0 - w**2), system, z)
    spline = CubicSpline(w, table)
    v = np.minimum(fr / fc, 1.0)
    return np.where(v < 1.0, spline(np.sqrt(1.0 - v)), 0.0)


def otf_autocorrelation_fft(system: OpticalSystem, z: float = 0.0, radius_samples: int = 128,
                            ) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
    """Incoherent OTF by FFT autocorrelation of a sampled defocused pupil (a cross-check).

    The pupil is sampled with ``radius_samples`` samples per pupil radius; each sample holds
    its area coverage of the disc (4 x 4 sub-samples) times ``exp(i W)`` at its centre. The
    autocorrelation ``IFFT(|FFT(P)|^2)`` on a grid of at least ``4 R + 2`` samples (no
    wrap-around) is normalised to 1 at zero shift. The staircase edge of the sampled disc
    leaves an error of order ``1 / (4 R)`` (a coverage error of at most 1/16 on each of the
    ~``2 pi R`` edge samples, relative to the ``pi R^2`` area).

    Returns
    -------
    f : ndarray
        Centred frequency axis, cycles/mm (same on both axes).
    otf : ndarray of complex
        ``otf[iy, ix]`` at ``(f[ix], f[iy])``; real up to round-off for this symmetric pupil.
    """
    _monochromatic_only(system, "the sampled pupil")
    r = int(radius_samples)
    if r < 8:
        raise OpticsError(f"pupil radius must be >= 8 samples, got {radius_samples!r}")
    n = sfft.next_fast_len(4 * r + 2)
    idx = (np.arange(n) - n // 2).astype(np.float64)
    sub = (np.arange(4) + 0.5) / 4.0 - 0.5
    xs = (idx[:, None] + sub[None, :]).ravel() / r
    cover = ((xs[None, :] ** 2 + xs[:, None] ** 2) <= 1.0).astype(np.float64)
    cover = cover.reshape(n, 4, n, 4).mean(axis=(1, 3))
    rho = np.hypot(idx[None, :], idx[:, None]) / r
    pupil = cover * np.exp(1j * defocus_phase(rho, z, system))
    spec = sfft.fft2(pupil)
    auto = sfft.fftshift(sfft.ifft2(spec * np.conj(spec)))
    auto /= auto[n // 2, n // 2]
    return idx / r * system.pupil_cutoff, auto


def optics_transfer(system: OpticalSystem, z: float = 0.0):
    """The transfer callable ``(fx, fy) -> array`` (cycles/mm) of a system at defocus ``z``:
    the OTF for incoherent light (:func:`otf_grid`), the amplitude transfer function for
    coherent light (:func:`coherent_atf`). With a spectrum: the weighted sum of the nodes'
    monochromatic OTFs (each :func:`otf_grid` at its own wavelength)."""
    if system.coherent:
        return lambda fx, fy: coherent_atf(np.hypot(fx, fy), system, z)
    return lambda fx, fy: otf_grid(fx, fy, system, z)
