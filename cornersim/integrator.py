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
   sub-cells.

Everything is vectorised with Dr.Jit: one kernel per pass, no Python loop over rays.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import numpy as np

from cornersim import coatings

#: Name under which the integrator is registered with Mitsuba.
PLUGIN_NAME = "cornersim_specular"

#: Default acceptance half-angle of the telecentric stop, degrees (see docs/renderer.md).
DEFAULT_ACCEPTANCE_DEG = 0.5
#: Default number of round trips to the apex followed inside the glass.
DEFAULT_ROUND_TRIPS = 3
#: Default sub-division of flagged cells (refine x refine sub-cells).
DEFAULT_REFINE = 32
#: Two cell signatures differ when their accepted throughputs differ by more than this.
#: Cells with the same face sequence get bitwise-identical float32 weights, so anything
#: above float32 rounding (1e-7) works; 1e-6 keeps clear of it.
SIGNATURE_TOL = 1e-6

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
            self.n = float(props.get("n", 1.51))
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
            self.last_stats: dict[str, int] = {}

        def to_string(self) -> str:
            return (f"SpecularIntegrator[n={self.n}, metal={self.metal}, ar={self.ar}, "
                    f"acceptance_deg={self.acceptance_deg}, round_trips={self.round_trips}, "
                    f"refine={self.refine}]")

        # -- the path chain -----------------------------------------------------------------
        def _trace(self, scene, grid, x, y, s, sink):
            """Trace beam cells centred at (x, y) of side s (mm).

            Every leaf that passes the acceptance is appended to ``sink`` as
            ``(accepted mask, exit x, exit y, power)``; :func:`_accumulate` splats them.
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
            ent = grid["entrance_normal"]
            n_ent = mi.Vector3f(*(dr.opaque(mi.Float, float(c)) for c in ent))

            if self.beam_radius > 0:
                r2 = dr.square(x - self.beam_x) + dr.square(y - self.beam_y)
                beam = dr.exp(-2.0 * r2 / (self.beam_radius ** 2))
            else:
                beam = mi.Float(1.0)
            power = beam * dr.square(s / grid["p"])  # in units of one pixel's power

            sig_w = dr.zeros(mi.Float, dr.width(x))
            sig_bits = dr.zeros(mi.UInt32, dr.width(x))

            def record(slot, mask, throughput, p, d_out):
                nonlocal sig_w, sig_bits
                acc = mask & (d_out.z >= cos_acc) & (throughput > 0)
                sig_w += dr.select(acc, throughput, 0.0)
                sig_bits |= dr.select(acc, mi.UInt32(1 << slot), mi.UInt32(0))
                sink.append((acc, p.x, p.y, power * throughput))

            ray = mi.Ray3f(mi.Point3f(x, y, grid["z_top"]), mi.Vector3f(0.0, 0.0, -1.0))
            d = ray.d
            si = scene.ray_intersect(ray, mi.RayFlags.Minimal, True)
            active = si.is_valid()
            nrm = si.n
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
            record(0, active, r_out, si.p, d - 2.0 * dr.dot(d, nrm) * nrm)
            throughput = t_out
            d = _refract(dr, mi, d, nrm, n)
            active &= t_out > 0.0
            ray = mi.Ray3f(si.p + step * d, d)

            for hit in range(1, 1 + 4 * self.round_trips):
                si = scene.ray_intersect(ray, mi.RayFlags.Minimal, True, active)
                active &= si.is_valid()
                nrm = si.n  # outward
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
                record(hit, active & (t_in > 0.0), throughput * t_in, si.p, d_exit)
                throughput = throughput * r_in
                active &= r_in > 0.0
                d = d - 2.0 * dr.dot(d, nrm) * nrm
                ray = mi.Ray3f(si.p + step * d, d)
            # One kernel for the whole chain and every leaf it records.
            dr.eval(sig_w, sig_bits, *[a for entry in sink for a in entry])
            return sig_w, sig_bits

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
            first = scene.ray_intersect(
                mi.Ray3f(mi.Point3f(x, y, grid["z_top"]), mi.Vector3f(0.0, 0.0, -1.0)),
                mi.RayFlags.Minimal, True)
            hit = dr.compress(first.is_valid())
            xh, yh = dr.gather(mi.Float, x, hit), dr.gather(mi.Float, y, hit)
            sink: list = []
            w_h, b_h = self._trace(scene, grid, xh, yh, mi.Float(sc), sink)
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
            factors = _refine_factors(self.refine)
            for depth, q in enumerate(factors):
                stats[f"flagged_{depth}"] = int(jj.size)
                if jj.size == 0:
                    break
                cj = (jj[:, None, None] * q + np.arange(q)[None, :, None]).repeat(q, 2)
                ci = (ii[:, None, None] * q + np.arange(q)[None, None, :]).repeat(q, 1)
                size = size / q
                xs, ys = _centres(mi, grid, cj.ravel(), ci.ravel(), j0, i0, sc, size)
                last = depth == len(factors) - 1
                if last:
                    # Last level: shear the q x q sub-cells (n-rooks pattern) so that their
                    # q^2 centres have distinct x and distinct y; an edge parallel to the
                    # lattice is then resolved to size / q, not size. Each row's (column's)
                    # shifts sum to zero, so a fully lit block still deposits its exact area
                    # on either side of any pixel boundary that crosses it.
                    eps = (np.arange(q) - 0.5 * (q - 1)) / q
                    sx = np.broadcast_to(eps[None, :, None], cj.shape).ravel()  # by row
                    sy = np.broadcast_to(eps[None, None, :], cj.shape).ravel()  # by column
                    xs = xs + mi.Float(sx * size)
                    ys = ys - mi.Float(sy * size)
                sink = []
                w_c, b_c = self._trace(scene, grid, xs, ys, mi.Float(size), sink)
                bits = np.asarray(b_c)
                leaves = _collect(dr, mi, sink, bits)
                if last:
                    _accumulate(image, grid, leaves, None, size)
                    break  # the last level needs no flags
                level = _BlockLevel(jj, ii, q, np.asarray(w_c).reshape(-1, q, q),
                                    bits.reshape(-1, q, q), level)
                flags = level.flags()
                _accumulate(image, grid, leaves, ~flags.ravel()[leaves[0]], size)
                jj, ii = cj[flags], ci[flags]
            self.last_stats = stats
            return mi.TensorXf(image.astype(np.float32), shape=(H, W, 1))

    return SpecularIntegrator



def _collect(dr: Any, mi: Any, sink: list, bits: np.ndarray) -> tuple[np.ndarray, ...]:
    """Gather the accepted leaves of one trace into numpy, in a fixed order.

    ``bits`` are the traced cells' signature bits (bit ``k`` set where slot ``k`` accepted a
    leaf); slots no cell accepted are skipped without touching the device.

    Returns ``(lane, x, y, power)``: the traced cell (lane) of each leaf, its exit point (mm)
    and its power (in units of one pixel's full power), slot by slot, lanes ascending.
    """
    used = int(np.bitwise_or.reduce(bits.ravel())) if bits.size else 0
    parts = []
    for slot, (acc, px, py, value) in enumerate(sink):
        if not used >> slot & 1:
            continue
        lane = dr.compress(acc)
        parts.append((np.asarray(lane, dtype=np.int64),
                      np.asarray(dr.gather(mi.Float, px, lane), dtype=np.float64),
                      np.asarray(dr.gather(mi.Float, py, lane), dtype=np.float64),
                      np.asarray(dr.gather(mi.Float, value, lane), dtype=np.float64)))
    if not parts:
        empty = np.zeros(0)
        return np.zeros(0, np.int64), empty, empty, empty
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
    fu0 = np.clip((u0 + 1.0 - gu) / (2.0 * half), 0.0, 1.0)
    fv0 = np.clip((v0 + 1.0 - gv) / (2.0 * half), 0.0, 1.0)
    iu0, iv0 = u0.astype(np.int64), v0.astype(np.int64)
    gu1 = 1.0 - fu0
    gv1 = 1.0 - fv0
    inside = (iu0 >= 0) & (iu0 < W - 1) & (iv0 >= 0) & (iv0 < H - 1)
    if not inside.all():  # footprints on the image border: clip them (rare)
        edge = ~inside
        for du, fu in ((0, fu0[edge]), (1, gu1[edge])):
            for dv, fv in ((0, fv0[edge]), (1, gv1[edge])):
                iu, iv = iu0[edge] + du, iv0[edge] + dv
                ok = (iu >= 0) & (iu < W) & (iv >= 0) & (iv < H)
                image += np.bincount((iv * W + iu)[ok], weights=(value[edge] * fu * fv)[ok],
                                     minlength=W * H)
        iu0, iv0, value = iu0[inside], iv0[inside], value[inside]
        fu0, fv0, gu1, gv1 = fu0[inside], fv0[inside], gu1[inside], gv1[inside]
    base = iv0 * W + iu0
    idx = np.concatenate([base, base + 1, base + W, base + W + 1])
    a0 = value * fv0
    a1 = value * gv1
    weights = np.concatenate([a0 * fu0, a0 * gu1, a1 * fu0, a1 * gu1])
    image += np.bincount(idx, weights=weights, minlength=W * H)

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
    props = {}
    for sh in shapes:
        if sh.id() == "cube_entrance":
            fp = mi.traverse(sh)
            v = np.array(fp["vertex_positions"], float).reshape(-1, 3)
            nrm = np.cross(v[1] - v[0], v[2] - v[0])
            props["entrance_normal"] = nrm / np.linalg.norm(nrm)
    if "entrance_normal" not in props:
        raise ValueError("the scene has no shape with id 'cube_entrance'")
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
