"""The cube corner in its body frame (docs/conventions.md, docs/cube_corners.md).

Apex at the origin; the entrance face is the plane ``z_b = l`` with outward normal ``+z_b``.
The three edges from the apex are mutually orthogonal unit vectors
``e_k = (sqrt(2/3) cos a_k, sqrt(2/3) sin a_k, 1/sqrt(3))`` with ``a_k = 90, 210, 330 deg``; the
back faces are spanned by pairs of edges, so the face opposite edge ``e_k`` has normal ``e_k``.
The entrance face is the equilateral triangle with vertices ``l sqrt(3) e_k``.

:class:`CubeCorner` is the one description of a real corner: its cut (``triangle``, ``round``,
``hex``), solid or hollow, chamfers, dihedral-angle errors, apex offset, entrance-face wedge
and a circular mount in front. Every default reproduces the ideal solid triangle corner, and
``CubeCorner(l, n)`` keeps its meaning. Definitions and units: docs/cube_corners.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError

#: Azimuths (radians) of the three edges e_k in the body xy plane.
EDGE_AZIMUTHS = np.deg2rad([90.0, 210.0, 330.0])

#: Azimuths (radians) of the outward normals of the entrance triangle's sides, in body xy.
#: Side k lies opposite the vertex of edge k: normal azimuth a_k + 180 deg = 270, 30, 150 deg.
#: Side 0 is the "lower edge", parallel to x_b.
SIDE_NORMAL_AZIMUTHS = np.deg2rad([270.0, 30.0, 150.0])

#: The seed paper's apex-to-entrance-face distance (mm) and refractive index at 632.8 nm.
DEFAULT_L_MM = 12.1
DEFAULT_N = 1.51

#: The cuts of the entrance face (docs/cube_corners.md, "Cuts").
CUTS = ("triangle", "round", "hex")

#: Finishes of the dihedral-edge chamfer strips (docs/cube_corners.md, "Chamfer finish"):
#: a black strip, or a Lambertian scatterer of albedo ``chamfer_albedo``.
CHAMFER_FINISHES = ("absorbing", "diffuse")
#: Albedo of a diffuse strip when none is given: the brightest a Lambertian strip can be
#: (its level scales with the albedo).
DEFAULT_CHAMFER_ALBEDO = 1.0

#: Largest dihedral-angle error and entrance wedge accepted, arcsec (the first-order sub-beam
#: directions are meant for errors of arcseconds; one degree is far beyond any real corner).
MAX_ANGLE_ERROR_ARCSEC = 3600.0

ARCSEC = math.pi / (180.0 * 3600.0)

#: Relative slack on "fits inside" checks, so that a cut of exactly the largest size is legal.
_FIT_SLACK = 1e-12


def _pair(value: object, name: str) -> tuple[float, float]:
    arr = np.asarray(value, float).reshape(-1)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise SolverError(f"{name} must be two finite numbers, got {value!r}")
    return float(arr[0]), float(arr[1])


def _finite(value: object, name: str, unit: str) -> float:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise SolverError(f"{name} must be a number in {unit}, got {value!r}") from None
    if not math.isfinite(v):
        raise SolverError(f"{name} must be a finite number in {unit}, got {value!r}")
    return v


@dataclass(frozen=True)
class CubeCorner:
    """A cube-corner retroreflector (docs/cube_corners.md has every definition).

    Parameters
    ----------
    l : float
        Distance from the apex to the entrance face along the axis of symmetry, mm (> 0).
    n : float, optional
        Refractive index at the working wavelength: > 1 for a solid corner (default 1.51),
        1 for a hollow one (default 1 there; any other value is an error).
    cut : {"triangle", "round", "hex"}
        Outline of the entrance face: the seed's triangle (vertices ``l sqrt(3) e_k``); a
        circle of diameter ``diameter_mm``; a regular hexagon whose sides are parallel to the
        triangle's, ``diameter_mm`` across flats. Round and hex cuts are prisms along ``z_b``
        centred on the cut's axis, which passes through body xy ``-apex_offset_mm``.
    diameter_mm : float, optional
        Round: circle diameter; hex: width across flats, mm. Default (and largest) the
        triangle's inscribed-circle diameter ``2 l / sqrt 2`` (less what the apex offset uses).
        Only for round and hex cuts.
    hollow : bool
        Three metal mirrors in air (n = 1, no refraction), trimmed to the cut's prism, behind
        an opaque plate with an open aperture of the cut's shape in the plane ``z_b = l``.
    chamfer_mm : float
        Width of the non-reflecting strip (a symmetric bevel) on each of the three dihedral
        edges, measured across the strip, mm (>= 0).
    entrance_chamfer_mm : float
        Width of the non-transmitting border along the entrance face's perimeter, measured in
        the entrance plane, mm (>= 0).
    dihedral_errors_arcsec : tuple of 3 floats
        ``(d1, d2, d3)``: the dihedral angle along edge ``e_k`` (between the two back faces
        that share it) is ``90 deg + d_{k+1}``, arcsec, ``|d| <= 3600``.
    apex_offset_mm : tuple of 2 floats
        ``(t_x, t_y)``: the apex's body-xy position relative to the axis of a round or hex cut,
        mm (a solver is not told it). Must be 0 for the triangle cut, whose outline the back
        faces define.
    wedge_arcsec, wedge_azimuth_deg : float
        Tilt of the entrance face from the plane perpendicular to the cube's diagonal (arcsec,
        in [0, 3600]) and the body azimuth towards which its outward normal tilts (deg). The
        tilted face passes through the axis point ``(0, 0, l)``.
    mount_diameter_mm : float, optional
        Diameter of a circular clear aperture (mount, SMR housing) fixed to the corner in the
        plane ``z_b = l + mount_height_mm``, mm. None: no mount.
    mount_center_mm : tuple of 2 floats
        Body xy of the mount aperture's centre relative to the cut's axis, mm.
    mount_height_mm : float
        Height of the mount plane above the entrance face's axis point, mm (>= 0).
    chamfer_finish : {"absorbing", "diffuse"}
        What the dihedral-edge chamfer strips do with the light that reaches them: absorb it
        (default), or scatter it as a Lambertian surface of albedo ``chamfer_albedo``. Only
        the renderer sees the difference (the strip's level is ~1e-5 of the returned one).
    chamfer_albedo : float, optional
        Albedo (in [0, 1]) of a diffuse strip, default :data:`DEFAULT_CHAMFER_ALBEDO`; None
        (and only None) for absorbing strips.
    """

    l: float = DEFAULT_L_MM  # noqa: E741 - the seed paper's and the conventions' name
    n: float | None = None
    cut: str = "triangle"
    diameter_mm: float | None = None
    hollow: bool = False
    chamfer_mm: float = 0.0
    entrance_chamfer_mm: float = 0.0
    dihedral_errors_arcsec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    apex_offset_mm: tuple[float, float] = (0.0, 0.0)
    wedge_arcsec: float = 0.0
    wedge_azimuth_deg: float = 0.0
    mount_diameter_mm: float | None = None
    mount_center_mm: tuple[float, float] = (0.0, 0.0)
    mount_height_mm: float = 0.0
    chamfer_finish: str = "absorbing"
    chamfer_albedo: float | None = None

    def __post_init__(self) -> None:
        put = object.__setattr__
        if not np.isfinite(self.l) or self.l <= 0:
            raise SolverError(f"l must be a positive length in mm, got {self.l}")
        if self.hollow:
            if self.n is not None and self.n != 1.0:
                raise SolverError(f"a hollow cube corner has n = 1, got n = {self.n}")
            put(self, "n", 1.0)
        elif self.n is None:
            put(self, "n", DEFAULT_N)
        elif not np.isfinite(self.n) or self.n <= 1:
            raise SolverError(f"n must be a refractive index > 1 for a solid corner, got {self.n}")
        put(self, "n", float(self.n))
        if self.cut not in CUTS:
            raise SolverError(f"cut must be one of {', '.join(CUTS)}, got {self.cut!r}")
        offset = _pair(self.apex_offset_mm, "apex_offset_mm")
        put(self, "apex_offset_mm", offset)
        put(self, "mount_center_mm", _pair(self.mount_center_mm, "mount_center_mm"))
        d = self.inradius
        if self.cut == "triangle":
            if self.diameter_mm is not None:
                raise SolverError("diameter_mm is for round and hex cuts, not the triangle")
            if offset != (0.0, 0.0):
                raise SolverError("an apex offset needs a round or hex cut (the triangle's "
                                  "outline is set by the back faces)")
        else:
            # The cut, centred at c = -offset, must lie in the triangle: its support along
            # every side normal m_k is D/2 (the hexagon's sides are parallel to the triangle's).
            room = d - float(np.max(self.side_normals() @ self.cut_center))
            if self.diameter_mm is None:
                put(self, "diameter_mm", 2.0 * room)
            D = _finite(self.diameter_mm, "diameter_mm", "mm")
            put(self, "diameter_mm", D)
            if D <= 0:
                raise SolverError(f"diameter_mm must be positive, got {D:g}")
            if D / 2 > room * (1 + _FIT_SLACK):
                raise SolverError(
                    f"a {self.cut} cut of diameter {D:g} mm does not fit the blank: at most "
                    f"{2 * room:.6g} mm (2 l / sqrt 2 = {2 * d:.6g} mm less the apex offset)")
            if not self.cut_contains(np.zeros(2)):
                raise SolverError(f"the apex offset {offset} mm puts the apex outside the "
                                  f"{self.cut} cut")
        for name in ("chamfer_mm", "entrance_chamfer_mm", "mount_height_mm"):
            v = _finite(getattr(self, name), name, "mm")
            if v < 0:
                raise SolverError(f"{name} must be >= 0 mm, got {v:g}")
            put(self, name, v)
        # A face (right isosceles triangle, legs l sqrt 3) keeps a reflecting part only while
        # the bevel's leg w / sqrt 2 stays below its inradius.
        face_inradius = self.l * math.sqrt(3.0) * (2.0 - math.sqrt(2.0)) / 2.0
        if self.chamfer_mm / math.sqrt(2.0) >= face_inradius:
            raise SolverError(f"chamfer_mm {self.chamfer_mm:g} is wider than a back face allows "
                              f"(its leg must stay below {face_inradius:.6g} mm)")
        if self.entrance_chamfer_mm >= self.cut_inradius:
            raise SolverError(f"entrance_chamfer_mm {self.entrance_chamfer_mm:g} covers the whole "
                              f"entrance face (inradius {self.cut_inradius:.6g} mm)")
        self._check_finish()
        errs = np.asarray(self.dihedral_errors_arcsec, float).reshape(-1)
        if errs.shape != (3,) or not np.all(np.isfinite(errs)):
            raise SolverError(f"dihedral_errors_arcsec must be three finite numbers, "
                              f"got {self.dihedral_errors_arcsec!r}")
        if np.any(np.abs(errs) > MAX_ANGLE_ERROR_ARCSEC):
            raise SolverError(f"dihedral errors must be within +-{MAX_ANGLE_ERROR_ARCSEC:g} "
                              f"arcsec, got {errs.tolist()}")
        put(self, "dihedral_errors_arcsec", tuple(float(e) for e in errs))
        w = _finite(self.wedge_arcsec, "wedge_arcsec", "arcsec")
        if not 0.0 <= w <= MAX_ANGLE_ERROR_ARCSEC:
            raise SolverError(f"wedge_arcsec must be in [0, {MAX_ANGLE_ERROR_ARCSEC:g}], got {w:g}")
        put(self, "wedge_arcsec", w)
        put(self, "wedge_azimuth_deg", _finite(self.wedge_azimuth_deg, "wedge_azimuth_deg", "deg"))
        if self.mount_diameter_mm is not None:
            md = _finite(self.mount_diameter_mm, "mount_diameter_mm", "mm")
            if md <= 0:
                raise SolverError(f"mount_diameter_mm must be positive, got {md:g}")
            put(self, "mount_diameter_mm", md)
            # At normal incidence the mount's circle must overlap the clear entrance face.
            gap = float(np.hypot(*self.mount_center_mm)) - md / 2
            if gap >= self.cut_inradius - self.entrance_chamfer_mm:
                raise SolverError("the mount aperture hides the whole entrance face")

    def _check_finish(self) -> None:
        """Check ``chamfer_finish`` and ``chamfer_albedo`` (the albedo resolved for diffuse)."""
        if self.chamfer_finish not in CHAMFER_FINISHES:
            raise SolverError(f"chamfer_finish must be one of {', '.join(CHAMFER_FINISHES)}, "
                              f"got {self.chamfer_finish!r}")
        if self.chamfer_finish == "absorbing":
            if self.chamfer_albedo is not None:
                raise SolverError("chamfer_albedo is for a diffuse chamfer finish, not an "
                                  "absorbing one")
            return
        rho = DEFAULT_CHAMFER_ALBEDO if self.chamfer_albedo is None else _finite(
            self.chamfer_albedo, "chamfer_albedo", "[0, 1]")
        if not 0.0 <= rho <= 1.0:
            raise SolverError(f"chamfer_albedo must be in [0, 1], got {rho:g}")
        object.__setattr__(self, "chamfer_albedo", float(rho))

    # ---------------------------------------------------------------- derived geometry
    @property
    def inradius(self) -> float:
        """Inradius ``d = l / sqrt(2)`` of the entrance triangle, mm."""
        return self.l / np.sqrt(2.0)

    @property
    def circumradius(self) -> float:
        """Circumradius ``l sqrt(2)`` of the entrance triangle, mm."""
        return self.l * np.sqrt(2.0)

    @property
    def is_ideal_triangle(self) -> bool:
        """True for the seed's ideal solid triangle corner (any l and n > 1; the chamfer's
        finish does not count without a chamfer)."""
        if self.hollow or self.chamfer_mm > 0:
            return False
        return dataclasses.replace(self, chamfer_finish="absorbing", chamfer_albedo=None
                                   ) == CubeCorner(self.l, self.n)

    @property
    def cut_center(self) -> NDArray[np.float64]:
        """Body xy of the cut's axis, ``-apex_offset_mm``, mm, shape ``(2,)``."""
        return -np.asarray(self.apex_offset_mm, float)

    @property
    def cut_inradius(self) -> float:
        """Largest circle in the cut about its centre: d (triangle) or diameter / 2, mm."""
        return self.inradius if self.cut == "triangle" else float(self.diameter_mm) / 2.0

    def cut_normals(self) -> NDArray[np.float64]:
        """Outward unit normals of a polygonal cut's sides in body xy, shape ``(k, 2)``.

        Triangle: the three side normals (270, 30, 150 deg); hex: six at 30 + 60 j deg.
        """
        if self.cut == "triangle":
            return self.side_normals()
        if self.cut == "hex":
            a = np.deg2rad(30.0 + 60.0 * np.arange(6))
            return np.stack([np.cos(a), np.sin(a)], -1)
        raise SolverError("a round cut has no sides")

    def cut_contains(self, p: NDArray[np.float64], margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether body-xy points ``p`` (..., 2) lie in the cut shrunk by ``margin`` mm."""
        p = np.asarray(p, float) - self.cut_center
        r = self.cut_inradius - margin
        if self.cut == "round":
            return np.hypot(p[..., 0], p[..., 1]) <= r
        return np.all(p @ self.cut_normals().T <= r, axis=-1)

    def edge_directions(self) -> NDArray[np.float64]:
        """Unit edge directions ``e_k`` (rows), body frame, shape ``(3, 3)``."""
        return edge_directions()

    def entrance_vertices(self) -> NDArray[np.float64]:
        """Entrance-face vertices ``l sqrt(3) e_k`` (rows), body frame, mm, shape ``(3, 3)``."""
        return self.l * np.sqrt(3.0) * edge_directions()

    def side_normals(self) -> NDArray[np.float64]:
        """Outward unit normals of the entrance triangle's sides in body xy, shape ``(3, 2)``."""
        return np.stack([np.cos(SIDE_NORMAL_AZIMUTHS), np.sin(SIDE_NORMAL_AZIMUTHS)], -1)

    def face_normals(self) -> NDArray[np.float64]:
        """Inward unit normals ``f_k`` of the back faces (rows), body frame, shape ``(3, 3)``.

        With dihedral errors the Gram matrix ``f_i . f_j = sin(delta_k)`` (``k`` the third
        index; ``delta_k`` the error of the angle along edge ``e_k``); the normals are
        ``G^(1/2)`` applied in the ``e`` basis, so all three faces still pass through the apex
        and zero errors give ``f_k = e_k`` exactly.
        """
        delta = np.asarray(self.dihedral_errors_arcsec, float) * ARCSEC
        if not np.any(delta):
            return edge_directions()
        G = np.eye(3)
        for k in range(3):
            i, j = (k + 1) % 3, (k + 2) % 3
            G[i, j] = G[j, i] = np.sin(delta[k])
        w, V = np.linalg.eigh(G)
        return (V * np.sqrt(w)) @ V.T @ edge_directions()

    def entrance_normal(self) -> NDArray[np.float64]:
        """Outward unit normal of the (possibly wedged) entrance face, body frame, ``(3,)``."""
        w = self.wedge_arcsec * ARCSEC
        a = np.deg2rad(self.wedge_azimuth_deg)
        return np.array([np.sin(w) * np.cos(a), np.sin(w) * np.sin(a), np.cos(w)])


def edge_directions() -> NDArray[np.float64]:
    """Unit edge directions ``e_k`` of the cube corner (rows), body frame, shape ``(3, 3)``."""
    r = np.sqrt(2.0 / 3.0)
    return np.stack(
        [r * np.cos(EDGE_AZIMUTHS), r * np.sin(EDGE_AZIMUTHS), np.full(3, 1.0 / np.sqrt(3.0))], -1
    )
