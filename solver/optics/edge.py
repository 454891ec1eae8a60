"""Edge spread function (ESF): the image of a straight edge, dark (0) to bright plateau (1).

``x`` is the signed distance (mm, object space) from the geometric edge, > 0 on the bright
side. For a transfer function ``T(f)`` along the edge normal (even in ``f``):

    incoherent   ESF(x) = 1/2 + (1/pi) int_0^{2NA/lambda} OTF(f) sin(2 pi f x) / f df
    coherent     E(x)   = 1/2 + (1/pi) int_0^{NA/lambda}  ATF(f) sin(2 pi f x) / f df,
                 ESF(x) = |E(x)|^2  (in focus: E = 1/2 + Si(2 pi NA x / lambda) / pi)

The OTF of the symmetric defocused pupil is real, so the incoherent ESF obeys
``ESF(-x) = 1 - ESF(x)``; the coherent field obeys ``E(-x) = 1 - E(x)``.

Long tails. Integrating by parts, the incoherent ESF approaches its plateau as
``1 - ESF(x) ~ lambda / (pi^3 NA x)`` (from the OTF slope ``-4/pi`` per unit ``v`` at zero
frequency; independent of defocus), with a relative correction of order
``(4 pi NA x / lambda)^(-3/2)``. At NA 0.0087, 632.8 nm that is 0.34 % at 0.7 mm (the
often-quoted ``lambda / (pi^2 NA x)`` is a factor pi too large). The coherent field tends to
``1 - ATF(fc) cos(2 pi fc x) / (2 pi^2 fc x)`` with ``fc = NA / lambda`` (the table's tail
adds the next order in ``1 / x``, see docs/optics.md).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicHermiteSpline
from scipy.special import roots_legendre, sici

from solver.optics.system import OpticalSystem, OpticsError
from solver.optics.transfer import coherent_atf, otf_slice

#: Largest (points x nodes) block evaluated at once.
_BLOCK = 2_000_000


def _nodes(system: OpticalSystem, z: float, x_abs_max: float,
           ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.complex128]]:
    """Frequency nodes (cycles/mm), weights and transfer values for the ESF integrals.

    Incoherent: ``f = fc (1 - w^2)`` with Gauss-Legendre in ``w`` (the OTF vanishes like
    ``w^3`` at the cutoff, so the integrand is smooth). Coherent: Gauss-Legendre in ``f``.
    The node count resolves ``sin(2 pi f x)`` up to ``x_abs_max`` and the defocus phase.
    """
    phi = abs(z) * system.edge_phase_per_mm
    if system.coherent:
        fc = system.pupil_cutoff
        n = 48 + int(math.pi * fc * x_abs_max + 2.0 * phi)
        t, w = roots_legendre(n)
        f = 0.5 * fc * (t + 1.0)
        return f, 0.5 * fc * w, coherent_atf(f, system, z)
    fc = system.cutoff
    n = 48 + int(2.0 * math.pi * fc * x_abs_max + 2.0 * phi)
    t, w = roots_legendre(n)
    u = 0.5 * (t + 1.0)
    f = fc * (1.0 - u * u)
    return f, fc * u * w, otf_slice(f, system, z).astype(np.complex128)


def _field(x: NDArray[np.float64], system: OpticalSystem, z: float,
           ) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """``E(x) = 1/2 + (1/pi) int T sin(2 pi f x)/f df`` and ``E'(x) = 2 int T cos(2 pi f x) df``.

    For incoherent light ``E`` is the ESF itself (T = OTF, real). With a spectrum both are
    the weighted sums over the nodes' monochromatic systems (linear in ``T``; weights sum 1).
    """
    x = np.asarray(x, dtype=np.float64)
    if system.spectrum is not None:
        parts = [(w, _field(x, mono, z)) for w, mono in system.monochromatic()]
        return (sum(w * e for w, (e, _) in parts), sum(w * de for w, (_, de) in parts))
    flat = x.ravel()
    f, wts, tr = _nodes(system, z, float(np.max(np.abs(flat), initial=0.0)))
    tw = tr * wts
    e = np.empty(flat.shape, dtype=np.complex128)
    de = np.empty(flat.shape, dtype=np.complex128)
    step = max(1, _BLOCK // f.size)
    for s in range(0, flat.size, step):
        xs = flat[s:s + step, None]
        arg = 2.0 * math.pi * f[None, :] * xs
        e[s:s + step] = 0.5 + (np.sin(arg) @ (tw / f)) / math.pi   # Gauss nodes: f > 0
        de[s:s + step] = 2.0 * (np.cos(arg) @ tw)
    return e.reshape(x.shape), de.reshape(x.shape)


def esf_exact(x: ArrayLike, system: OpticalSystem, z: float = 0.0) -> NDArray[np.float64]:
    """The ESF at ``x`` mm and defocus ``z`` mm by direct quadrature (reference, not fast).

    The in-focus coherent ESF uses ``scipy.special.sici``; every other case integrates the
    transfer function (Gauss-Legendre, error < 1e-10 for ``|x|`` up to 1e4 lambda/NA).
    """
    x = np.asarray(x, dtype=np.float64)
    if system.coherent and z == 0.0:
        si, _ = sici(2.0 * math.pi * system.pupil_cutoff * x)
        return np.abs(0.5 + si / math.pi) ** 2
    e, _ = _field(x, system, z)
    return np.abs(e) ** 2 if system.coherent else e.real


def lsf_exact(x: ArrayLike, system: OpticalSystem, z: float = 0.0) -> NDArray[np.float64]:
    """``d ESF / dx`` (1/mm) at ``x`` mm and defocus ``z`` mm by direct quadrature."""
    e, de = _field(np.asarray(x, dtype=np.float64), system, z)
    if system.coherent:
        return 2.0 * (np.conj(e) * de).real
    return de.real


class EdgeSpread:
    """Tabulated ESF for edge fits: value, derivative and pixel-integrated value at many ``x``.

    The ESF and its exact derivative are computed by :func:`esf_exact`-style quadrature on
    ``|x| <= x_max`` at spacing ``step`` and joined by a cubic Hermite spline (interpolation
    error ``~ step^4 max|ESF''''| / 384``: 4e-8 incoherent, 7e-8 coherent at the default
    ``lambda / (64 NA)``).
    Beyond ``x_max`` the leading asymptote of the module docstring is used (its error there is
    below 1e-7 at the default ``x_max``). The pixel-integrated ESF is the mean over a centred
    box of width ``pitch * sqrt(fill_factor)`` (the fill factor is an area fraction and the
    active area a centred square), from the spline's exact antiderivative.

    Parameters
    ----------
    system : OpticalSystem
    z : float
        Defocus, mm (> 0 farther from the lens).
    x_max : float, optional
        Half-width of the table, mm; default ``100 lambda / NA + 2 |z| NA`` (the tail starts
        well outside the geometric defocus blur ``|z| NA``).
    step : float, optional
        Table spacing, mm; default ``lambda / (64 NA)``.
    """

    def __init__(self, system: OpticalSystem, z: float = 0.0, x_max: float | None = None,
                 step: float | None = None) -> None:
        if not math.isfinite(z):
            raise OpticsError(f"defocus must be a finite number of mm, got {z!r}")
        lam_na = system.wavelength_mm / system.na
        x_max = 100.0 * lam_na + 2.0 * abs(z) * system.na if x_max is None else float(x_max)
        step = system.band_wavelength_mm / system.na / 64.0 if step is None else float(step)
        if not (math.isfinite(x_max) and x_max > 0 and math.isfinite(step) and 0 < step):
            raise OpticsError(f"table half-width and step must be > 0 mm, got {x_max}, {step}")
        n = int(math.ceil(x_max / step))
        if n > 2_000_000:
            raise OpticsError(f"ESF table too large ({n} points): raise step or lower x_max")
        self.system = system
        self.z = float(z)
        self.x_max = n * step
        xp = np.linspace(0.0, self.x_max, n + 1)
        e, de = _field(xp, system, self.z)
        e_neg = 1.0 - e[:0:-1]            # E(-x) = 1 - E(x); E' is even
        de_neg = de[:0:-1]
        xs = np.concatenate([-xp[:0:-1], xp])
        ee = np.concatenate([e_neg, e])
        dd = np.concatenate([de_neg, de])
        if system.coherent:
            val, der = np.abs(ee) ** 2, 2.0 * (np.conj(ee) * dd).real
        else:
            val, der = ee.real, dd.real
        self._spline = CubicHermiteSpline(xs, val, der)
        self._anti = self._spline.antiderivative()
        # lambda / (pi^3 NA), linear in lambda: the spectrum's mean wavelength.
        self._tail_c = sum(w * mono.wavelength_mm for w, mono in system.monochromatic()
                           ) / (math.pi**3 * system.na)
        if not system.coherent:
            return
        fc = system.pupil_cutoff
        self._atf_edge = complex(coherent_atf(fc, system, self.z))
        # dATF/df at the cutoff: i dW/drho / fc times the ATF there.
        na2 = system.na**2
        dw = -system.wavenumber * self.z * na2 * (1.0 if system.paraxial
                                                  else 1.0 / math.sqrt(1.0 - na2))
        self._atf_edge_slope = 1j * dw / fc * self._atf_edge

    @property
    def tail_constant(self) -> float:
        """``C`` of the incoherent tail ``1 - ESF(x) ~ C / x``: ``lambda / (pi^3 NA)``, mm."""
        return self._tail_c

    def _tail(self, x: NDArray[np.float64]) -> tuple[NDArray, NDArray]:
        """Asymptotic value and derivative for ``|x| > x_max``."""
        ax = np.abs(x)
        if not self.system.coherent:
            val = np.where(x > 0, 1.0 - self._tail_c / ax, self._tail_c / ax)
            return val, self._tail_c / ax**2
        fc = self.system.pupil_cutoff
        y = 2.0 * math.pi * fc * ax
        h, dh = self._atf_edge, self._atf_edge_slope
        # 1 - E(|x|) and E' (even) to second order in 1/y (docs/optics.md).
        d = (h * np.cos(y) / y + (h - fc * dh) * np.sin(y) / y**2) / math.pi
        de = h * np.sin(y) / (math.pi * ax) + dh * np.cos(y) / (2.0 * math.pi**2 * ax**2)
        e = np.where(x > 0, 1.0 - d, d)
        return np.abs(e) ** 2, 2.0 * (np.conj(e) * de).real

    def value(self, x: ArrayLike) -> NDArray[np.float64]:
        """ESF at ``x`` mm (vectorised)."""
        x = np.asarray(x, dtype=np.float64)
        out = self._spline(np.clip(x, -self.x_max, self.x_max))
        far = np.abs(x) > self.x_max
        if far.any():
            out[far] = self._tail(x[far])[0]
        return out

    def derivative(self, x: ArrayLike) -> NDArray[np.float64]:
        """``d ESF / dx`` at ``x`` mm, 1/mm (vectorised)."""
        x = np.asarray(x, dtype=np.float64)
        out = self._spline(np.clip(x, -self.x_max, self.x_max), 1)
        far = np.abs(x) > self.x_max
        if far.any():
            out[far] = self._tail(x[far])[1]
        return out

    def _box(self, pitch: float, fill_factor: float) -> float:
        if not (math.isfinite(pitch) and pitch > 0):
            raise OpticsError(f"pixel pitch must be > 0 mm, got {pitch!r}")
        if not (0.0 < fill_factor <= 1.0):
            raise OpticsError(f"fill factor must be in (0, 1], got {fill_factor!r}")
        return pitch * math.sqrt(fill_factor)

    def pixel(self, x: ArrayLike, pitch: float, fill_factor: float = 1.0) -> NDArray[np.float64]:
        """Mean ESF over a pixel's active width centred at ``x`` mm.

        Parameters
        ----------
        x : array_like
            Pixel-centre distances from the geometric edge, mm.
        pitch : float
            Pixel pitch in object space, mm (> 0).
        fill_factor : float
            Active area fraction in (0, 1]; the active width is ``pitch * sqrt(fill_factor)``.
        """
        a = self._box(pitch, fill_factor)
        x = np.asarray(x, dtype=np.float64)
        out = np.asarray((self._anti(x + 0.5 * a) - self._anti(x - 0.5 * a)) / a)
        far = np.abs(x) + 0.5 * a > self.x_max
        if far.any():
            n = 16 + 8 * int(math.ceil(2.0 * a * self.system.pupil_cutoff))
            t, w = np.polynomial.legendre.leggauss(n)
            pts = x[far][:, None] + 0.5 * a * t[None, :]
            out[far] = 0.5 * (self.value(pts) @ w)
        return out

    def pixel_derivative(self, x: ArrayLike, pitch: float,
                         fill_factor: float = 1.0) -> NDArray[np.float64]:
        """``d pixel(x) / dx`` = ``(ESF(x + a/2) - ESF(x - a/2)) / a``, 1/mm (for edge fits)."""
        a = self._box(pitch, fill_factor)
        x = np.asarray(x, dtype=np.float64)
        return (self.value(x + 0.5 * a) - self.value(x - 0.5 * a)) / a
