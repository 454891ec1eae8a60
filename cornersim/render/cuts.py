"""Real cube corners in the specular chain: cuts, chamfers, entrance border, mount.

A real corner (:class:`solver.cube_corner.CubeCorner`, docs/cube_corners.md) is the ideal
tetrahedron cut down by more convex constraints: the cut's walls (six planes of a hex prism or
a cylinder, absorbing), the dihedral-edge chamfers (three bevel planes, absorbing), the
entrance border (a strip of the entrance face that lets no light in or out) and the mount (a
circular hole in a plane in front of the corner). The glass is convex, so a path through it is
valid exactly when every vertex of the path (entry, each reflection, the exit) lies inside
every constraint: the chain (:mod:`cornersim.render.chain`) keeps following the tetrahedron's
planes and this module kills a ray at the first vertex outside (the ray met an absorbing
surface before it), and a leaf whose line misses the mount's hole.

For the exact split of the edge cells each constraint also offers its boundary line in the
entry plane, ``g . delta <= h`` (``g = grad(c) J``, ``J`` the hit point's Jacobian): exact for
the planes, the tangent line for the curved ones (cylinder, mount circle), whose area error is
then second order in the cell size and bounded by :func:`curved_refine`.

:func:`cut_geometry` reduces a ``CubeCorner`` at a pose to world-frame data (plain floats,
carried to the Mitsuba plugin as a JSON string); :class:`CutKernel` evaluates it in Dr.Jit.
Lengths in mm.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.cube_corner import CubeCorner

#: Area error allowed per boundary pixel of a curved boundary, in pixel areas (issue 11).
CURVED_AREA_TOL = 1e-4


@dataclass(frozen=True)
class CutGeometry:
    """The extra constraints of a real corner at one pose, world frame, mm.

    ``planes`` hold at every vertex of a path, ``border_planes`` only at its entrance-face
    hits (``(normal, c)``: inside is ``normal . x <= c``); ``cylinders`` and
    ``border_cylinders`` likewise (``(point on axis, unit axis, radius)``: inside is the
    distance from the axis <= radius); ``mount`` is ``(normal, c, centre, radius)``: the
    plane ``normal . x = c`` and its circular hole; ``min_radius`` the smallest radius of a
    curved constraint (None: all straight). ``diffuse_albedo`` is the albedo of diffuse
    chamfer strips (None: absorbing strips); the strips' bevels are then ``planes[:3]``
    (:mod:`cornersim.render.diffuse`).
    """

    planes: tuple = ()
    border_planes: tuple = ()
    cylinders: tuple = ()
    border_cylinders: tuple = ()
    mount: tuple | None = None
    diffuse_albedo: float | None = None

    @property
    def min_radius(self) -> float | None:
        radii = [c[2] for c in self.cylinders + self.border_cylinders]
        if self.mount is not None:
            radii.append(self.mount[3])
        return min(radii) if radii else None

    def to_json(self) -> str:
        """The geometry as a JSON string (the plugin's ``cut`` property); the key
        ``diffuse_albedo`` only for diffuse strips (an absorbing corner's string is as it
        always was)."""
        d = {k: _lists(getattr(self, k)) for k in
             ("planes", "border_planes", "cylinders", "border_cylinders", "mount")}
        if self.diffuse_albedo is not None:
            d["diffuse_albedo"] = float(self.diffuse_albedo)
        return json.dumps(d)

    @classmethod
    def from_json(cls, text: str) -> CutGeometry:
        d = json.loads(text)

        def tup(v: Any) -> Any:
            if v is None:
                return None
            return tuple(tuple(x) if isinstance(x, list) else x for x in v)

        return cls(planes=tuple(tup(p) for p in d["planes"]),
                   border_planes=tuple(tup(p) for p in d["border_planes"]),
                   cylinders=tuple(tup(c) for c in d["cylinders"]),
                   border_cylinders=tuple(tup(c) for c in d["border_cylinders"]),
                   mount=tup(d["mount"]), diffuse_albedo=d.get("diffuse_albedo"))


def _lists(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return [float(x) for x in v]
    if isinstance(v, tuple | list):
        return [_lists(x) for x in v]
    return None if v is None else float(v)


def needs_cut(cube: CubeCorner | None) -> bool:
    """Whether ``cube`` has anything the chain's four planes do not describe."""
    if cube is None:
        return False
    return (cube.cut != "triangle" or cube.chamfer_mm > 0 or cube.entrance_chamfer_mm > 0
            or cube.mount_diameter_mm is not None)


def cut_geometry(cube: CubeCorner, R: NDArray, t: NDArray) -> CutGeometry | None:
    """The world-frame constraints of ``cube`` at pose ``(R, t)`` (None: nothing to add).

    Same definitions as the independent trace :func:`solver.raytrace_cube.trace_cube`: walls
    along ``z_b`` about body xy ``cut_center``; bevel ``-b.x <= -w/2`` (``b`` the unit sum of
    the two faces' inward normals); the border measured in body xy; the mount in the plane
    ``z_b = l + mount_height`` about ``cut_center + mount_center``.
    """
    if not needs_cut(cube):
        return None
    R = np.asarray(R, float)
    t = np.asarray(t, float)

    def plane(nb: NDArray, cb: float) -> tuple:  # body nb . x <= cb  ->  world
        nw = R @ nb
        return (tuple(nw), float(cb + nw @ t))

    f = cube.face_normals()
    c = cube.cut_center
    u = cube.entrance_chamfer_mm
    planes, border, cyl, border_cyl = [], [], [], []
    if cube.chamfer_mm > 0:
        for k in range(3):
            b = f[(k + 1) % 3] + f[(k + 2) % 3]
            planes.append(plane(-b / np.linalg.norm(b), -cube.chamfer_mm / 2.0))
    axis = tuple(R @ np.array([0.0, 0.0, 1.0]))
    if cube.cut == "round":
        a = tuple(R @ np.array([c[0], c[1], 0.0]) + t)
        r = cube.cut_inradius
        cyl.append((a, axis, r))
        if u > 0:
            border_cyl.append((a, axis, r - u))
    elif cube.cut == "hex":
        r = cube.cut_inradius
        for m in cube.cut_normals():
            mb = np.array([m[0], m[1], 0.0])
            planes.append(plane(mb, r + float(m @ c)))
            if u > 0:
                border.append(plane(mb, r - u + float(m @ c)))
    elif u > 0:  # triangle: the sides (back faces' traces) moved in by u, in body xy
        nw = cube.entrance_normal()
        for fk in f:
            g = fk[:2] - fk[2] * nw[:2] / nw[2]
            border.append(plane(-fk, -u * float(np.linalg.norm(g))))
    mount = None
    if cube.mount_diameter_mm is not None:
        zb = cube.l + cube.mount_height_mm
        centre = np.array([*(c + np.asarray(cube.mount_center_mm)), zb])
        nwm = R @ np.array([0.0, 0.0, 1.0])
        cw = R @ centre + t
        mount = (tuple(nwm), float(nwm @ cw), tuple(cw), cube.mount_diameter_mm / 2.0)
    diffuse = (cube.chamfer_albedo if cube.chamfer_finish == "diffuse" and cube.chamfer_mm > 0
               else None)
    return CutGeometry(tuple(planes), tuple(border), tuple(cyl), tuple(border_cyl), mount,
                       diffuse)


def curved_refine(geo: CutGeometry | None, theta_deg: float, pixel_mm: float,
                  cells_per_pixel: float, refine: int) -> int:
    """The edge-cell refinement that keeps a curved boundary's area error per pixel below
    :data:`CURVED_AREA_TOL` (``refine`` itself when every boundary is straight).

    A curved boundary is split along its tangent line in each last-level cell of side
    ``s = p / (c refine)`` (``c``: level-0 cells per pixel along an axis, ``sqrt(spp) /
    cell_px``, below 1 for cells wider than a pixel); the curve leaves the tangent by
    ``kappa t^2 / 2`` at a distance ``t`` from the foot point, and every point of the cell is
    within ``t <= s sqrt 2`` of it, so a cell's area error is at most
    ``kappa (s sqrt 2)^3 / 6``. A boundary pixel holds at most ``sqrt 2 p / s + 2`` such
    cells (parts of them when ``s > p``: still a bound). The largest curvature in the entry
    plane is that of a circle of radius ``r`` seen at tilt ``theta``: an ellipse,
    ``kappa = 1 / (r cos^2 theta)``.
    """
    rmin = None if geo is None else geo.min_radius
    if rmin is None:
        return int(refine)
    kappa = 1.0 / (rmin * max(math.cos(math.radians(theta_deg)), 0.05) ** 2)
    rho = max(int(refine), 1)
    while True:
        s = pixel_mm / (cells_per_pixel * rho)
        err = (math.sqrt(2.0) * pixel_mm / s + 2.0) * kappa * (s * math.sqrt(2.0)) ** 3 / 6.0
        if err / pixel_mm ** 2 <= CURVED_AREA_TOL or rho >= 1024:
            return rho
        rho *= 2


class CutKernel:
    """:class:`CutGeometry` in Dr.Jit: the vertex, entry and leaf tests of the chain.

    ``offer(mask, gx, gy, h)`` is the chain's boundary-line collector (the centre's path
    keeps its side ``gx dx + gy dy <= h``); ``jac`` the two 3-vectors of the hit point's
    Jacobian with respect to the entry point, None when lines are not tracked.
    """

    def __init__(self, dr: Any, mi: Any, geo: CutGeometry) -> None:
        self.dr, self.mi = dr, mi
        v3 = lambda v: mi.Vector3f(*(dr.opaque(mi.Float, float(x)) for x in v))  # noqa: E731
        f1 = lambda x: dr.opaque(mi.Float, float(x))  # noqa: E731
        self.planes = [(v3(n), f1(c)) for n, c in geo.planes]
        self.border = [(v3(n), f1(c)) for n, c in geo.border_planes]
        self.cyl = [(v3(a), v3(u), f1(r)) for a, u, r in geo.cylinders]
        self.border_cyl = [(v3(a), v3(u), f1(r)) for a, u, r in geo.border_cylinders]
        self.mount = None if geo.mount is None else (
            v3(geo.mount[0]), f1(geo.mount[1]), v3(geo.mount[2]), f1(geo.mount[3]))

    def _line(self, active, inside, h, gx, gy, offer, tracks):
        """Offer one constraint's line: as it is where it holds, turned round where the
        vertex violates it (the path ends there)."""
        if offer is None or not tracks:
            return
        dr = self.dr
        out = ~inside
        h, gx, gy = (dr.select(out, -v, v) for v in (h, gx, gy))
        offer(active, gx, gy, dr.maximum(h, 0.0))

    def _cyl(self, p, cyl, jac):
        dr = self.dr
        a, u, r = cyl
        q = p - a
        q = q - dr.dot(q, u) * u
        rho = dr.norm(q)
        h = r - rho
        if jac is None:
            return h >= 0.0, h, None, None
        e = q / dr.maximum(rho, 1e-30)
        return h >= 0.0, h, dr.dot(e, jac[0]), dr.dot(e, jac[1])

    def _plane(self, p, pl, jac):
        dr = self.dr
        n, c = pl
        h = c - dr.dot(n, p)
        if jac is None:
            return h >= 0.0, h, None, None
        return h >= 0.0, h, dr.dot(n, jac[0]), dr.dot(n, jac[1])

    def vertex(self, p, on_entrance, active, jac, offer):
        """``active`` less the lanes whose vertex ``p`` lies outside the glass (walls,
        bevels; the border at entrance-face hits, ``on_entrance``); lines offered."""
        tests = [(self._plane, pl, None) for pl in self.planes]
        tests += [(self._cyl, c, None) for c in self.cyl]
        tests += [(self._plane, pl, on_entrance) for pl in self.border]
        tests += [(self._cyl, c, on_entrance) for c in self.border_cyl]
        alive = active
        results = []
        for fn, item, only in tests:
            ok, h, gx, gy = fn(p, item, jac)
            if only is not None:
                ok = ok | ~only
            alive = alive & ok
            results.append((ok, h, gx, gy, only))
        if jac is not None and offer is not None:
            for ok, h, gx, gy, only in results:
                mask = active if only is None else active & only
                self._line(mask, ok, h, gx, gy, offer, True)
        return alive

    def _mount(self, p, d, jac):
        """Whether the line ``p + s d`` passes the mount's hole, and its linearised line."""
        dr = self.dr
        n, c, centre, r = self.mount
        nd = dr.dot(n, d)
        m = p + ((c - dr.dot(n, p)) / nd) * d
        q = m - centre
        rho = dr.norm(q)
        h = r - rho
        if jac is None:
            return h >= 0.0, h, None, None
        e = q / dr.maximum(rho, 1e-30)
        # dm = (I - d n^T / n.d) dp
        g = [dr.dot(e, j - d * (dr.dot(n, j) / nd)) for j in jac]
        return h >= 0.0, h, g[0], g[1]

    def entry(self, o, d, active, offer, track):
        """``active`` less the beam rays (from ``o`` along ``d``) that the mount blocks."""
        if self.mount is None:
            return active
        mi = self.mi
        jac = [mi.Vector3f(1.0, 0.0, 0.0), mi.Vector3f(0.0, 1.0, 0.0)] if track else None
        ok, h, gx, gy = self._mount(o, d, jac)
        self._line(active, ok, h, gx, gy, offer, track)
        return active & ok

    def leaf(self, acc, p, d_out, jac, offer):
        """``acc`` less the leaves whose line misses the mount's hole."""
        if self.mount is None:
            return acc
        ok, h, gx, gy = self._mount(p, d_out, jac)
        self._line(acc, ok, h, gx, gy, offer, jac is not None)
        return acc & ok
