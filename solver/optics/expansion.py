"""The transfer function as a polynomial in depth: Chebyshev interpolation over a depth range.

The transfer at defocus ``z`` is an entire function of ``z`` (the pupil phase is linear in
``z``), so on a depth range ``[z0, z1]`` it is interpolated by a Chebyshev series in a scaled
variable ``s`` in [-1, 1]:

    T(f, z) ~ sum_{m < M} c_m(f) T_m(s(z)),

which is the Lagrange interpolant at the ``M`` Chebyshev nodes ``s_j = cos(pi (j + 1/2) / M)``
written in the Chebyshev basis. The incoherent OTF is even in ``z`` (a real autocorrelation of
``exp(i W)``), so its variable is ``v = z^2`` (half the degree for a range through focus); the
coherent ATF ``exp(i W(rho, z))`` is not, and uses ``v = z``. ``s = (2 v - v0 - v1) / (v1 - v0)``.

The order ``M`` is the smallest with ``max_f 2 sum_{m >= M} |a_m(f)| <= tol``, where ``a_m`` are
the coefficients of a converged series (9, 17, 33 or 65 terms, until its last two are below
``tol / 100``) on a radial sample of 65 frequencies across the band: the aliasing bound
of Chebyshev interpolation, so ``|T_interp - T| <= tol`` (absolute; ``T(0) = 1``) across the
range. At NA 0.0087, 632.8 nm over +-5.2 mm (``l = 12.1 mm``, ``theta = 20 deg``) and
``tol = 1e-5``: ``M = 4`` incoherent (true error 8.5e-7), ``M = 9`` coherent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import fft as sfft
from scipy.interpolate import CubicSpline

from solver.optics.system import OpticalSystem, OpticsError
from solver.optics.transfer import coherent_atf, otf_incoherent_focus, otf_slice

#: Default absolute tolerance on the interpolated transfer function.
DEFAULT_DEPTH_TOL = 1e-5

_SAMPLE = 65
#: Points of the uniform radial coefficient table of :meth:`DepthExpansion.grid_coefficients`.
_TABLE = 4097
_MAX_TERMS = 65


def _transfer(f: NDArray[np.float64], system: OpticalSystem, z: float) -> NDArray:
    return coherent_atf(f, system, z) if system.coherent else otf_slice(f, system, z)


def _cheb_coefficients(values: NDArray) -> NDArray:
    """Chebyshev coefficients (axis 0) of values at the nodes ``cos(pi (j + 1/2) / n)``."""
    n = values.shape[0]
    a = sfft.dct(values.real, type=2, axis=0) / n
    if np.iscomplexobj(values):
        a = a + 1j * sfft.dct(values.imag, type=2, axis=0) / n
    a[0] *= 0.5
    return a


@dataclass(frozen=True)
class DepthExpansion:
    """``T(f, z) ~ sum_m c_m(f) T_m(s(z))`` on a depth range (see the module docstring).

    Attributes
    ----------
    system : OpticalSystem
    v0, v1 : float
        Range of the interpolation variable (``z^2`` incoherent, ``z`` coherent; mm^2 or mm).
    order : int
        Number of terms ``M`` (= nodes).
    tol : float
        Requested absolute accuracy of the interpolated transfer.
    bound : float
        The aliasing bound ``max_f 2 sum_{m >= M} |a_m(f)|`` achieved (<= tol).
    """

    system: OpticalSystem
    v0: float
    v1: float
    order: int
    tol: float
    bound: float

    def variable(self, z: ArrayLike) -> NDArray[np.float64]:
        """The interpolation variable of depth ``z`` mm: ``z^2`` (incoherent) or ``z``."""
        z = np.asarray(z, dtype=np.float64)
        return z if self.system.coherent else z * z

    def scaled(self, z: ArrayLike, dtype: type = np.float64) -> NDArray:
        """``s(z)`` in [-1, 1] over the range (0 for a single depth)."""
        v = self.variable(z)
        if self.v1 <= self.v0:
            return np.zeros(v.shape, dtype=dtype)
        s = (2.0 * v - (self.v0 + self.v1)) / (self.v1 - self.v0)
        return s.astype(dtype, copy=False)

    def nodes_mm(self) -> NDArray[np.float64]:
        """Depths (mm) of the ``M`` Chebyshev nodes (for the incoherent OTF, ``z >= 0``)."""
        t = np.cos(math.pi * (np.arange(self.order) + 0.5) / self.order)
        v = 0.5 * (self.v0 + self.v1) + 0.5 * (self.v1 - self.v0) * t
        return v if self.system.coherent else np.sqrt(np.maximum(v, 0.0))

    def coefficients(self, f: ArrayLike) -> NDArray:
        """Coefficients ``c_m(f)``, shape ``(M, *f.shape)``, at radial frequency ``f`` cycles/mm.

        The transfer is evaluated at the nodes (:func:`otf_slice` or :func:`coherent_atf`) and
        transformed; real for incoherent light, complex for coherent. One node (``M = 1``)
        returns the transfer at the range's single depth, exactly (in focus: the analytic OTF).
        """
        f = np.asarray(f, dtype=np.float64)
        z = [float(v) for v in self.nodes_mm()] if self.v1 > self.v0 else [self._single()]
        vals = np.stack([_transfer(f, self.system, zj) for zj in z])
        return vals if len(z) == 1 else _cheb_coefficients(vals)

    def grid_coefficients(self, fy: NDArray[np.float64], fx: NDArray[np.float64],
                          z_abs: float, dtype: type = np.float64) -> NDArray:
        """Coefficients ``c_m`` on the 2-D frequency grid ``fy (rows) x fx (columns)``, shape
        ``(M, fy.size, fx.size)``, for the image stage (``fy`` symmetric: ``-b .. b`` over a
        common spacing).

        Incoherent: tabulated once per term on ``w = sqrt(1 - f / fc)`` (the OTF vanishes like
        ``w^3`` at the cutoff ``fc``: smooth in ``w``) at 257 + 16 phi nodes (``phi``: the
        pupil-edge phase at ``z_abs`` mm), spline-interpolated to a uniform table of 4097 and
        looked up linearly, on ``fy >= 0`` and mirrored: error ~2e-8 (in focus the analytic
        OTF is used directly). Coherent: the ATF is analytic and evaluated on the grid.
        """
        system = self.system
        if system.coherent:
            fr = np.hypot(fy[:, None], fx[None, :])
            return self.coefficients(fr).astype(dtype, copy=False)
        fr = np.hypot(fy[fy.size // 2:, None], fx[None, :])
        fc = system.cutoff
        if self.order == 1 and self.v1 == 0.0:
            half = otf_incoherent_focus(fr, system)[None].astype(dtype, copy=False)
        else:
            w = np.linspace(0.0, 1.0, 257 + 16 * int(z_abs * system.edge_phase_per_mm))
            coarse = self.coefficients(fc * (1.0 - w * w))
            table = CubicSpline(w, coarse, axis=1)(np.linspace(0.0, 1.0, _TABLE))
            table[:, 0] = 0.0                      # the cutoff (w = 0): the OTF vanishes
            pos = np.sqrt(np.clip(1.0 - fr / fc, 0.0, 1.0)) * (_TABLE - 1)
            i0 = np.minimum(pos.astype(np.int64), _TABLE - 2)
            t = (pos - i0).astype(dtype)
            tab = table.astype(dtype)
            step = np.diff(tab, axis=1)            # tm[i + 1] - tm[i], looked up once
            half = np.stack([tm[i0] + t * dm[i0] for tm, dm in zip(tab, step, strict=True)])
        return np.concatenate([half[:, :0:-1], half], axis=1)

    def _single(self) -> float:
        return self.v0 if self.system.coherent else math.sqrt(max(self.v0, 0.0))


def depth_expansion(system: OpticalSystem, z_min: float, z_max: float,
                    tol: float = DEFAULT_DEPTH_TOL) -> DepthExpansion:
    """The Chebyshev depth expansion of the system's transfer over ``[z_min, z_max]`` mm.

    Parameters
    ----------
    system : OpticalSystem
    z_min, z_max : float
        Depth range, mm (``z_min <= z_max``).
    tol : float
        Absolute accuracy of the interpolated transfer, in (0, 1).

    Raises
    ------
    OpticsError
        Bad range or tolerance, or more than 65 terms needed (a range far beyond any face).
    """
    if not (math.isfinite(z_min) and math.isfinite(z_max) and z_min <= z_max):
        raise OpticsError(f"depth range must be finite with min <= max, got {z_min!r}, {z_max!r}")
    if not (0.0 < tol < 1.0):
        raise OpticsError(f"depth tolerance must be in (0, 1), got {tol!r}")
    if system.coherent:
        v0, v1 = z_min, z_max
    else:
        v0 = 0.0 if z_min <= 0.0 <= z_max else min(z_min * z_min, z_max * z_max)
        v1 = max(z_min * z_min, z_max * z_max)
    probe = DepthExpansion(system, v0, v1, 1, tol, 0.0)
    if v1 <= v0:
        return probe
    w = np.linspace(0.0, 1.0, _SAMPLE)
    f = (system.cutoff * (1.0 - w * w))
    n = 9
    while True:
        a = DepthExpansion(system, v0, v1, n, tol, 0.0).coefficients(f)
        mags = np.abs(a).max(axis=1)
        if mags[-2:].max() < 0.01 * tol or n >= _MAX_TERMS:
            break
        n = 2 * n - 1
    if mags[-2:].max() >= 0.01 * tol:
        raise OpticsError(f"depth range {z_min:g}..{z_max:g} mm needs more than {_MAX_TERMS} "
                          "interpolation nodes")
    tails = 2.0 * np.cumsum(np.abs(a)[::-1], axis=0)[::-1].max(axis=1)
    for m in range(1, n + 1):
        bound = float(tails[m]) if m < n else 0.0
        if bound <= tol:
            return DepthExpansion(system, v0, v1, m, tol, bound)
    raise AssertionError("unreachable")  # pragma: no cover
