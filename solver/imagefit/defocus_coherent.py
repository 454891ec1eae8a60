"""Defocus across the tilted entrance face in the polygon model, for coherent light.

The renderer (``cornersim.optics.form_image``) propagates every source point's *field* with
the amplitude transfer ``ATF(f, z) = circ(rho) exp(i W(rho, z))`` of its own depth ``z``
(Chebyshev interpolation in ``z``), then detects ``|E|^2``. The model does as
:mod:`solver.imagefit.defocus` does for incoherent light, on the image side, but on the field
before the square:

    E(x) = sum_m L_m(s(z(x))) E_m(x),      E_m = IFFT[ F_poly(f) ATF(f, z_m) ],
    I(x) = |E(x)|^2   (with the ghost: |E_H + c E_G|^2, c = u + i w, each field blended),

``z_m`` the ``M`` Chebyshev nodes of the region's depth range in the variable ``z`` itself (the
ATF is not even in ``z``; :func:`solver.optics.depth_expansion`, interpolation error below
1e-5 of the transfer) and ``L_m`` the Lagrange weights of the depth at each sample of the
model's field grid (``m`` times finer than the pixels), clipped to the range outside it (the
window's padding: a field there comes from the sources of the nearest edge, not from a
depth extrapolated by a degree ``M - 1`` polynomial). This is the edge spread of the
defocused pupil at the depth of each point of each edge, as a straight edge at depth ``z``
has ``E(x) = 1/2 + (1/pi) int_0^{NA/lambda} ATF(f, z) sin(2 pi f x) / f df``
(:func:`solver.optics.esf_exact`), together with the interference between the edges and
with the ghost.

Source side against image side. The renderer's field at ``x`` sums sources ``x'`` at their
own depths ``z(x') = z_e(x) + (z(x') - z_e(x))`` (``z`` linear, ``|grad z| = tan theta``;
``z_e`` the clipped depth at ``x``). To first order in the depth difference,

    E(x) = [h_{z_e} * U](x) + [dh/dz_{z_e} * (z U)](x) - z_e(x) [dh/dz_{z_e} * U](x),

with ``dATF/dz = i (W / z) ATF`` (``W`` is linear in ``z``) and the moment spectrum
``FT[z U] = z_0 F + (i / 2 pi) g . grad_f F`` (``z_0`` the depth at the frame's origin, ``g``
its gradient there; the directional derivative of the analytic polygon transform by a
central difference of step ``h = 1e-4`` cycles/mm: error ``(2 pi h D)^2 / 6 < 1e-5`` relative
for a polygon of ``D <= 10`` mm, far below the term itself). Each of the three is blended over
the nodes as above. Without the slope terms the images differ by 2e-3 rms at theta = 45 deg,
5 mm from focus (the slowly decaying rim of the coherent kernel sees far-off depths); with
them, tests/test_imagefit_defocus_coherent.py measures what is left against a
strip-by-strip source-side computation.

Line derivatives (the fit's Jacobian only): line ``i`` through the transfer at its edge's
midpoint depth ``z_i`` and its first-order change along the edge,

    dE_i(x) = IFFT[dF_i ATF(z_i)] + (z(x) - z_i) IFFT[dF_i dATF/dz(z_i)],
    dATF/dz = i (W(rho, z) / z) ATF  (W is linear in z),

whose error is second order in the pupil-edge phase change ``0.38 rad/mm * (z - z_i)`` over
the edge (the residuals, and therefore the fitted minimum, use the blended image).
"""

from __future__ import annotations

import numpy as np
import scipy.fft as sfft
from numpy.typing import NDArray

from solver.imagefit.defocus import FaceDefocus
from solver.imagefit.polygon_ft import polygon_ft
from solver.optics import defocus_phase


def pupil_field(spec: NDArray[np.complex128], index: NDArray, shape: tuple[int, int],
                delta2: float) -> NDArray[np.complex128]:
    """The coherent field on the finer grid ``shape`` (Ny, Nx) of spectrum samples ``spec`` at
    the flat grid positions ``index`` (the pupil's frequencies), per unit area ``delta2``
    (the finer grid's cell, mm^2)."""
    Ny, Nx = shape
    buf = np.zeros(Ny * Nx, complex)
    buf[index] = spec
    return sfft.ifft2(buf.reshape(Ny, Nx), workers=-1, overwrite_x=True) / delta2


def band_spectrum(intensity: NDArray[np.float64], index: NDArray,
                  weight: NDArray) -> NDArray[np.complex128]:
    """The spectrum of an intensity on the finer grid at the band's frequencies ``index``
    (flat rfft positions), times ``weight`` (the pixel's transfer and the cell area)."""
    return sfft.rfft2(intensity, workers=-1).ravel()[index] * weight


#: Frequency step (cycles/mm) of the moment spectrum's central difference.
_H_FREQ = 1e-4


class CoherentDefocus:
    """The blended defocused fields of :class:`solver.imagefit.model.OpticalModel` (coherent).

    Parameters
    ----------
    defocus : FaceDefocus
        The pose's face depth (its ``system`` coherent).
    fx, fy : ndarray
        World frequencies (cycles/mm) of the model's field spectrum entries.
    field_index : ndarray of int
        Where each entry lands on the flat ``(Ny, Nx)`` field grid.
    shape : tuple of int
        ``(Ny, Nx)``, the field grid.
    origin : ndarray, shape (2,)
        World position (mm) of field sample ``(0, 0)`` (the window's first pixel centre);
        rows run towards -y.
    step : float
        Field grid spacing, mm (``p / m``).
    z_range : tuple of float
        Depth range (mm) of the nodes: the region's pixel centres' range.
    """

    def __init__(self, defocus: FaceDefocus, fx: NDArray, fy: NDArray,
                 field_index: NDArray, shape: tuple[int, int], origin: NDArray,
                 step: float, z_range: tuple[float, float]) -> None:
        self.defocus = defocus
        self.index = field_index
        self.shape = shape
        sysm = defocus.system
        Ny, Nx = shape
        xs = origin[0] + step * np.arange(Nx)
        ys = origin[1] - step * np.arange(Ny)
        z = np.clip(defocus.depth(xs[None, :], ys[:, None]), *z_range)
        self.nodes, blend = defocus.blend(z)
        self.blend = blend.astype(np.float32)       # (M, Ny, Nx)
        self.z = z
        self.z0 = float(defocus.depth(origin[0], origin[1]))
        gw = defocus.gradient()
        self.g_local = np.array([gw[0], -gw[1]])     # the model's frame: rows down
        rho = np.hypot(fx, fy) / sysm.pupil_cutoff
        self._w1 = 1j * defocus_phase(rho, 1.0, sysm)   # dATF/dz = i (W / z) ATF
        self.node_atf = [defocus.transfer(zm)(fx, fy) for zm in self.nodes]
        self.line_atf = [defocus.transfer(zl)(fx, fy) for zl in defocus.line_depths]

    def _ifft(self, spec: NDArray[np.complex128], delta2: float) -> NDArray[np.complex128]:
        return pupil_field(spec, self.index, self.shape, delta2)

    def moment(self, part, kx: NDArray, ky: NDArray, L: tuple[float, float]
               ) -> NDArray[np.complex128]:
        """``FT[z U]`` of a part ``(local vertices, _)`` (None: zero) at ``(kx/Lx, ky/Ly)``."""
        if part is None:
            return np.zeros(kx.shape, complex)
        loc = part[0]
        fx, fy = kx / L[0], ky / L[1]
        gn = float(np.hypot(*self.g_local))
        F0 = polygon_ft(loc, fx, fy, orientation=-1.0)
        if gn == 0.0:
            return self.z0 * F0
        ex, ey = _H_FREQ * self.g_local / gn
        dF = (polygon_ft(loc, fx + ex, fy + ey, orientation=-1.0)
              - polygon_ft(loc, fx - ex, fy - ey, orientation=-1.0)) * (gn / (2.0 * _H_FREQ))
        return self.z0 * F0 + (0.5j / np.pi) * dF

    def field(self, spec: NDArray[np.complex128], zspec: NDArray[np.complex128],
              delta2: float) -> NDArray[np.complex128]:
        """The blended field of a polygon spectrum ``spec`` and its moment ``zspec``."""
        out = None
        for wm, lm in zip(self.node_atf, self.blend, strict=True):
            dm = self._w1 * wm
            e = self._ifft(spec * wm + zspec * dm, delta2)
            e -= self.z * self._ifft(spec * dm, delta2)
            e *= lm
            out = e if out is None else out + e
        return out

    def line_field(self, dspec: NDArray[np.complex128], line: int,
                   delta2: float) -> NDArray[np.complex128]:
        """The field derivative of a spectrum derivative of line ``line`` (module docstring)."""
        a = dspec * self.line_atf[line]
        zl = float(self.defocus.line_depths[line])
        return self._ifft(a, delta2) + (self.z - zl) * self._ifft(a * self._w1, delta2)

    def intensity_spectra(self, model, angle, offset, spec, dspec, gspec, gdspec, ghost,
                          jac: bool) -> NDArray[np.complex128]:
        """The intensity spectra of :meth:`OpticalModel.unit_image` (coherent, defocused).

        ``I = |E_H + c E_G|^2`` with ``c = u + i w``, ``ghost = (u, w)``; with ``jac`` the
        line derivatives ``2 Re(E* dE)`` and, with a ghost, ``dI/du = 2 Re(E* E_G)`` and
        ``dI/dw = -2 Im(E* E_G)`` follow. Returns the stacked spectra for ``model._fold``.
        """
        delta2 = (model.grid.pixel_mm / model.m) ** 2
        prim, gparts = model._parts(angle, offset)
        zspec = self.moment(prim[0], model.kx, model.ky, model.L)
        c = 0.0
        if gspec is not None:
            u, w = (float(x) for x in (ghost if np.ndim(ghost) else (ghost, 0.0)))
            c = complex(u, w)
            gz = self.moment(gparts[0], model.kx, model.ky, model.L)
            spec, zspec = spec + c * gspec, zspec + c * gz
            if jac:
                dspec = dspec + c * gdspec

        def intensity_spectrum(j):
            return band_spectrum(j, model.int_index, model.int_weight)

        E = self.field(spec, zspec, delta2)
        specs = [intensity_spectrum(np.abs(E) ** 2)]
        if not jac:
            return np.array(specs)
        Ec = np.conj(E)
        for i, ds in enumerate(dspec):
            specs.append(intensity_spectrum(2.0 * np.real(Ec * self.line_field(ds, i // 2,
                                                                              delta2))))
        if gspec is not None:
            EG = self.field(gspec, gz, delta2)
            cross = Ec * EG
            specs.append(intensity_spectrum(2.0 * cross.real))
            specs.append(intensity_spectrum(-2.0 * cross.imag))
        return np.array(specs)
