"""The glass's faces in Dr.Jit: its four face planes, the next hit inside it, refraction.

Used by the path chain (:func:`cornersim.render.chain.trace`) and the specular integrator's
coarse pass (:mod:`cornersim.render.integrator`). Every function takes the Dr.Jit and Mitsuba
modules (``dr``, ``mi``) of the current variant.
"""

from __future__ import annotations

from typing import Any

#: Distance to a face plane that is not ahead of the ray.
INF = float("inf")


def mesh_hit(dr: Any, mi: Any, scene: Any, faces: Faces, ray: Any, pos: Any, d: Any, face: Any,
             active: Any) -> tuple[Any, Any, Any, Any]:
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
    active &= si.is_valid() | (t_a < INF)
    pos = dr.select(exact, pos + t_a * d, si.p)
    nrm = dr.select(exact, faces.normal(f_a), si.n)  # outward
    face = dr.select(exact, f_a, f_hit)
    return pos, nrm, face, active


class Faces:
    """The glass's four face planes ``n_k . x = c_k`` (outward unit normals), in Dr.Jit.

    Face 0 is the entrance face, 1-3 the back faces, as
    :func:`cornersim.render.integrator.grid_of` lists them.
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
        t_best, f_best = dr.full(type(o.x), -INF, dr.width(o)), self.U(0)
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
        t_best, f_best = dr.full(type(pos.x), INF, dr.width(pos)), self.U(0)
        for k in range(len(self.n)):
            dn = dr.dot(self.n[k], d)
            tk = dr.maximum((self.c[k] - dr.dot(self.n[k], pos)) / dn, 0.0)
            better = (dn > 0.0) & (face != k) & (tk < t_best)
            t_best = dr.select(better, tk, t_best)
            f_best = dr.select(better, self.U(k), f_best)
        return t_best, f_best


def refract(dr: Any, mi: Any, d: Any, n_side: Any, eta: Any) -> Any:
    """Refract unit direction ``d`` at a surface whose normal ``n_side`` faces the incident
    side (``d . n_side < 0``); ``eta = n_transmitted / n_incident``. Past the critical angle
    the result is unused (its branch has zero weight)."""
    cos_i = dr.clip(-dr.dot(d, n_side), 0.0, 1.0)
    inv = 1.0 / eta
    sin2_t = (1.0 - cos_i * cos_i) * inv * inv
    cos_t = dr.sqrt(dr.maximum(1.0 - sin2_t, 0.0))
    return dr.normalize(d * inv + (cos_i * inv - cos_t) * n_side)
