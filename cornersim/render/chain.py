"""The path chain: the Fresnel-weighted chain of specular paths through the glass's faces.

The collimated beam, the orthographic telecentric detector and the smooth glass are all Dirac
deltas, so every beam ray has a single tree of specular paths, followed here exactly, with no
random choice (:func:`trace`):

* Each face hit splits the ray into a reflected and a transmitted branch, weighted by the
  interface's Fresnel reflectance ``R`` and transmittance ``1 - R`` (``R = 1`` under total
  internal reflection, the metal's reflectance on a coated back face, ``R = 0`` on an ideal AR
  coating unless the angle is past the critical angle).
* The cube corner is convex, so of the two branches at a hit exactly one stays inside the glass
  and the other leaves it for good. The tree is therefore a chain: one internal path, with a
  *leaf* (a ray leaving the glass) at every hit, followed for ``1 + 4 * round_trips`` hits.
* A leaf is recorded if it travels within the acceptance half-angle of +z, at the point where
  it leaves the glass.

Every function takes the Dr.Jit and Mitsuba modules (``dr``, ``mi``) of the current variant;
the kernels are vectorised over cells (no Python loop over rays). :func:`collect` brings the
recorded leaves into numpy for :mod:`cornersim.render.splat`.

The parts beside :func:`trace`: :mod:`cornersim.render.faces` (the glass's face planes, the
next hit, refraction) and :mod:`cornersim.render.leaves` (the accepted leaves packed per cell,
and :func:`collect`); their names stay importable from here. The number of leaves the kernel
packs, ``PACKED_LEAVES``, is read in :mod:`cornersim.render.leaves`: set it there.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np

from cornersim.render import coatings
from cornersim.render.faces import INF, Faces, mesh_hit, refract
from cornersim.render.leaves import PACKED_LEAVES, Packed, collect, pack_leaves

__all__ = ["INF", "PACKED_LEAVES", "Faces", "Optics", "Packed", "collect", "mesh_hit",
           "pack_leaves", "refract", "trace"]


@dataclass(frozen=True)
class Optics:
    """What the chain depends on besides the geometry. Angles in degrees, lengths in mm.

    ``n`` is the glass index; ``metal`` whether the back faces are metal-coated, with the
    metal's complex index ``metal_eta + i metal_k`` (vacuum-relative); ``ar`` whether the
    entrance face is AR-coated; ``beam_radius`` the 1/e^2 radius of a Gaussian beam centred on
    (``beam_x``, ``beam_y``), 0 for a uniform beam; ``intersect`` how hits inside the glass are
    found (``"planes"`` or ``"mesh"``, see :mod:`cornersim.render.integrator`); ``slots``
    the hits whose leaves may be recorded (None: all; :mod:`cornersim.render.paths` renders one
    path class at a time with it); ``polarization`` the constants of
    :func:`cornersim.render.polarized.constants` (None: the scalar chain), with which each
    leaf carries the intensity behind the analyser of the Jones field instead of the scalar
    product of Fresnel weights; ``cut`` a real corner's extra constraints
    (:meth:`cornersim.render.cuts.CutGeometry.to_json`; None: the ideal tetrahedron).
    """

    n: float
    metal: bool
    metal_eta: float
    metal_k: float
    ar: bool
    acceptance_deg: float
    round_trips: int
    beam_radius: float
    beam_x: float
    beam_y: float
    intersect: str
    slots: tuple[int, ...] | None = None
    polarization: tuple[float, ...] | None = None
    cut: str | None = None  # a real corner's constraints (cornersim.render.cuts), JSON


def _dr_ops(dr: Any) -> SimpleNamespace:
    """The Dr.Jit functions :mod:`cornersim.render.coatings` needs for its Fresnel formulas."""
    return SimpleNamespace(sqrt=dr.sqrt, select=dr.select, maximum=dr.maximum)


def trace(dr: Any, mi: Any, optics: Optics, scene: Any, grid: dict[str, Any], x: Any, y: Any,
          s: float, sink: list, bound: list | None = None) -> tuple[Any, Any]:
    """Trace beam cells centred at (x, y) of side s (mm, a Python float).

    Every leaf that passes the acceptance is appended to ``sink`` as
    ``(accepted mask, exit x, exit y, power, exit sign)`` (lazy, one entry per slot), then a
    :class:`Packed` entry (evaluated: each cell's first accepted leaves); :func:`collect`
    gathers them and :mod:`cornersim.render.splat` splats them. The power is in units of one
    pixel's full power (``grid["p"]``, mm). The exit sign is +1 where the exit point moves
    with the entry point (translation), -1 where it moves against it (point reflection).

    With ``bound`` (a list), the cells' *boundary lines* are appended to it as
    ``(gx, gy, h, key2)``: the path (face sequence) of the ray at the cell centre ``w``
    stays the same for entry points ``w + delta`` with ``gx dx + gy dy <= h`` as far
    as the nearest of its constraints goes (see :func:`cornersim.render.refine.split_cells`),
    ``key2`` the distance of the nearest other line; for lit cells the constraints up to
    the last accepted leaf. Then the same four of all the constraints of the chain.

    Returns
    -------
    sig_w, sig_bits : Dr.Jit arrays, one entry per cell
        The cells' signature: the summed accepted throughput, and the bit mask of the hits
        (slots) whose leaf was accepted.
    """
    ops = _dr_ops(dr)
    n = dr.opaque(mi.Float, optics.n)
    inv_n = dr.opaque(mi.Float, 1.0 / optics.n)
    metal, ar = optics.metal, optics.ar  # Python flags: one cached kernel per combination
    m_eta = dr.opaque(mi.Float, optics.metal_eta)
    m_k = dr.opaque(mi.Float, optics.metal_k)
    cos_acc = dr.opaque(mi.Float, float(np.cos(np.deg2rad(optics.acceptance_deg))))
    # Mitsuba's spawn_ray offsets the origin along the normal by ~1e-4 of the scene
    # size (1.6 um here), which would move every edge of the image by that much.
    # Stepping along the ray's own direction instead leaves the path unchanged; the
    # step (1e-6 of the scene size) is far above float32 rounding of the hit point.
    step = dr.opaque(mi.Float, 1e-6 * grid["scale"])
    faces = Faces(dr, mi, grid["planes"])
    ent = grid["entrance_normal"]
    n_ent = mi.Vector3f(*(dr.opaque(mi.Float, float(c)) for c in ent))
    cut = strips = None
    if optics.cut is not None:
        from cornersim.render.cuts import CutGeometry, CutKernel

        geo = CutGeometry.from_json(optics.cut)
        cut = CutKernel(dr, mi, geo)
        if geo.diffuse_albedo is not None:  # diffuse chamfer strips (cornersim.render.diffuse)
            from cornersim.render.diffuse import DiffuseStrips

            strips = DiffuseStrips(dr, mi, geo, cut, faces, grid["planes"], optics)

    if optics.beam_radius > 0:
        r2 = dr.square(x - optics.beam_x) + dr.square(y - optics.beam_y)
        beam = dr.exp(-2.0 * r2 / (optics.beam_radius ** 2))
    else:
        beam = mi.Float(1.0)
    # Opaque: one cached kernel for every cell size and pixel pitch.
    power = beam * dr.square(dr.opaque(mi.Float, float(s) / grid["p"]))

    sig_w = dr.zeros(mi.Float, dr.width(x))
    sig_bits = dr.zeros(mi.UInt32, dr.width(x))

    # Jacobian of the hit point with respect to the entry point (two 3-vectors), and
    # the tightest face-edge constraint met so far (see the docstring).
    track = bound is not None
    same_tol = dr.opaque(mi.Float, 1e-6 * grid["scale"])  # mm
    best = [dr.full(mi.Float, INF, dr.width(x)), mi.Float(0.0), mi.Float(0.0),
            mi.Float(0.0), dr.full(mi.Float, INF, dr.width(x))]
    # key (distance to the line in L1-norm units), gx, gy, h, and the key of the
    # nearest *other* line (a cell that two lines cross is subdivided)
    kept = list(best)  # snapshot at the last accepted leaf
    any_acc = dr.zeros(mi.Bool, dr.width(x))
    jac = [mi.Vector3f(1.0, 0.0, 0.0), mi.Vector3f(0.0, 1.0, 0.0)]

    def constrain(mask, p, f, miss=None):
        # The hit on face f must stay inside every other face's plane: g . delta <= h,
        # oriented so that the centre's own path lies on the "<=" side. On a real hit
        # h < 0 is rounding (the line runs through the centre): h = 0. A ray that
        # misses the glass (``miss``) is bounded by the planes it violates, turned
        # round.
        for m in range(4):
            nm, cm = faces.n[m], faces.c[m]
            h = cm - dr.dot(nm, p)
            gx, gy = dr.dot(nm, jac[0]), dr.dot(nm, jac[1])
            if miss is None:
                h = dr.maximum(h, 0.0)
            else:
                out = miss & (h < 0.0)
                mask_m = mask & (~miss | out)
                h, gx, gy = (dr.select(out, -v, v) for v in (h, gx, gy))
                h = dr.maximum(h, 0.0)
            offer((mask if miss is None else mask_m) & (f != m), gx, gy, h)

    def offer(cand, gx, gy, h):
        # One candidate line gx dx + gy dy <= h (h >= 0) where ``cand``: keep the nearest,
        # and the distance of the nearest other one.
        l1 = dr.abs(gx) + dr.abs(gy) + 1e-30
        key = dr.abs(h) / l1
        # The same line met again (the two faces of an edge): not a second line.
        bl1 = dr.abs(best[1]) + dr.abs(best[2]) + 1e-30
        same = ((dr.abs(gx / l1 - best[1] / bl1) + dr.abs(gy / l1 - best[2] / bl1)
                 < 1e-3) & (dr.abs(h / l1 - best[3] / bl1) < same_tol))
        tighter = cand & (key < best[0])
        best[4] = dr.select(tighter & ~same, best[0], best[4])
        best[4] = dr.select(cand & ~tighter & ~same, dr.minimum(key, best[4]),
                            best[4])
        for i, v in enumerate((key, gx, gy, h)):
            best[i] = dr.select(tighter, v, best[i])

    def advance(d_in, f):
        # Moving the entry point moves the hit on plane f by (I - d n^T / n.d) J.
        nf = faces.normal(f)
        for i in range(2):
            jac[i] = jac[i] - d_in * (dr.dot(nf, jac[i]) / dr.dot(nf, d_in))

    def record(slot, mask, throughput, p, d_out, value=None):
        # value: the polarised leaf's intensity (None: the scalar throughput)
        nonlocal sig_w, sig_bits, any_acc
        acc = mask & (d_out.z >= cos_acc) & (throughput > 0)
        if cut is not None:  # a real corner: the leaf must pass the mount's hole
            acc = cut.leaf(acc, p, d_out, jac if track else None, offer)
        if optics.slots is not None and slot not in optics.slots:
            acc = acc & mi.Bool(False)  # another path class: never recorded
        if value is not None:
            throughput = value
        sig_w += dr.select(acc, throughput, 0.0)
        sig_bits |= dr.select(acc, mi.UInt32(1 << slot), mi.UInt32(0))
        sgn = dr.select(jac[0].x < 0.0, -1.0, 1.0) if track else mi.Float(1.0)
        sink.append((acc, p.x, p.y, power * throughput, sgn))
        if track:
            any_acc |= acc
            for i in range(5):
                kept[i] = dr.select(acc, best[i], kept[i])

    ray = mi.Ray3f(mi.Point3f(x, y, dr.opaque(mi.Float, grid["z_top"])),
                   mi.Vector3f(0.0, 0.0, -1.0))
    d = ray.d
    si = scene.ray_intersect(ray, mi.RayFlags.Minimal, True)
    active = si.is_valid()
    nrm = si.n
    pos = si.p
    face = faces.index_of(nrm)
    if track:
        # The entry face of the convex body, analytically (also for rays that miss
        # it: their nearest violated edge is the silhouette they just miss).
        f0, t0 = faces.entry_face(ray.o, ray.d)
        advance(ray.d, f0)
        constrain(mi.Bool(True), ray.o + t0 * ray.d, f0, ~si.is_valid())
    if cut is not None:  # a real corner: the mount, then the entry point's cut and border
        active = cut.entry(ray.o, ray.d, active, offer, track)
        active = cut.vertex(pos, face == 0, active, jac if track else None, offer)
    is_ent = dr.dot(nrm, n_ent) > 0.0
    cos_i = dr.clip(-dr.dot(d, nrm), 0.0, 1.0)
    r_glass = coatings.fresnel_dielectric(cos_i, n, ops)
    if metal:
        coated = ~is_ent
        r_back = coatings.fresnel_conductor(cos_i, m_eta, m_k, ops)
    else:
        coated = mi.Bool(False)
        r_back = r_glass
    r_out = dr.select(is_ent, 0.0 if ar else r_glass, r_back)
    t_out = dr.select(coated, 0.0, 1.0 - r_out)
    d_r = d - 2.0 * dr.dot(d, nrm) * nrm
    pol = None
    if optics.polarization is not None:
        from cornersim.render.polarized import JonesChain

        pol = JonesChain(dr, mi, optics.polarization, optics.n,
                         complex(optics.metal_eta, optics.metal_k) if metal else None,
                         ar, dr.width(x))
        leaf = pol.enter(d, d_r, refract(dr, mi, d, nrm, n), nrm, is_ent, coated)
    record(0, active, r_out, pos, d_r, None if pol is None else leaf)
    throughput = t_out
    d = refract(dr, mi, d, nrm, n)
    active &= t_out > 0.0
    ray = mi.Ray3f(pos + step * d, d)

    for hit in range(1, 1 + 4 * optics.round_trips):
        p_prev = pos
        if optics.intersect == "planes":
            # Inside the convex glass the next face is the nearest plane ahead
            # other than the current one: exact, and no origin offset at all.
            t_a, f_a = faces.next_face(pos, d, face)
            active &= t_a < INF
            pos = pos + t_a * d
            face = f_a
            nrm = faces.normal(face)  # outward
        else:
            pos, nrm, face, active = mesh_hit(dr, mi, scene, faces, ray, pos, d, face,
                                                    active)
        if track:
            advance(d, face)
        if cut is not None:  # a real corner: lost at a wall, bevel or the border
            alive = cut.vertex(pos, face == 0, active, jac if track else None, offer)
            if strips is not None:
                strips.lose(active & ~alive, p_prev, pos, throughput)
            active = alive
        if track:
            constrain(active, pos, face)
        is_ent = dr.dot(nrm, n_ent) > 0.0
        cos_i = dr.clip(dr.dot(d, nrm), 0.0, 1.0)
        r_glass = coatings.fresnel_dielectric(cos_i, inv_n, ops)
        if metal:
            coated = ~is_ent
            r_back = coatings.fresnel_conductor(cos_i, m_eta * inv_n, m_k * inv_n, ops)
        else:
            coated = mi.Bool(False)
            r_back = r_glass
        # An ideal AR coating removes the reflection but cannot stop TIR.
        r_ent = dr.select(r_glass >= 1.0, 1.0, 0.0) if ar else r_glass
        r_in = dr.select(is_ent, r_ent, r_back)
        t_in = dr.select(coated, 0.0, 1.0 - r_in)
        d_exit = refract(dr, mi, d, -nrm, inv_n)
        d_r = d - 2.0 * dr.dot(d, nrm) * nrm
        leaf = None if pol is None else pol.hit(d, d_r, d_exit, nrm, is_ent, coated)
        record(hit, active & (t_in > 0.0), throughput * t_in, pos, d_exit, leaf)
        throughput = throughput * r_in
        active &= r_in > 0.0
        d = d_r
        ray = mi.Ray3f(pos + step * d, d)
    if strips is not None and optics.round_trips > 0:
        # The diffuse strips' leaf, seen at the entry point itself (identity map, sign +1).
        value = strips.value()
        acc = value > 0.0
        if optics.slots is not None and len(sink) not in optics.slots:
            acc = acc & mi.Bool(False)  # a path class: the strips are in none but "rest"
        sig_w += dr.select(acc, value, 0.0)
        sig_bits |= dr.select(acc, mi.UInt32(1 << len(sink)), mi.UInt32(0))
        sink.append((acc, x, y, dr.square(dr.opaque(mi.Float, float(s) / grid["p"])) * value,
                     dr.full(mi.Float, 1.0, dr.width(x))))
        if track:
            any_acc |= acc
            for i in range(5):
                kept[i] = dr.select(acc, best[i], kept[i])
    if track:
        # Lit cells: the constraints up to their last accepted leaf (later ones change
        # no accepted leaf); dark cells: all of them.
        bound.extend(dr.select(any_acc, kept[i], best[i]) for i in (1, 2, 3, 4))
        # All the lines, also those after the last accepted leaf: crossing one of them may
        # make a later leaf accepted (the primary beyond a glint-only cell's hexagon edge,
        # the ghost beyond a primary-only one's), :func:`cornersim.render.refine.last_level`
        # probes the cells that such a line crosses.
        bound.extend(best[i] for i in (1, 2, 3, 4))
    packed = Packed(sig_bits, pack_leaves(dr, mi, sink, track))
    dr.eval(sig_w, sig_bits, *[c for reg in packed.regs for c in reg], *(bound or []))
    sink.append(packed)
    return sig_w, sig_bits
