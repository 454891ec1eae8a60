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

1. coarse pass: ``nc x nc`` cells per pixel (``spp = nc^2``, default 1; with the ``cell``
   property, cells ``cell`` pixels wide over ``nc``: a supersampled render traces the
   camera's cells, whose footprints the splat spreads over the pixels they cover), splat, and
   a per-cell signature (accepted throughput and the set of accepted leaves);
2. a cell is flagged if its signature differs from any of its 8 neighbours. Every cell that a
   straight edge crosses is flagged: the edge passes through the interior of the convex hull
   of the 3 x 3 neighbour centres, so it separates two of them, and the cell differs from the
   one on the other side of the edge;
3. fine pass: each flagged cell is replaced (its own leaves dropped) by ``refine^2``
   sub-cells;
4. on the last level every cell is split exactly along the nearest line where its centre
   ray's face sequence changes (tracked through the chain with the hit points' Jacobian),
   the far side traced by a second ray, and both parts splatted as exact polygon images; a
   cell that two lines cross (a vertex) is subdivided 4 x 4 instead.

Everything is vectorised with Dr.Jit: one kernel per pass, no Python loop over rays.

This module is the Mitsuba plugin shell (the class, defined per variant, and its
registration) and the coarse pass. The parts live beside it: the path chain in
:mod:`cornersim.render.chain`, the edge-cell refinement (steps 2-4) in
:mod:`cornersim.render.refine`, and the splatting in :mod:`cornersim.render.splat`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cornersim.render.chain import INF, Faces, Optics, collect, trace
from cornersim.render.polarized import from_property
from cornersim.render.refine import DEFAULT_REFINE, DenseLevel, flag_cells, refine_cells
from cornersim.render.splat import accumulate
from solver.cube_corner import DEFAULT_N

#: Name under which the integrator is registered with Mitsuba.
PLUGIN_NAME = "cornersim_specular"

#: Default acceptance half-angle of the telecentric stop, degrees (see docs/renderer.md).
DEFAULT_ACCEPTANCE_DEG = 0.5
#: Default number of round trips to the apex followed inside the glass.
DEFAULT_ROUND_TRIPS = 3
#: How hits inside the glass are found: "planes" (the nearest of the four face planes ahead,
#: exact) or "mesh" (``scene.ray_intersect`` from an origin stepped along the ray, with the
#: planes where the step overshoots). The entry hit always uses ``scene.ray_intersect``.
DEFAULT_INTERSECT = "planes"

_CLASSES: dict[str, type] = {}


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
    """The plugin class for the current variant (its base class depends on the variant)."""
    import drjit as dr
    import mitsuba as mi

    class SpecularIntegrator(mi.SamplingIntegrator):
        """Deterministic Fresnel-splitting integrator for a collimated beam (see module doc).

        Plugin parameters: ``n`` (glass index), ``metal`` (bool: back faces metal-coated),
        ``metal_eta``, ``metal_k`` (the metal's complex index, vacuum-relative), ``ar`` (bool:
        AR-coated entrance face), ``acceptance_deg``, ``round_trips``, ``refine``,
        ``beam_radius`` (1/e^2 radius of a Gaussian beam, mm; 0 = uniform), ``beam_x``,
        ``beam_y`` (beam axis, mm), ``intersect`` (:data:`DEFAULT_INTERSECT`), ``cell``
        (level-0 cell side in pixels times ``1 / sqrt(spp)``, default 1), ``slots``
        (optional: comma-separated hit numbers whose leaves alone are recorded, one path
        class of :mod:`cornersim.render.paths`; absent: all), ``polarization`` (optional: the
        Jones constants of :func:`cornersim.render.polarized.to_property`; absent: the scalar
        chain), ``cut`` (optional: a real
        corner's constraints, :mod:`cornersim.render.cuts`).
        """

        def __init__(self, props: mi.Properties) -> None:
            super().__init__(props)
            intersect = str(props.get("intersect", DEFAULT_INTERSECT))
            if intersect not in ("planes", "mesh"):
                raise ValueError(f"intersect must be 'planes' or 'mesh', not {intersect!r}")
            self.optics = Optics(
                n=float(props.get("n", DEFAULT_N)),
                metal=bool(props.get("metal", False)),
                metal_eta=float(props.get("metal_eta", 0.0)),
                metal_k=float(props.get("metal_k", 0.0)),
                ar=bool(props.get("ar", False)),
                acceptance_deg=float(props.get("acceptance_deg", DEFAULT_ACCEPTANCE_DEG)),
                round_trips=int(props.get("round_trips", DEFAULT_ROUND_TRIPS)),
                beam_radius=float(props.get("beam_radius", 0.0)),
                beam_x=float(props.get("beam_x", 0.0)),
                beam_y=float(props.get("beam_y", 0.0)),
                intersect=intersect,
                slots=_slots(props),
                polarization=from_property(props.get("polarization", None)),
                cut=_cut(props),
            )
            self.refine = int(props.get("refine", DEFAULT_REFINE))
            self.cell = int(props.get("cell", 1))
            if self.cell < 1:
                raise ValueError(f"cell must be >= 1 pixel, not {self.cell}")
            self.last_stats: dict[str, int] = {}

        def to_string(self) -> str:
            o = self.optics
            return (f"SpecularIntegrator[n={o.n}, metal={o.metal}, ar={o.ar}, "
                    f"acceptance_deg={o.acceptance_deg}, round_trips={o.round_trips}, "
                    f"refine={self.refine}]")

        def render(self, scene, sensor=0, seed=0, spp=0, develop=True, evaluate=True):
            if isinstance(sensor, int):
                sensor = scene.sensors()[sensor]
            grid = grid_of(mi, scene, sensor)
            nc = int(round(np.sqrt(max(int(spp), 1))))
            if nc * nc != max(int(spp), 1):
                raise ValueError("spp of the specular integrator must be a perfect square")
            W, H, p = grid["W"], grid["H"], grid["p"]
            image = np.zeros(W * H)  # float64 accumulator, summed in a fixed order

            # Level 0: cells of side cell p / nc aligned with the pixels, over the scene's bbox.
            sc = self.cell * p / nc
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
            faces = Faces(dr, mi, grid["planes"])
            t_in = dr.full(mi.Float, -INF, nu * nv)
            t_out = dr.full(mi.Float, INF, nu * nv)
            for nk, ck in zip(faces.n, faces.c, strict=True):
                tk = (nk.x * x + nk.y * y + nk.z * grid["z_top"] - ck) / nk.z
                up = nk.z > 0.0
                t_in = dr.select(up, dr.maximum(t_in, tk), t_in)
                t_out = dr.select(up, t_out, dr.minimum(t_out, tk))
            hit = dr.compress(t_in <= t_out + 1e-5 * grid["scale"])
            if dr.width(hit) == 0:  # the glass is smaller than a cell: no light returns
                self.last_stats = {"coarse_cells": nu * nv, "coarse_hits": 0}
                return mi.TensorXf(image.astype(np.float32), shape=(H, W, 1))
            xh, yh = dr.gather(mi.Float, x, hit), dr.gather(mi.Float, y, hit)
            sink: list = []
            w_h, b_h = trace(dr, mi, self.optics, scene, grid, xh, yh, sc, sink)
            sig_w = dr.zeros(mi.Float, nu * nv)
            sig_b = dr.zeros(mi.UInt32, nu * nv)
            dr.scatter(sig_w, w_h, hit)
            dr.scatter(sig_b, b_h, hit)
            dr.eval(sig_w, sig_b)
            level = DenseLevel(np.asarray(sig_w).reshape(nv, nu),
                               np.asarray(sig_b).reshape(nv, nu))
            leaves = collect(dr, mi, sink, level.b)
            flagged = flag_cells(level.w, level.b)
            jj, ii = np.nonzero(flagged)
            # A flagged cell is replaced by its sub-cells: its own leaves are dropped.
            keep = ~flagged.ravel()[np.asarray(hit)[leaves[0]]]
            accumulate(image, grid, leaves, keep, sc)
            stats = {"coarse_cells": nu * nv, "coarse_hits": int(dr.width(hit))}

            # Refinement levels: flagged cells are replaced by q x q sub-cells, recursively.
            refine_cells(dr, mi, self.optics, self.refine, scene, grid, image, level, jj, ii,
                         j0, i0, sc, stats)
            self.last_stats = stats
            return mi.TensorXf(image.astype(np.float32), shape=(H, W, 1))

    return SpecularIntegrator


def _cut(props: Any) -> str | None:
    """The plugin's optional ``cut`` property: a real corner's constraints as JSON
    (:meth:`cornersim.render.cuts.CutGeometry.to_json`), or None."""
    value = props.get("cut", None)
    return None if value is None or not str(value) else str(value)


def _slots(props: Any) -> tuple[int, ...] | None:
    """The plugin's optional ``slots`` property ("4" or "0,1,2") as a tuple of hit numbers."""
    value = props.get("slots", None)
    if value is None:
        return None
    text = str(value).strip()
    return tuple(int(s) for s in text.split(",")) if text else ()


def grid_of(mi: Any, scene: Any, sensor: Any) -> dict[str, Any]:
    """Pixel grid (docs/conventions.md) of an orthographic sensor built by cornersim.render.scene.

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
