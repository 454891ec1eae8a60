"""The deterministic specular integrator: a Python plugin on Mitsuba 3's ray-tracing API.

The collimated beam, the orthographic telecentric detector and the smooth glass are all Dirac
deltas, so every beam ray has a single tree of specular paths. This integrator follows that
tree exactly, with no random choice:

* Each face hit splits the ray into a reflected and a transmitted branch, weighted by the
  interface's Fresnel reflectance ``R`` and transmittance ``1 - R`` (``R = 1`` under total
  internal reflection, the metal's reflectance on a coated back face, ``R = 0`` on an ideal AR
  coating unless the angle is past the critical angle).
* The cube corner is convex, so of the two branches at a hit exactly one stays inside the glass
  and the other leaves it for good (nothing else in the scene can send it back). The tree is
  therefore a chain: one internal path, with a *leaf* (a ray leaving the glass) at every hit.
  The chain is followed for ``1 + 4 * round_trips`` hits (round_trips = 3 includes the
  first ghost, the light that makes three trips to the apex, weight ``T^2 R^2``).
* A leaf is recorded if it travels within the acceptance half-angle of +z (the telecentric
  stop). It is recorded **where it leaves the glass** (the exit point, projected along +z onto
  the detector), not where it entered: the returned image is formed where rays exit.

Pixel integration (box filter, exact area weighting)
----------------------------------------------------
Beam rays start on a stratified grid of square cells aligned with the pixel lattice and
covering the cube corner's silhouette (the scene's bounding box, not only the image window,
since light entering outside the window may leave inside it). Each ray stands for the power of
its cell, ``E(x, y) s^2`` (unit irradiance; a Gaussian profile multiplies it). Its leaves are
splatted as a square *footprint* of the cell's size ``s`` centred on the exit point, with the
exact area overlap of that square with the (up to four) pixels it touches. For the cube corner
this is exact, not an approximation: the map from entry to exit point in the image plane is a
point reflection (``w -> 2 c - w``, primary image and odd ghosts) or a translation (glint and
even passes), both of which carry an axis-aligned square onto an axis-aligned square of the
same size; the cells tile the entrance plane, so their footprints tile the returned image
exactly wherever all of a cell's light takes the same path. Only cells that straddle a
discontinuity (an aperture edge, a TIR boundary, a change in which branches are accepted) are
approximated, and those are refined adaptively:

1. coarse pass: ``nc x nc`` cells per pixel (``spp = nc^2``, default 1), splat, and a per-cell
   signature (accepted throughput and the set of accepted leaves);
2. a cell is flagged if its signature differs from any of its 8 neighbours. Every cell that a
   straight edge crosses is flagged: the edge passes through the interior of the convex hull
   of the 3 x 3 neighbour centres, so it separates two of them, and the cell differs from the
   one on the other side of the edge;
3. fine pass: each flagged cell is replaced (its own leaves dropped) by ``refine^2``
   sub-cells;
4. on the last level every cell is split exactly along the nearest line where its centre
   ray's face sequence changes (tracked through the chain with the hit points' Jacobian),
   the far side traced by a second ray, and both parts splatted as exact polygon images; a
   cell that two lines cross (a vertex) is subdivided 4 x 4 instead (``_last_level``).

Everything is vectorised with Dr.Jit: one kernel per pass, no Python loop over rays.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from cornersim import coatings
from solver.cube_corner import DEFAULT_N

#: Name under which the integrator is registered with Mitsuba.
PLUGIN_NAME = "cornersim_specular"

#: Default acceptance half-angle of the telecentric stop, degrees (see docs/renderer.md).
DEFAULT_ACCEPTANCE_DEG = 0.5
#: Default number of round trips to the apex followed inside the glass.
DEFAULT_ROUND_TRIPS = 3
#: Default sub-division of flagged cells (refine x refine sub-cells).
DEFAULT_REFINE = 2
#: How hits inside the glass are found: "planes" (the nearest of the four face planes ahead,
#: exact) or "mesh" (``scene.ray_intersect`` from an origin stepped along the ray, with the
#: planes where the step overshoots). The entry hit always uses ``scene.ray_intersect``.
DEFAULT_INTERSECT = "planes"
#: Two cell signatures differ when their accepted throughputs differ by more than this.
#: Cells with the same face sequence get bitwise-identical float32 weights, so anything
#: above float32 rounding (1e-7) works; 1e-6 keeps clear of it.
SIGNATURE_TOL = 1e-6
#: Last-level cells that two boundary lines cross (corners) are split into CORNER_SPLIT^2
#: sub-cells, up to CORNER_LEVELS times.
CORNER_SPLIT = 4
CORNER_LEVELS = 2

_CLASSES: dict[str, type] = {}


def _dr_ops(dr: Any) -> SimpleNamespace:
    return SimpleNamespace(sqrt=dr.sqrt, select=dr.select, maximum=dr.maximum)


def register() -> str:
    """Register the integrator with Mitsuba for the current variant; return its plugin name.

    Call after ``mi.set_variant`` with a JIT variant (``llvm_*`` or ``cuda_*``).
    """
    import mitsuba as mi

    variant = mi.variant()
    if variant is None or variant.startswith("scalar"):
        from cornersim.errors import CornersimError

        raise CornersimError(
            f"the specular integrator needs a vectorised variant (llvm_* or cuda_*), "
            f"not {variant}; use --integrator path with scalar variants"
        )
    if variant not in _CLASSES:
        _CLASSES[variant] = _define_class()
        mi.register_integrator(PLUGIN_NAME, lambda props: _CLASSES[mi.variant()](props))
    return PLUGIN_NAME


def _define_class() -> type:
    import drjit as dr
    import mitsuba as mi

    ops = _dr_ops(dr)

    class SpecularIntegrator(mi.SamplingIntegrator):
        """Deterministic Fresnel-splitting integrator for a collimated beam (see module doc).

        Plugin parameters: ``n`` (glass index), ``metal`` (bool: back faces metal-coated),
        ``metal_eta``, ``metal_k`` (the metal's complex index, vacuum-relative), ``ar`` (bool:
        AR-coated entrance face), ``acceptance_deg``, ``round_trips``, ``refine``,
        ``beam_radius`` (1/e^2 radius of a Gaussian beam, mm; 0 = uniform), ``beam_x``,
        ``beam_y`` (beam axis, mm).
        """

        def __init__(self, props: mi.Properties) -> None:
            super().__init__(props)
            self.n = float(props.get("n", DEFAULT_N))
            self.metal = bool(props.get("metal", False))
            self.metal_eta = float(props.get("metal_eta", 0.0))
            self.metal_k = float(props.get("metal_k", 0.0))
            self.ar = bool(props.get("ar", False))
            self.acceptance_deg = float(props.get("acceptance_deg", DEFAULT_ACCEPTANCE_DEG))
            self.round_trips = int(props.get("round_trips", DEFAULT_ROUND_TRIPS))
            self.refine = int(props.get("refine", DEFAULT_REFINE))
            self.beam_radius = float(props.get("beam_radius", 0.0))
            self.beam_x = float(props.get("beam_x", 0.0))
            self.beam_y = float(props.get("beam_y", 0.0))
            self.intersect = str(props.get("intersect", DEFAULT_INTERSECT))
            if self.intersect not in ("planes", "mesh"):
                raise ValueError(f"intersect must be 'planes' or 'mesh', not {self.intersect!r}")
            self.last_stats: dict[str, int] = {}

        def to_string(self) -> str:
            return (f"SpecularIntegrator[n={self.n}, metal={self.metal}, ar={self.ar}, "
                    f"acceptance_deg={self.acceptance_deg}, round_trips={self.round_trips}, "
                    f"refine={self.refine}]")

        # -- the path chain -----------------------------------------------------------------
        def _trace(self, scene, grid, x, y, s, sink, bound=None):
            """Trace beam cells centred at (x, y) of side s (mm, a Python float).

            Every leaf that passes the acceptance is appended to ``sink`` as
            ``(accepted mask, exit x, exit y, power, exit sign)``; :func:`_accumulate` splats
            them. The exit sign is +1 where the exit point moves with the entry point
            (translation), -1 where it moves against it (point reflection).

            With ``bound`` (a list), the cells' *boundary lines* are appended to it as
            ``(gx, gy, h)``: the path (face sequence) of the ray at the cell centre ``w``
            stays the same for entry points ``w + delta`` with ``gx dx + gy dy <= h`` as far
            as the nearest of its constraints goes (see :func:`_split_cells`).
            """
            n = dr.opaque(mi.Float, self.n)
            inv_n = dr.opaque(mi.Float, 1.0 / self.n)
            metal, ar = self.metal, self.ar  # Python flags: one cached kernel per combination
            m_eta = dr.opaque(mi.Float, self.metal_eta)
            m_k = dr.opaque(mi.Float, self.metal_k)
            cos_acc = dr.opaque(mi.Float, float(np.cos(np.deg2rad(self.acceptance_deg))))
            # Mitsuba's spawn_ray offsets the origin along the normal by ~1e-4 of the scene
            # size (1.6 um here), which would move every edge of the image by that much.
            # Stepping along the ray's own direction instead leaves the path unchanged; the
            # step (1e-6 of the scene size) is far above float32 rounding of the hit point.
            step = dr.opaque(mi.Float, 1e-6 * grid["scale"])
            faces = _Faces(dr, mi, grid["planes"])
            ent = grid["entrance_normal"]
            n_ent = mi.Vector3f(*(dr.opaque(mi.Float, float(c)) for c in ent))

            if self.beam_radius > 0:
                r2 = dr.square(x - self.beam_x) + dr.square(y - self.beam_y)
                beam = dr.exp(-2.0 * r2 / (self.beam_radius ** 2))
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
            best = [dr.full(mi.Float, _INF, dr.width(x)), mi.Float(0.0), mi.Float(0.0),
                    mi.Float(0.0), dr.full(mi.Float, _INF, dr.width(x))]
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
                    l1 = dr.abs(gx) + dr.abs(gy) + 1e-30
                    key = dr.abs(h) / l1
                    cand = (mask if miss is None else mask_m) & (f != m)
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

            def record(slot, mask, throughput, p, d_out):
                nonlocal sig_w, sig_bits, any_acc
                acc = mask & (d_out.z >= cos_acc) & (throughput > 0)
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
            record(0, active, r_out, pos, d - 2.0 * dr.dot(d, nrm) * nrm)
            throughput = t_out
            d = _refract(dr, mi, d, nrm, n)
            active &= t_out > 0.0
            ray = mi.Ray3f(pos + step * d, d)

            for hit in range(1, 1 + 4 * self.round_trips):
                if self.intersect == "planes":
                    # Inside the convex glass the next face is the nearest plane ahead
                    # other than the current one: exact, and no origin offset at all.
                    t_a, f_a = faces.next_face(pos, d, face)
                    active &= t_a < _INF
                    pos = pos + t_a * d
                    face = f_a
                    nrm = faces.normal(face)  # outward
                else:
                    pos, nrm, face, active = self._mesh_hit(scene, faces, ray, pos, d, face,
                                                            active)
                if track:
                    advance(d, face)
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
                d_exit = _refract(dr, mi, d, -nrm, inv_n)
                record(hit, active & (t_in > 0.0), throughput * t_in, pos, d_exit)
                throughput = throughput * r_in
                active &= r_in > 0.0
                d = d - 2.0 * dr.dot(d, nrm) * nrm
                ray = mi.Ray3f(pos + step * d, d)
            if track:
                # Lit cells: the constraints up to their last accepted leaf (later ones change
                # no accepted leaf); dark cells: all of them.
                bound.extend(dr.select(any_acc, kept[i], best[i]) for i in (1, 2, 3, 4))
            dr.eval(sig_w, sig_bits, *[a for entry in sink for a in entry], *(bound or []))
            return sig_w, sig_bits

        def _mesh_hit(self, scene, faces, ray, pos, d, face, active):
            """The next hit by ``scene.ray_intersect`` (``intersect = "mesh"``)."""
            si = scene.ray_intersect(ray, mi.RayFlags.Minimal, True, active)
            # The origin was stepped along the ray to clear the face just left. Where the
            # next face is closer than the step (near an edge of the tetrahedron) the stepped
            # origin is already outside the glass and the ray misses; it could also, in
            # principle, find the face it left. Those lanes take the exact next face from the
            # four planes instead, from the un-stepped point.
            t_a, f_a = faces.next_face(pos, d, face)
            f_hit = faces.index_of(si.n)
            exact = ~si.is_valid() | (f_hit == face)
            active &= si.is_valid() | (t_a < _INF)
            pos = dr.select(exact, pos + t_a * d, si.p)
            nrm = dr.select(exact, faces.normal(f_a), si.n)  # outward
            face = dr.select(exact, f_a, f_hit)
            return pos, nrm, face, active

        def _last_level(self, scene, grid, image, xs, ys, size, stats, depth=0):
            """Trace the last level's cells and splat them, each split along its boundary.

            A cell whose centre path's nearest constraint line crosses the cell is split by
            that line: the centre's leaves get the part of the cell on its side, and a second
            ray, traced on the far side, gives the leaves of the other part. Each part is
            splatted as the exact image of its polygon (square cut by a line). A cell that a
            second line also crosses (a corner, seen from either ray) is split into
            ``CORNER_SPLIT^2`` sub-cells instead, ``CORNER_LEVELS`` times at most; after that
            it keeps a sampling error.
            """
            xs_np = np.asarray(xs, dtype=np.float64)
            ys_np = np.asarray(ys, dtype=np.float64)
            bound: list = []
            sink: list = []
            _, b_c = self._trace(scene, grid, xs, ys, size, sink, bound)
            gx, gy, h, key2 = (np.asarray(a, dtype=np.float64) for a in bound)
            lane_a = _collect(dr, mi, sink, np.asarray(b_c), signs=True)
            may_split = depth < CORNER_LEVELS
            l1 = np.abs(gx) + np.abs(gy)
            corner = (key2 < 0.5 * size) & (np.abs(h) < 0.5 * size * l1) & may_split
            h = np.where(corner, _INF, h)  # corners are subdivided, not split
            split, bx, by = _split_cells(gx, gy, h, xs_np, ys_np, size)  # flips gx, gy, h
            gx, gy, h = gx[split], gy[split], h[split]
            if split.size:
                bound_b: list = []
                sink_b: list = []
                _, b_b = self._trace(scene, grid, mi.Float(bx), mi.Float(by), size,
                                     sink_b, bound_b)
                lane_b = _collect(dr, mi, sink_b, np.asarray(b_b), signs=True)
                if may_split:
                    # The far side must be bounded by the same line alone: the far ray's
                    # nearest line, moved to the cell centre, must be the near one turned
                    # round, and no other line of its may come within a cell of it.
                    fx, fy, fh, fk2 = (np.asarray(a, dtype=np.float64) for a in bound_b)
                    fh = fh - fx * (xs_np[split] - bx) - fy * (ys_np[split] - by)
                    fl1 = np.abs(fx) + np.abs(fy) + 1e-300
                    al1 = np.abs(gx) + np.abs(gy)
                    same = ((np.abs(fx / fl1 + gx / al1) + np.abs(fy / fl1 + gy / al1) < 1e-3)
                            & (np.abs(fh / fl1 + h / al1) < 1e-3 * size))
                    crossed = np.abs(fh) < 0.5 * size * fl1
                    bad = (crossed & ~same) | (fk2 < size)
                    corner[split[bad]] = True
            stats[f"last_cells_{depth}"] = int(xs_np.size)
            stats[f"split_cells_{depth}"] = int(split.size)
            # Centre rays: whole cells where no line crosses, the centre's side elsewhere.
            part = np.full(xs_np.size, -1, np.int64)
            part[split] = np.arange(split.size)
            part[corner] = -2
            k = part[lane_a[0]]
            _accumulate(image, grid, lane_a[:4], k == -1, size)
            cut = k >= 0
            kk = k[cut]
            _accumulate_clipped(image, grid, lane_a[1][cut], lane_a[2][cut], lane_a[3][cut],
                                lane_a[4][cut], size, gx[kk], gy[kk], h[kk])
            if split.size:
                # Far rays: the far side of the line, placed as the exit of the cell centre.
                kb = lane_b[0]
                ok = ~corner[split][kb]
                kb, sgn = kb[ok], lane_b[4][ok]
                cx = lane_b[1][ok] + sgn * (xs_np[split][kb] - bx[kb])
                cy = lane_b[2][ok] + sgn * (ys_np[split][kb] - by[kb])
                _accumulate_clipped(image, grid, cx, cy, lane_b[3][ok], sgn, size,
                                    -gx[kb], -gy[kb], -h[kb])
            if corner.any():
                q = CORNER_SPLIT
                eps = ((np.arange(q) + 0.5) / q - 0.5) * size
                shape = (int(corner.sum()), q, q)
                cx = np.broadcast_to(xs_np[corner][:, None, None] + eps[None, None, :],
                                     shape).ravel()
                cy = np.broadcast_to(ys_np[corner][:, None, None] - eps[None, :, None],
                                     shape).ravel()
                self._last_level(scene, grid, image, mi.Float(cx), mi.Float(cy), size / q,
                                 stats, depth + 1)

        # -- rendering ----------------------------------------------------------------------
        def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
            if isinstance(sensor, int):
                sensor = scene.sensors()[sensor]
            grid = _grid_of(mi, scene, sensor)
            nc = int(round(np.sqrt(max(int(spp), 1))))
            if nc * nc != max(int(spp), 1):
                raise ValueError("spp of the specular integrator must be a perfect square")
            W, H, p = grid["W"], grid["H"], grid["p"]
            image = np.zeros(W * H)  # float64 accumulator, summed in a fixed order

            # Level 0: cells of side p / nc aligned with the pixels, over the scene's bbox.
            sc = p / nc
            bx0, bx1, by0, by1 = grid["bbox_xy"]
            i0 = int(np.floor((bx0 - grid["x0"]) / sc)) - 1
            i1 = int(np.ceil((bx1 - grid["x0"]) / sc)) + 1
            j0 = int(np.floor((grid["y_top"] - by1) / sc)) - 1
            j1 = int(np.ceil((grid["y_top"] - by0) / sc)) + 1
            nu, nv = i1 - i0, j1 - j0
            k = dr.arange(mi.UInt32, nu * nv)
            x = grid["x0"] + (mi.Float(k % nu) + (i0 + 0.5)) * sc
            y = grid["y_top"] - (mi.Float(k // nu) + (j0 + 0.5)) * sc
            # Only cells whose ray hits the cube corner need the full path chain.
            # The glass is the intersection of its four half-spaces: a ray down -z meets it
            # where its entry distance (largest over the upward-facing planes) is below its
            # exit distance (smallest over the others). A small margin keeps every cell the
            # mesh might hit; the trace's own ray_intersect decides.
            faces = _Faces(dr, mi, grid["planes"])
            t_in = dr.full(mi.Float, -_INF, nu * nv)
            t_out = dr.full(mi.Float, _INF, nu * nv)
            for nk, ck in zip(faces.n, faces.c, strict=True):
                tk = (nk.x * x + nk.y * y + nk.z * grid["z_top"] - ck) / nk.z
                up = nk.z > 0.0
                t_in = dr.select(up, dr.maximum(t_in, tk), t_in)
                t_out = dr.select(up, t_out, dr.minimum(t_out, tk))
            hit = dr.compress(t_in <= t_out + 1e-5 * grid["scale"])
            xh, yh = dr.gather(mi.Float, x, hit), dr.gather(mi.Float, y, hit)
            sink: list = []
            w_h, b_h = self._trace(scene, grid, xh, yh, sc, sink)
            sig_w = dr.zeros(mi.Float, nu * nv)
            sig_b = dr.zeros(mi.UInt32, nu * nv)
            dr.scatter(sig_w, w_h, hit)
            dr.scatter(sig_b, b_h, hit)
            dr.eval(sig_w, sig_b)
            level = _DenseLevel(np.asarray(sig_w).reshape(nv, nu),
                                np.asarray(sig_b).reshape(nv, nu))
            leaves = _collect(dr, mi, sink, level.b)
            flagged = _flag_cells(level.w, level.b)
            jj, ii = np.nonzero(flagged)
            # A flagged cell is replaced by its sub-cells: its own leaves are dropped.
            keep = ~flagged.ravel()[np.asarray(hit)[leaves[0]]]
            _accumulate(image, grid, leaves, keep, sc)
            stats = {"coarse_cells": nu * nv, "coarse_hits": int(dr.width(hit))}

            # Refinement levels: flagged cells are replaced by q x q sub-cells, recursively.
            size = sc
            factors = _refine_factors(self.refine) or [1]  # refine 1: flagged cells re-traced
            for depth, q in enumerate(factors):
                stats[f"flagged_{depth}"] = int(jj.size)
                if jj.size == 0:
                    break
                cj = (jj[:, None, None] * q + np.arange(q)[None, :, None]).repeat(q, 2)
                ci = (ii[:, None, None] * q + np.arange(q)[None, None, :]).repeat(q, 1)
                size = size / q
                xs, ys = _centres(mi, grid, cj.ravel(), ci.ravel(), j0, i0, sc, size)
                if depth == len(factors) - 1:
                    # Last level: each cell's light is split exactly along its boundary line.
                    self._last_level(scene, grid, image, xs, ys, size, stats)
                    break  # the last level needs no flags
                sink = []
                w_c, b_c = self._trace(scene, grid, xs, ys, size, sink)
                bits = np.asarray(b_c)
                leaves = _collect(dr, mi, sink, bits)
                level = _BlockLevel(jj, ii, q, np.asarray(w_c).reshape(-1, q, q),
                                    bits.reshape(-1, q, q), level)
                flags = level.flags()
                _accumulate(image, grid, leaves, ~flags.ravel()[leaves[0]], size)
                jj, ii = cj[flags], ci[flags]
            self.last_stats = stats
            return mi.TensorXf(image.astype(np.float32), shape=(H, W, 1))

    return SpecularIntegrator



def _collect(dr: Any, mi: Any, sink: list, bits: np.ndarray,
             signs: bool = False) -> tuple[np.ndarray, ...]:
    """Gather the accepted leaves of one trace into numpy, in a fixed order.

    ``bits`` are the traced cells' signature bits (bit ``k`` set where slot ``k`` accepted a
    leaf); slots no cell accepted are skipped without touching the device.

    Returns ``(lane, x, y, power)``: the traced cell (lane) of each leaf, its exit point (mm)
    and its power (in units of one pixel's full power), slot by slot, lanes ascending; with
    ``signs``, also the exit sign of each leaf (see ``_trace``).
    """
    used = int(np.bitwise_or.reduce(bits.ravel())) if bits.size else 0
    parts = []
    for slot, (acc, px, py, value, sgn) in enumerate(sink):
        if not used >> slot & 1:
            continue
        lane = dr.compress(acc)
        cols = [px, py, value] + ([sgn] if signs else [])
        parts.append((np.asarray(lane, dtype=np.int64),
                      *(np.asarray(dr.gather(mi.Float, c, lane), dtype=np.float64)
                        for c in cols)))
    if not parts:
        empty = np.zeros(0)
        return (np.zeros(0, np.int64), empty, empty, empty) + ((empty,) if signs else ())
    return tuple(np.concatenate(c) for c in zip(*parts, strict=True))


def _accumulate(image: np.ndarray, grid: dict[str, Any], leaves: tuple[np.ndarray, ...],
                keep: np.ndarray | None, s: float) -> None:
    """Splat leaves into the float64 ``image``: each spreads its power over the square of side
    ``s`` (mm) centred on its exit point, with the exact area overlap of that square with the
    (up to four) pixels it touches.

    ``np.bincount`` sums its weights sequentially in input order, and the input order is fixed,
    so the result is the same bits on every run, whatever the thread count (atomic adds from
    several threads would not be).
    """
    _, px, py, value = leaves
    if keep is not None:
        px, py, value = px[keep], py[keep], value[keep]
    if value.size == 0:
        return
    p, W, H = grid["p"], grid["W"], grid["H"]
    half = 0.5 * float(s) / p
    gu = (px - grid["x0"]) / p - half  # footprint's low edge, pixel units
    gv = (grid["y_top"] - py) / p - half
    u0, v0 = np.floor(gu), np.floor(gv)
    fu0 = np.minimum((u0 + 1.0 - gu) / (2.0 * half), 1.0)  # >= 0 since u0 <= gu < u0 + 1
    fv0 = np.minimum((v0 + 1.0 - gv) / (2.0 * half), 1.0)
    iu0, iv0 = u0.astype(np.int64), v0.astype(np.int64)
    a0 = value * fv0
    a1 = value - a0  # value * (1 - fv0), never negative
    c00 = a0 * fu0
    c10 = a1 * fu0
    parts = ((0, 0, c00), (1, 0, a0 - c00), (0, 1, c10), (1, 1, a1 - c10))
    inside = (iu0 >= 0) & (iu0 < W - 1) & (iv0 >= 0) & (iv0 < H - 1)
    if not inside.all():  # footprints on the image border: clip them (rare)
        edge = ~inside
        for du, dv, wts in parts:
            iu, iv = iu0[edge] + du, iv0[edge] + dv
            ok = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
            _splat(image, (iv * W + iu)[ok], wts[edge][ok])
        iu0, iv0 = iu0[inside], iv0[inside]
        parts = tuple((du, dv, wts[inside]) for du, dv, wts in parts)
    base = iv0 * W + iu0
    if 4 * base.size < image.size // 8:
        _splat(image, np.concatenate([base + du + W * dv for du, dv, _ in parts]),
               np.concatenate([wts for _, _, wts in parts]))
        return
    # One bincount per corner of the 2 x 2 block, shifted into place: the same sums in the
    # same order on every run, without building 4N-long index arrays.
    n = W * H
    for du, dv, wts in parts:
        shift = du + W * dv
        image[shift:] += np.bincount(base, weights=wts, minlength=n)[:n - shift]


def _splat(image: np.ndarray, idx: np.ndarray, wts: np.ndarray) -> None:
    """``image[idx] += wts`` with repeated indices summed, in input order (deterministic):
    ``np.add.at`` for few values, a full-length ``np.bincount`` for many."""
    if idx.size == 0:
        return
    if idx.size < image.size // 8:
        np.add.at(image, idx, wts)
    else:
        image += np.bincount(idx, weights=wts, minlength=image.size)


_INF = float("inf")


class _Faces:
    """The glass's four face planes ``n_k . x = c_k`` (outward unit normals), in Dr.Jit.

    Face 0 is the entrance face, 1-3 the back faces, as :func:`_grid_of` lists them.
    """

    def __init__(self, dr: Any, mi: Any, planes: list) -> None:
        self.dr = dr
        self.n = [mi.Vector3f(*(dr.opaque(mi.Float, float(c)) for c in nk)) for nk, _ in planes]
        self.c = [dr.opaque(mi.Float, float(ck)) for _, ck in planes]
        self.U = mi.UInt32

    def index_of(self, nrm):
        """The face whose normal is nearest to ``nrm`` (a face normal of a hit)."""
        dr = self.dr
        best, face = dr.dot(nrm, self.n[0]), self.U(0)
        for k in range(1, len(self.n)):
            dk = dr.dot(nrm, self.n[k])
            face = dr.select(dk > best, self.U(k), face)
            best = dr.maximum(dk, best)
        return face

    def normal(self, face):
        dr = self.dr
        out = self.n[0]
        for k in range(1, len(self.n)):
            out = dr.select(face == k, self.n[k], out)
        return out

    def entry_face(self, o, d):
        """Face through which the line ``o + t d`` enters the body's planes (the largest
        entry distance over the planes that face the ray), and that distance."""
        dr = self.dr
        t_best, f_best = dr.full(type(o.x), -_INF, dr.width(o)), self.U(0)
        for k in range(len(self.n)):
            dn = dr.dot(self.n[k], d)
            tk = (self.c[k] - dr.dot(self.n[k], o)) / dn
            better = (dn < 0.0) & (tk > t_best)
            t_best = dr.select(better, tk, t_best)
            f_best = dr.select(better, self.U(k), f_best)
        return f_best, t_best

    def next_face(self, pos, d, face):
        """Distance along ``d`` from ``pos`` (inside or on the glass) to the nearest face plane
        ahead other than ``face``, and that face; ``inf`` where none is ahead."""
        dr = self.dr
        t_best, f_best = dr.full(type(pos.x), _INF, dr.width(pos)), self.U(0)
        for k in range(len(self.n)):
            dn = dr.dot(self.n[k], d)
            tk = dr.maximum((self.c[k] - dr.dot(self.n[k], pos)) / dn, 0.0)
            better = (dn > 0.0) & (face != k) & (tk < t_best)
            t_best = dr.select(better, tk, t_best)
            f_best = dr.select(better, self.U(k), f_best)
        return t_best, f_best


def _split_cells(gx: np.ndarray, gy: np.ndarray, h: np.ndarray, xs: np.ndarray,
                 ys: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells of side ``s`` centred at (xs, ys) that their boundary line crosses, and where to
    trace their far side.

    The line is ``gx dx + gy dy = h`` (entry-plane offsets from the centre, mm); the centre
    is on the side ``<= h`` if ``h >= 0``. ``gx, gy, h`` are flipped in place, for the cells
    returned, so that the centre's side is ``<= h``. The far-side ray starts halfway between
    the line and the cell's farthest corner on that side.

    Returns ``(indices, x, y)``: the split cells and their far-side entry points.
    """
    l1 = np.abs(gx) + np.abs(gy)
    split = np.nonzero((np.abs(h) < 0.5 * s * l1) & (l1 > 0))[0]
    flip = h[split] < 0
    for a in (gx, gy, h):
        a[split[flip]] *= -1.0
    g2 = gx[split] ** 2 + gy[split] ** 2
    # Distances along the unit normal (gx, gy) / |g|: line h / |g|, far corner s l1 / (2 |g|).
    t = 0.5 * (h[split] + 0.5 * s * l1[split]) / g2
    return split, xs[split] + t * gx[split], ys[split] + t * gy[split]


def _halfplane_area(x0, x1, y0, y1, ax, ay, c):
    """Area of ``{ax x + ay y <= c}`` inside the rectangles ``[x0, x1] x [y0, y1]``
    (elementwise; empty rectangles give 0)."""
    swap = np.abs(ay) > np.abs(ax)  # integrate along the axis with the smaller coefficient
    x0, y0 = np.where(swap, y0, x0), np.where(swap, x0, y0)
    x1, y1 = np.where(swap, y1, x1), np.where(swap, x1, y1)
    ax, ay = np.where(swap, ay, ax), np.where(swap, ax, ay)
    w = np.maximum(x1 - x0, 0.0)
    hgt = np.maximum(y1 - y0, 0.0)
    safe = np.where(ax == 0.0, 1.0, ax)
    # Width of the rectangle's row at height y inside the half-plane: clip(a + b y, 0, w).
    pos = ax > 0
    a = np.where(pos, c / safe - x0, x1 - c / safe)
    b = np.where(pos, -ay / safe, ay / safe)
    t0, t1 = a + b * y0, a + b * np.maximum(y1, y0)

    def G(t):  # integral of clip(u, 0, w) du from 0 to t
        u = np.clip(t, 0.0, w)
        return 0.5 * u * u + w * np.maximum(t - w, 0.0)

    dt = t1 - t0
    small = np.abs(dt) <= 1e-9 * np.maximum(w, 1e-300)
    mean = np.where(small, np.clip(0.5 * (t0 + t1), 0.0, w),
                    (G(t1) - G(t0)) / np.where(small, 1.0, dt))
    area = hgt * mean
    # No line (ax = ay = 0): everything or nothing.
    return np.where(ax == 0.0, np.where(c >= 0.0, w * hgt, 0.0), area)


def _accumulate_clipped(image: np.ndarray, grid: dict[str, Any], cx: np.ndarray,
                        cy: np.ndarray, value: np.ndarray, sgn: np.ndarray, s: float,
                        gx: np.ndarray, gy: np.ndarray, h: np.ndarray) -> None:
    """Splat the part ``gx dx + gy dy <= h`` (entry-plane offsets from the cell centre) of
    cells of side ``s`` whose centres exit at (cx, cy), with the exact area overlap of that
    polygon with each pixel. ``value`` is the whole cell's power; ``sgn`` the exit sign (the
    exit offset is ``sgn`` times the entry offset). Sums in a fixed order, like
    :func:`_accumulate`."""
    if value.size == 0:
        return
    p, W, H = grid["p"], grid["W"], grid["H"]
    S = float(s) / p
    cu = (cx - grid["x0"]) / p
    cv = (grid["y_top"] - cy) / p
    # The line in pixel offsets (du, dv) from the footprint centre: x = p du, y = -p dv.
    au, av, hp = sgn * gx, -sgn * gy, h / p
    u0 = np.floor(cu - 0.5 * S)
    v0 = np.floor(cv - 0.5 * S)
    idx, wts = [], []
    for du in (0, 1):
        lo_u = np.maximum(u0 + du, cu - 0.5 * S) - cu
        hi_u = np.minimum(u0 + du + 1.0, cu + 0.5 * S) - cu
        for dv in (0, 1):
            lo_v = np.maximum(v0 + dv, cv - 0.5 * S) - cv
            hi_v = np.minimum(v0 + dv + 1.0, cv + 0.5 * S) - cv
            area = _halfplane_area(lo_u, hi_u, lo_v, hi_v, au, av, hp)
            iu, iv = (u0 + du).astype(np.int64), (v0 + dv).astype(np.int64)
            ok = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H) & (area > 0.0)
            idx.append((iv * W + iu)[ok])
            wts.append((value * area / (S * S))[ok])
    _splat(image, np.concatenate(idx), np.concatenate(wts))


def _refract(dr: Any, mi: Any, d, n_side, eta):
    """Refract unit direction ``d`` at a surface whose normal ``n_side`` faces the incident
    side (``d . n_side < 0``); ``eta = n_transmitted / n_incident``. Past the critical angle
    the result is unused (its branch has zero weight)."""
    cos_i = dr.clip(-dr.dot(d, n_side), 0.0, 1.0)
    inv = 1.0 / eta
    sin2_t = (1.0 - cos_i * cos_i) * inv * inv
    cos_t = dr.sqrt(dr.maximum(1.0 - sin2_t, 0.0))
    return dr.normalize(d * inv + (cos_i * inv - cos_t) * n_side)


def _grid_of(mi: Any, scene: Any, sensor: Any) -> dict[str, Any]:
    """Pixel grid (docs/conventions.md) of an orthographic sensor built by cornersim.scene.

    The sensor's ``to_world`` is ``translate(x_c, y_c, z) @ scale(-W p / 2, W p / 2, -1)``.
    """
    size = sensor.film().crop_size()
    W, H = int(size[0]), int(size[1])
    M = np.array(sensor.world_transform().matrix, dtype=float).reshape(4, 4)
    p = 2.0 * abs(M[1, 1]) / W
    xc, yc = M[0, 3], M[1, 3]
    shapes = [sh for sh in scene.shapes() if not sh.is_emitter()]
    lo = np.min([np.array(sh.bbox().min, float).ravel() for sh in shapes], axis=0)
    hi = np.max([np.array(sh.bbox().max, float).ravel() for sh in shapes], axis=0)
    props: dict[str, Any] = {}
    planes: dict[str, list] = {"cube_entrance": [], "cube_back": []}
    for sh in shapes:
        if sh.id() in planes:
            fp = mi.traverse(sh)
            v = np.array(fp["vertex_positions"], float).reshape(-1, 3)
            for tri in np.array(fp["faces"], np.int64).reshape(-1, 3):
                a, b, c = v[tri]
                nrm = np.cross(b - a, c - a)
                nrm /= np.linalg.norm(nrm)  # outward: the meshes are wound that way
                planes[sh.id()].append((nrm, float(nrm @ (a + b + c)) / 3.0))
    if not planes["cube_entrance"]:
        raise ValueError("the scene has no shape with id 'cube_entrance'")
    props["entrance_normal"] = planes["cube_entrance"][0][0]
    # The four face planes in float64 from the meshes' float32 vertices (entrance first).
    props["planes"] = planes["cube_entrance"] + planes["cube_back"]
    return {
        "W": W, "H": H, "p": float(p), "x0": float(xc - 0.5 * W * p),
        "y_top": float(yc + 0.5 * H * p), "z_top": float(hi[2] + 1.0),
        "scale": float(np.max(hi - lo)),
        "bbox_xy": tuple(float(b) for b in (lo[0], hi[0], lo[1], hi[1])), **props,
    }


def _flag_cells(sig_w: np.ndarray, sig_bits: np.ndarray) -> np.ndarray:
    """Cells whose signature differs from any of their 8 neighbours, shape of the inputs."""
    flags = np.zeros(sig_w.shape, bool)
    rows, cols = sig_w.shape
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = (slice(0, rows - dy), slice(max(0, -dx), cols - max(0, dx)))
        b = (slice(dy, rows), slice(max(0, dx), cols - max(0, -dx)))
        diff = (np.abs(sig_w[a] - sig_w[b]) > SIGNATURE_TOL) | (sig_bits[a] != sig_bits[b])
        flags[a] |= diff
        flags[b] |= diff
    return flags


def _centres(mi: Any, grid: dict, j: np.ndarray, i: np.ndarray, j0: int, i0: int,
             sc: float, side: float):
    """World centres of cells (j, i) of side ``side``, indices local to the level-0 origin."""
    per = round(sc / side)  # cells of this level per level-0 cell
    xs = grid["x0"] + (mi.Float((i + i0 * per).astype(np.float64)) + 0.5) * side
    ys = grid["y_top"] - (mi.Float((j + j0 * per).astype(np.float64)) + 0.5) * side
    return xs, ys


def _refine_factors(refine: int) -> list[int]:
    """Split the total refinement (a power of two) into levels of 4, a 2 (if any) first,
    so that the last, sheared level has q = 4 wherever refine >= 4."""
    r = int(refine)
    if r < 1 or r & (r - 1):
        raise ValueError(f"refine must be a power of two, got {refine}")
    factors = []
    while r % 4 == 0:
        factors.append(4)
        r //= 4
    return ([2] if r == 2 else []) + factors


class _DenseLevel:
    """Cell signatures of the level-0 lattice (every cell present)."""

    def __init__(self, w: np.ndarray, b: np.ndarray) -> None:
        self.w, self.b = w, b

    def lookup(self, j: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = self.w.shape
        ok = (j >= 0) & (j < rows) & (i >= 0) & (i < cols)
        jc, ic = np.clip(j, 0, rows - 1), np.clip(i, 0, cols - 1)
        return np.where(ok, self.w[jc, ic], 0.0), np.where(ok, self.b[jc, ic], 0)


class _BlockLevel:
    """Signatures of one refinement level: q x q children of each flagged parent cell.

    A neighbour that is not in the level lies in an unflagged parent cell, which is uniform,
    so the parent's signature stands for all of it.
    """

    def __init__(self, pj, pi, q: int, w, b, parent) -> None:
        self.q, self.w, self.b, self.parent = q, w, b, parent
        self.pj, self.pi = pj.astype(np.int64), pi.astype(np.int64)
        key = (self.pj << 32) + (self.pi & 0xFFFFFFFF)
        self.order = np.argsort(key, kind="stable")
        self.sorted = key[self.order]

    def _block(self, pj, pi):
        key = (pj.astype(np.int64) << 32) + (pi.astype(np.int64) & 0xFFFFFFFF)
        pos = np.minimum(np.searchsorted(self.sorted, key), self.sorted.size - 1)
        return self.sorted[pos] == key, self.order[pos]

    def lookup(self, j: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        pj, pi = np.floor_divide(j, self.q), np.floor_divide(i, self.q)
        found, idx = self._block(pj, pi)
        pw, pb = self.parent.lookup(pj, pi)
        lj, li = j - pj * self.q, i - pi * self.q
        return (np.where(found, self.w[idx, lj, li], pw), np.where(found, self.b[idx, lj, li], pb))

    def flags(self) -> np.ndarray:
        """Children whose signature differs from any of their 8 neighbours, (n, q, q)."""
        q, n = self.q, self.w.shape[0]
        pw = np.zeros((n, q + 2, q + 2), self.w.dtype)
        pb = np.zeros((n, q + 2, q + 2), self.b.dtype)
        pw[:, 1:-1, 1:-1], pb[:, 1:-1, 1:-1] = self.w, self.b
        dst = {-1: slice(0, 1), 0: slice(1, q + 1), 1: slice(q + 1, q + 2)}
        src = {-1: slice(q - 1, q), 0: slice(0, q), 1: slice(0, 1)}
        for dj in (-1, 0, 1):
            for di in (-1, 0, 1):
                if dj == 0 and di == 0:
                    continue
                found, idx = self._block(self.pj + dj, self.pi + di)
                uw, ub = self.parent.lookup(self.pj + dj, self.pi + di)
                nw = self.w[idx][:, src[dj], src[di]]
                nb = self.b[idx][:, src[dj], src[di]]
                f = found[:, None, None]
                pw[:, dst[dj], dst[di]] = np.where(f, nw, uw[:, None, None])
                pb[:, dst[dj], dst[di]] = np.where(f, nb, ub[:, None, None])
        out = np.zeros((n, q, q), bool)
        for dj in (0, 1, 2):
            for di in (0, 1, 2):
                if dj == 1 and di == 1:
                    continue
                nw, nb = pw[:, dj:dj + q, di:di + q], pb[:, dj:dj + q, di:di + q]
                out |= (np.abs(self.w - nw) > SIGNATURE_TOL) | (self.b != nb)
        return out
