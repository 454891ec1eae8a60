"""Polarised rendering: the Jones field carried along the specular chain (issue 14).

The chain of :mod:`cornersim.render.chain` knows, for every ray, each hit's face normal and the
directions before and after it. With ``Optics.polarization`` set, the chain also carries the
complex electric field (a world 3-vector, real and imaginary parts as Dr.Jit floats) of two
source states and applies at each interface the polarisation ray-tracing matrix of
docs/polarization.md,

    P = a_s s s^T + a_p p_out p_in^T,    s = d_in x normal / |...|,  p = d x s,

with the complex Fresnel amplitudes of :mod:`solver.polarization.fresnel` (same formulas, same
``exp(-i omega t)`` convention): total internal reflection gives ``|rs| = |rp| = 1`` and its
retardance, a metal ``n + i k`` behind a back face its complex ``rs``, ``rp``, the ideal AR
coating amplitude 1 for s and p (no phase) unless the angle is past the critical angle.
Transmitted amplitudes are *power-normalised* (``sqrt(Re q2 / q1) t``), so ``|E|^2`` is the
ray's power as in the scalar chain (for the primary image the factors cancel and the field is
the Jones reference's). A leaf's value is the intensity behind the return-path elements,
``sum_m |A E_m|^2``: the source's coherency matrix after the outgoing elements,
``O C O^H = sum_m E_m E_m^H`` (its eigenvectors, at most two), and ``A`` the elements coming
back (:func:`cornersim.polarization.reference.path_matrices`, the reference's own matrices).

This runs in the renderer's ordinary (mono) variant: the specular integrator does not use
Mitsuba's BSDFs, so Mitsuba's polarised variants (Stokes vectors and Mueller matrices in
BSDF-local frames) would bring nothing but a second code path for the same geometry. The
Jones field keeps the absolute phases, which a Mueller matrix would drop.

The unpolarised scalar path is untouched: without ``polarization`` the chain's kernel is the
one it always was.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cornersim.errors import CornersimError
from cornersim.polarization.options import (
    Analyzer,
    SourcePolarization,
    WavePlate,
    parse_analyzer,
    parse_polarization,
    parse_waveplate,
)

#: Number of floats in the plugin's ``polarization`` property: two source fields (x, y complex)
#: and the 2 x 2 complex return matrix.
N_CONSTANTS = 16


def options_of(polarization: str | None, analyzer: str | None, waveplate: str | None
               ) -> tuple[SourcePolarization, Analyzer, WavePlate | None] | None:
    """The parsed options, or None when all three are absent (the scalar renderer)."""
    if polarization is None and analyzer is None and waveplate is None:
        return None
    return (parse_polarization(polarization or "unpolarized"),
            parse_analyzer(analyzer or "none"),
            None if waveplate is None else parse_waveplate(waveplate))


def constants(source: SourcePolarization, analyzer: Analyzer, waveplate: WavePlate | None
              ) -> tuple[float, ...]:
    """The :data:`N_CONSTANTS` floats the chain needs: the source fields ``E_m`` (after the
    outgoing elements, ``O C O^H = sum E_m E_m^H``) and the return matrix ``A``.

    Layout: ``E_0x, E_0y, E_1x, E_1y`` then ``A_00, A_01, A_10, A_11``, each as (re, im).
    """
    # Imported here: cornersim.polarization.reference imports cornersim.render's data.
    from cornersim.polarization.reference import path_matrices, source_coherency

    outgoing, returning = path_matrices(analyzer, waveplate)
    K = outgoing @ source_coherency(source) @ outgoing.conj().T
    lam, vec = np.linalg.eigh(0.5 * (K + K.conj().T))
    fields = vec * np.sqrt(np.maximum(lam, 0.0))[None, :]  # columns E_m
    values = [*fields[:, 0], *fields[:, 1], *np.asarray(returning, complex).ravel()]
    return tuple(float(v) for c in values for v in (c.real, c.imag))


def to_property(consts: tuple[float, ...]) -> str:
    """The constants as the plugin's string property (exact: ``repr`` of each float)."""
    return ",".join(repr(float(v)) for v in consts)


def from_property(text: Any) -> tuple[float, ...] | None:
    """Inverse of :func:`to_property`; None for an absent property."""
    if text is None:
        return None
    values = tuple(float(v) for v in str(text).split(","))
    if len(values) != N_CONSTANTS:
        raise CornersimError(
            f"the polarization property needs {N_CONSTANTS} numbers, got {len(values)}")
    return values


class JonesChain:
    """The two source fields along one chain of hits, in Dr.Jit (see the module docstring).

    Parameters
    ----------
    dr, mi : modules
        Dr.Jit and Mitsuba of the current variant.
    consts : tuple of float
        :func:`constants`.
    n : float
        Glass index.
    metal : complex or None
        The back faces' metal index (vacuum-relative), None when uncoated.
    ar : bool
        Ideal AR coating on the entrance face.
    width : int
        Number of lanes (rays).
    """

    def __init__(self, dr: Any, mi: Any, consts: tuple[float, ...], n: float,
                 metal: complex | None, ar: bool, width: int) -> None:
        self.dr, self.mi, self.ar = dr, mi, ar
        c = [dr.opaque(mi.Float, v) for v in consts]
        zero = dr.zeros(mi.Float, width)
        # World field of each source state: (re, im) Vector3f; the beam travels along -z.
        self.fields = [(mi.Vector3f(c[4 * m] + zero, c[4 * m + 2] + zero, zero),
                        mi.Vector3f(c[4 * m + 1] + zero, c[4 * m + 3] + zero, zero))
                       for m in range(2)]
        self.A = [(c[8 + 2 * k], c[9 + 2 * k]) for k in range(4)]
        self.n = dr.opaque(mi.Float, n)
        self.inv_n = dr.opaque(mi.Float, 1.0 / n)
        self.metal = metal
        if metal is not None:
            self.m = (dr.opaque(mi.Float, metal.real), dr.opaque(mi.Float, metal.imag))

    # -- complex helpers on (re, im) pairs of Dr.Jit floats --------------------------------
    @staticmethod
    def _mul(a, b):
        return (a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0])

    def _div(self, a, b):
        inv = 1.0 / self.dr.maximum(b[0] * b[0] + b[1] * b[1], 1e-30)
        return ((a[0] * b[0] + a[1] * b[1]) * inv, (a[1] * b[0] - a[0] * b[1]) * inv)

    def _sqrt(self, z):
        """The root with ``Im >= 0`` (for ``Im z >= 0``), free of cancellation."""
        dr = self.dr
        x, y = z
        r = dr.sqrt(x * x + y * y)
        big = dr.sqrt(dr.maximum(0.5 * (r + dr.abs(x)), 0.0))
        small = y / (2.0 * dr.maximum(big, 1e-30))
        pos = x >= 0.0
        return (dr.select(pos, big, small), dr.select(pos, small, big))

    def _amplitudes(self, cos_i, m):
        """``rs, rp, ts, tp`` (power-normalised t) for relative index ``m`` = (re, im)."""
        dr = self.dr
        m2 = self._mul(m, m)
        sin2 = 1.0 - cos_i * cos_i
        q2 = self._sqrt((m2[0] - sin2, m2[1]))
        q1 = (cos_i, 0.0 * cos_i)
        ds = (q1[0] + q2[0], q2[1])
        m2q1 = (m2[0] * cos_i, m2[1] * cos_i)
        dp = (m2q1[0] + q2[0], m2q1[1] + q2[1])
        rs = self._div((q1[0] - q2[0], -q2[1]), ds)
        rp = self._div((m2q1[0] - q2[0], m2q1[1] - q2[1]), dp)
        flux = dr.sqrt(dr.maximum(q2[0], 0.0) / dr.maximum(cos_i, 1e-30))
        ts = self._div((2.0 * flux * cos_i, 0.0 * cos_i), ds)
        tp = self._div(self._mul((2.0 * flux * cos_i, 0.0 * cos_i), m), dp)
        return rs, rp, ts, tp, q2

    def _s(self, d, nrm):
        dr, mi = self.dr, self.mi
        c = dr.cross(d, nrm)
        alt = dr.cross(d, dr.select(dr.abs(d.x) < 0.9, mi.Vector3f(1.0, 0.0, 0.0),
                                    mi.Vector3f(0.0, 1.0, 0.0)))
        # Normal incidence: s = p, any direction normal to d will do.
        return dr.normalize(dr.select(dr.squared_norm(c) < 1e-12, alt, c))

    def _apply(self, E, s, p_in, p_out, a_s, a_p):
        dr = self.dr
        re, im = E
        cs = self._mul(a_s, (dr.dot(s, re), dr.dot(s, im)))
        cp = self._mul(a_p, (dr.dot(p_in, re), dr.dot(p_in, im)))
        return (s * cs[0] + p_out * cp[0], s * cs[1] + p_out * cp[1])

    def _intensity(self, fields):
        """``sum_m |A (E_m.x, E_m.y)|^2`` of leaf fields."""
        A = self.A
        total = 0.0
        for re, im in fields:
            ex, ey = (re.x, im.x), (re.y, im.y)
            for row in (0, 2):
                a, b = self._mul(A[row], ex), self._mul(A[row + 1], ey)
                fr, fi = a[0] + b[0], a[1] + b[1]
                total = total + fr * fr + fi * fi
        return total

    def _interface(self, d, d_r, d_t, nrm, cos_i, m, is_ent, coated, inside):
        """Leaf intensity and the new internal fields at one hit."""
        dr = self.dr
        rs, rp, ts, tp, q2 = self._amplitudes(cos_i, m)
        zero = 0.0 * cos_i
        if self.ar:
            # The ideal AR coating: no reflection, amplitude 1 in transmission, except past
            # the critical angle (from inside), where TIR keeps its rs, rp.
            tir = q2[0] <= 0.0
            keep_r = ~is_ent | tir if inside else ~is_ent
            rs = (dr.select(keep_r, rs[0], zero), dr.select(keep_r, rs[1], zero))
            rp = (dr.select(keep_r, rp[0], zero), dr.select(keep_r, rp[1], zero))
            one = dr.select(tir, zero, 1.0 + zero)
            ts = (dr.select(is_ent, one, ts[0]), dr.select(is_ent, zero, ts[1]))
            tp = (dr.select(is_ent, one, tp[0]), dr.select(is_ent, zero, tp[1]))
        s = self._s(d, nrm)
        p_in = dr.cross(d, s)
        p_r, p_t = dr.cross(d_r, s), dr.cross(d_t, s)
        refl = [self._apply(E, s, p_in, p_r, rs, rp) for E in self.fields]
        trans = [self._apply(E, s, p_in, p_t, ts, tp) for E in self.fields]
        if coated is not None:  # a metal passes nothing
            trans = [(dr.select(coated, 0.0, re), dr.select(coated, 0.0, im))
                     for re, im in trans]
        return refl, trans

    def enter(self, d, d_r, d_t, nrm, is_ent, coated):
        """The entry hit from air (``nrm`` outward, facing the ray): returns the reflected
        leaf's intensity; the fields become the transmitted ones."""
        dr = self.dr
        cos_i = dr.clip(-dr.dot(d, nrm), 0.0, 1.0)
        m = (self.n + 0.0 * cos_i, 0.0 * cos_i)
        if self.metal is not None:
            m = (dr.select(coated, self.m[0], m[0]), dr.select(coated, self.m[1], m[1]))
        refl, trans = self._interface(d, d_r, d_t, nrm, cos_i, m, is_ent,
                                      coated if self.metal is not None else None, False)
        self.fields = trans
        return self._intensity(refl)

    def hit(self, d, d_r, d_t, nrm, is_ent, coated):
        """A hit from inside (``nrm`` outward): returns the leaving leaf's intensity; the
        fields become the internally reflected ones."""
        dr = self.dr
        cos_i = dr.clip(dr.dot(d, nrm), 0.0, 1.0)
        m = (self.inv_n + 0.0 * cos_i, 0.0 * cos_i)
        if self.metal is not None:
            m = (dr.select(coated, self.m[0] * self.inv_n, m[0]),
                 dr.select(coated, self.m[1] * self.inv_n, m[1]))
        refl, trans = self._interface(d, d_r, d_t, nrm, cos_i, m, is_ent,
                                      coated if self.metal is not None else None, True)
        self.fields = refl
        return self._intensity(trans)
