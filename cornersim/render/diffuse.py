"""Diffuse chamfer strips: the closed-form Lambertian term of a camera ray that lands on one.

A chamfer strip with ``chamfer_finish = "diffuse"`` (:class:`solver.cube_corner.CubeCorner`,
docs/cube_corners.md) is a Lambertian surface of albedo ``rho``. Source and camera are
coaxial (the beam travels along -z, the telecentric camera looks along -z), so the camera ray
of an image point is the beam ray that enters there, followed backwards: where the chain
(:mod:`cornersim.render.chain`) loses a beam ray at a bevel, the camera ray of its entry
point sees the strip at that point ``P``, through the same specular path (its Fresnel and
TIR weights ``T_view``, the chain's throughput at the loss). The strip's radiance there is
``rho E(P) / pi``; it leaves the glass through the entrance face (radiance / n^2, the
transmittance is in ``T_view``) and the stop collects it over the solid angle ``pi NA^2``, so
the image level, in units of the source irradiance, is

    V = T_view * rho NA^2 / n^2 * E(P) / E0,

recorded at the entry point (the camera's image point: an identity map, so the cells'
footprints tile the strip's image exactly like the specular ones). ``E(P)`` is the
irradiance of every specular beam order that reaches ``P``: the refracted beam directly, and
after one, two or three back-face reflections. The beam order ``S`` (a face sequence, beam
direction ``d_S`` at the strip) gives

    E_S / E0 = (cos i / cos t) T_in(i) R_S cos(alpha_S) beam(entry of S),

``R_S`` the product of its reflectances, ``alpha_S`` the angle between ``d_S`` and the
bevel's outward normal (orders with ``cos alpha_S <= 0`` run away from the strip), when
``P`` sees the entrance face along ``-d_S`` through exactly those reflections, inside every
constraint (:meth:`visible`). Everything but the visibility is a constant of the pose,
computed here in float64 (:func:`beam_orders`). No sampling: the term is deterministic.

Neglected (docs/renderer.md, "Diffuse chamfer strips", has the bounds): beam orders after an
internal reflection at the entrance face (the ghosts, weight <= R_entrance, 4.1 % at normal
incidence for n = 1.51), light scattered by a strip that reaches a strip again (order
``rho^2`` times the strips' share of the glass's surface) and the strip's own internal
edges (where one order stops lighting it), which are resolved to the last refinement cell
instead of split exactly.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cornersim.render import coatings

#: Bevels of the chamfer strips come first in :attr:`CutGeometry.planes`.
N_BEVELS = 3


@dataclass(frozen=True)
class BeamOrder:
    """One specular beam order that may light a strip (world frame).

    ``faces`` are the chain's back-face indices (1-3) the beam reflects on, in order;
    ``direction`` its unit direction at the strip; ``weights`` its irradiance on each of the
    three strips per unit source irradiance for a uniform beam, ``(cos i / cos t) T_in R_S
    cos(alpha)``, 0 where it runs away from the strip (``cos alpha <= 0``).
    """

    faces: tuple[int, ...]
    direction: NDArray[np.float64]
    weights: tuple[float, float, float]


def strip_constant(n: float, acceptance_deg: float, albedo: float) -> float:
    """``rho NA^2 / n^2``: the strip's level per unit (viewing transmission x irradiance)."""
    from solver.optics.system import na_from_acceptance_deg

    na = na_from_acceptance_deg(acceptance_deg)
    return float(albedo) * na * na / (float(n) ** 2)


def _refract(d: NDArray, n_side: NDArray, eta: float) -> NDArray:
    cos_i = float(np.clip(-d @ n_side, 0.0, 1.0))
    sin2_t = (1.0 - cos_i * cos_i) / (eta * eta)
    cos_t = math.sqrt(max(1.0 - sin2_t, 0.0))
    out = d / eta + (cos_i / eta - cos_t) * n_side
    return out / np.linalg.norm(out)


def beam_orders(planes: list, bevel_normals: NDArray, n: float,
                metal: complex | None, ar: bool) -> list[BeamOrder]:
    """The beam orders that run into each bevel, with their constant weights.

    Parameters
    ----------
    planes : list of (normal, c)
        The glass's face planes, outward unit normals, entrance first
        (:func:`cornersim.render.integrator.grid_of`).
    bevel_normals : ndarray, shape (3, 3)
        The bevels' outward unit normals (world).
    n : float
        Glass index (1 for a hollow corner).
    metal : complex or None
        The back faces' metal index (vacuum-relative), None for uncoated glass (TIR).
    ar : bool
        AR-coated entrance face (no reflection, ``T_in = 1``).

    Returns
    -------
    list of BeamOrder
        The orders (direct, then 1-3 reflections) that run into at least one bevel.
    """
    n_ent = np.asarray(planes[0][0], float)
    down = np.array([0.0, 0.0, -1.0])
    cos_i = float(np.clip(n_ent[2], 0.0, 1.0))
    t_in = 1.0 if ar else 1.0 - float(coatings.fresnel_dielectric(cos_i, n))
    d0 = _refract(down, n_ent, n)
    cos_t = float(-(d0 @ n_ent))
    base = t_in * cos_i / cos_t
    backs = [np.asarray(planes[k][0], float) for k in (1, 2, 3)]
    out: list[BeamOrder] = []
    for m in range(4):
        for seq in itertools.permutations((1, 2, 3), m):
            d, r = d0.copy(), 1.0
            for f in seq:
                nf = backs[f - 1]
                c = float(d @ nf)
                if c <= 0.0:  # the beam runs away from that face: no such order
                    r = 0.0
                    break
                if metal is None:
                    r *= float(coatings.fresnel_dielectric(c, 1.0 / n))
                else:
                    r *= float(coatings.fresnel_conductor(c, metal.real / n, metal.imag / n))
                d = d - 2.0 * c * nf
            if r <= 0.0:
                continue
            cos_a = np.asarray(bevel_normals, float) @ d
            w = tuple(float(base * r * c) if c > 1e-9 else 0.0 for c in cos_a)
            if any(w):
                out.append(BeamOrder(tuple(seq), d, w))
    return out


class DiffuseStrips:
    """The diffuse term in Dr.Jit, for one trace (see the module doc).

    :meth:`lose` is called at every vertex where the chain loses rays (``p0`` the previous
    vertex, ``p1`` this one, ``throughput`` the chain's weight there); :meth:`value` gives,
    after the chain, each cell's level ``V`` (without the cell's area factor) or 0.
    """

    def __init__(self, dr: Any, mi: Any, geo: Any, cut: Any, faces: Any, planes: list,
                 optics: Any) -> None:
        self.dr, self.mi, self.cut, self.faces, self.optics = dr, mi, cut, faces, optics
        bevels = np.array([np.asarray(nk, float) for nk, _ in geo.planes[:N_BEVELS]])
        metal = complex(optics.metal_eta, optics.metal_k) if optics.metal else None
        self.orders = beam_orders(planes, bevels, optics.n, metal, optics.ar)
        self.const = strip_constant(optics.n, optics.acceptance_deg, geo.diffuse_albedo)
        self.k = None  # the bevel each cell's camera ray lands on (N_BEVELS: none)

    def _first(self, p0, p1):
        """The first constraint the segment p0 -> p1 crosses: (index, fraction along it);
        planes by index, cylinders after them; index -1 where none is crossed."""
        dr, mi = self.dr, self.mi
        best_s = dr.full(mi.Float, math.inf, dr.width(p1))
        best_i = dr.full(mi.Int32, -1, dr.width(p1))
        seg = p1 - p0
        for i, (nrm, c) in enumerate(self.cut.planes):
            h0 = c - dr.dot(nrm, p0)
            h1 = c - dr.dot(nrm, p1)
            s = dr.clip(h0 / (h0 - h1), 0.0, 1.0)
            better = (h1 < 0.0) & (s < best_s)
            best_s = dr.select(better, s, best_s)
            best_i = dr.select(better, i, best_i)
        for j, (a, u, r) in enumerate(self.cut.cyl):
            q0 = p0 - a
            q0 = q0 - dr.dot(q0, u) * u
            dq = seg - dr.dot(seg, u) * u
            A = dr.maximum(dr.dot(dq, dq), 1e-30)
            B = dr.dot(q0, dq)
            C = dr.dot(q0, q0) - r * r
            s = dr.clip((-B + dr.sqrt(dr.maximum(B * B - A * C, 0.0))) / A, 0.0, 1.0)
            q1 = q0 + dq
            better = (dr.dot(q1, q1) > r * r) & (s < best_s)
            best_s = dr.select(better, s, best_s)
            best_i = dr.select(better, len(self.cut.planes) + j, best_i)
        return best_i, best_s

    def lose(self, lost, p0, p1, throughput) -> None:
        """Record, for the rays ``lost`` between vertices p0 and p1, whether a bevel took them
        first, where (``P``) and with what viewing weight."""
        dr, mi = self.dr, self.mi
        if self.k is None:
            w = dr.width(p1)
            self.k = dr.full(mi.Int32, N_BEVELS, w)
            self.P = dr.zeros(mi.Vector3f, w)
            self.T = dr.zeros(mi.Float, w)
        i, s = self._first(p0, p1)
        hit = lost & (i >= 0) & (i < N_BEVELS)
        self.k = dr.select(hit, i, self.k)
        self.P = dr.select(hit, p0 + s * (p1 - p0), self.P)
        self.T = dr.select(hit, throughput, self.T)

    def visible(self, P, order: BeamOrder, mask):
        """Where ``P`` sees the entrance face along ``-d_S`` through the order's faces (inside
        every constraint, through the mount's hole); and the beam's profile at its entry."""
        dr, mi, faces, cut = self.dr, self.mi, self.faces, self.cut
        u = mi.Vector3f(*(float(-c) for c in order.direction))
        q = P
        ok = mask
        none = mi.UInt32(99)  # P lies on a bevel, on none of the four planes
        for f in reversed(order.faces):
            t, fh = faces.next_face(q, u, none)
            ok &= (fh == f) & (t < math.inf)
            q = q + dr.select(ok, t, 0.0) * u
            ok = cut.vertex(q, mi.Bool(False), ok, None, None)
            nf = faces.n[f]
            u = u - 2.0 * dr.dot(u, nf) * nf
            none = mi.UInt32(f)
        t, fh = faces.next_face(q, u, none)
        ok &= (fh == 0) & (t < math.inf)
        q = q + dr.select(ok, t, 0.0) * u
        ok = cut.vertex(q, mi.Bool(True), ok, None, None)
        ok = cut.entry(q, mi.Vector3f(0.0, 0.0, -1.0), ok, None, False)
        o = self.optics
        if o.beam_radius > 0:
            r2 = dr.square(q.x - o.beam_x) + dr.square(q.y - o.beam_y)
            beam = dr.exp(-2.0 * r2 / (o.beam_radius ** 2))
        else:
            beam = mi.Float(1.0)
        return ok, beam

    def value(self):
        """Each cell's diffuse level ``V`` (0 where its camera ray lands on no strip)."""
        dr, mi = self.dr, self.mi
        if self.k is None:
            return None
        e = dr.zeros(mi.Float, dr.width(self.T))
        for order in self.orders:
            w = dr.zeros(mi.Float, dr.width(self.T))
            for k, wk in enumerate(order.weights):
                if wk > 0.0:
                    w = dr.select(self.k == k, wk, w)
            ok, beam = self.visible(self.P, order, w > 0.0)
            e += dr.select(ok, w * beam, 0.0)
        return dr.select(self.k < N_BEVELS, self.const * self.T * e, 0.0)
