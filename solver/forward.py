"""The exact forward model: the polygon of light an ideal cube corner returns into the image.

Derivation (docs/model.md has it in full)
-----------------------------------------
The collimated beam travels along ``-z`` (world). In the body frame its direction is
``i = -R^T z``; refraction at the entrance face (normal ``+z_b``) keeps the tangential part
divided by ``n``: ``d_xy = i_xy / n``, ``d_z = -sqrt(1 - |d_xy|^2)``. Three reflections in the
mutually orthogonal back faces (planes through the apex) invert the ray through the apex, so a
ray entering the face at ``P`` leaves it at ``Q = 2 B - P`` with the direction reversed, where
``B = l d_xy / d_z`` is where the ray through the apex crosses the entrance plane. The returned
aperture is therefore the entrance triangle ``T`` intersected with its point reflection through
``B``; a ray whose exit point falls outside ``T`` does not come back. Since every side of ``T``
has a parallel side in ``2B - T``, the aperture is the intersection of three slabs centred on
``B``: for side ``k`` (outward normal ``m_k``, inradius ``d = l / sqrt 2``),
``|m_k . (x - B)| <= h_k`` with half-width ``h_k = d - m_k . B``. It is a centrally symmetric
hexagon, or a parallelogram where one slab is wider than the other two together
(``h_k >= h_{k+1} + h_{k+2}``, i.e. ``h_k >= 3 d / 2`` since the three sum to ``3 d``), and it
vanishes where some ``h_k <= 0``.

The light leaves the face parallel to ``+z`` (retroreflection), so the image is the orthographic
projection of the aperture: ``w = M x + c`` with ``M = R[:2, :2]``, ``c = l R[:2, 2] + t_xy``.
This map is affine, so slab lines stay lines (normal ``M^-T m``, distance ``h / |M^-T m|``),
the centroid maps to the centroid (``M B + c``) and areas scale by ``det M = cos theta``.

Line numbering
--------------
The six edge lines are numbered ``j = 0..5`` by the azimuth of their body normal,
``30 + 60 j`` degrees; line ``j`` belongs to side ``SLAB_OF_LINE[j]`` of the entrance triangle.
Line 4 (body normal 270 deg) is the image of the triangle's lower side, line 1 its opposite.
Because ``det M > 0`` the counter-clockwise order is kept in the image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.cube_corner import CubeCorner
from solver.errors import ApertureError, SolverError
from solver.forward_cut import returned_region

#: Body azimuth (radians) of the outward normal of each of the six edge lines.
LINE_NORMAL_AZIMUTHS = np.deg2rad(30.0 + 60.0 * np.arange(6))
#: Side of the entrance triangle (index into cube_corner.SIDE_NORMAL_AZIMUTHS) each line bounds.
SLAB_OF_LINE = np.array([1, 0, 2, 1, 0, 2])
#: +1 where the line is the triangle's own side, -1 where it is its point-reflected twin.
SIDE_OF_LINE = np.array([1, -1, 1, -1, 1, -1])

_LINE_NORMALS = np.stack([np.cos(LINE_NORMAL_AZIMUTHS), np.sin(LINE_NORMAL_AZIMUTHS)], -1)


@dataclass(frozen=True)
class PolygonBatch:
    """The returned-light polygons of a batch of poses; lengths in mm, world xy (image plane).

    Attributes
    ----------
    valid : ndarray of bool, shape (N,)
        The aperture exists (every slab half-width positive, tilt below 90 degrees).
    centroid : ndarray, shape (N, 2)
        Centroid of the polygon, which is also the image of the ray through the apex.
    line_normal : ndarray, shape (N, 6, 2)
        Outward unit normals of the six edge lines in the image.
    line_distance : ndarray, shape (N, 6)
        Distance of each line from the centroid.
    active : ndarray of bool, shape (N, 6)
        The line bounds the polygon (False for both lines of a slab wider than the other two
        together: the polygon is then a parallelogram).
    vertices : ndarray, shape (N, 6, 2)
        ``vertices[:, j]`` ends line ``j``: it is where line ``j`` meets the next active line
        (counter-clockwise). NaN where line ``j`` is inactive.
    area : ndarray, shape (N,)
        Polygon area, mm^2.
    half_width : ndarray, shape (N, 3)
        Slab half-widths ``h_k`` in the entrance plane, mm.
    apex_exit_body : ndarray, shape (N, 2)
        ``B``: where the ray through the apex crosses the entrance plane, body xy, mm.
    """

    valid: NDArray[np.bool_]
    centroid: NDArray[np.float64]
    line_normal: NDArray[np.float64]
    line_distance: NDArray[np.float64]
    active: NDArray[np.bool_]
    vertices: NDArray[np.float64]
    area: NDArray[np.float64]
    half_width: NDArray[np.float64]
    apex_exit_body: NDArray[np.float64]

    @property
    def line_offset(self) -> NDArray[np.float64]:
        """Signed offset of each line from the world origin: the line is ``normal . w = offset``."""
        return np.einsum("nji,ni->nj", self.line_normal, self.centroid) + self.line_distance

    @property
    def line_angle(self) -> NDArray[np.float64]:
        """Azimuth of each line's outward normal in the image, radians in [0, 2 pi)."""
        a = np.arctan2(self.line_normal[..., 1], self.line_normal[..., 0])
        return np.mod(a, 2.0 * np.pi)


@dataclass(frozen=True)
class ReturnedPolygon:
    """The returned-light polygon of one pose, in the image plane (world xy, mm).

    Edge ``i`` runs from ``vertices[i - 1]`` to ``vertices[i]``; both are counter-clockwise.

    Attributes
    ----------
    vertices : ndarray, shape (k, 2)
        Polygon vertices, counter-clockwise, k = 6 (hexagon) or 4 (parallelogram).
    centroid : ndarray, shape (2,)
    edge_normal_angles : ndarray, shape (k,)
        Azimuth of each edge's outward normal, radians in [0, 2 pi).
    edge_distances : ndarray, shape (k,)
        Distance of each edge's line from the centroid, mm.
    edge_lines : ndarray of int, shape (k,)
        The line number ``j`` (see module docstring) of each edge.
    area : float
        mm^2.
    """

    vertices: NDArray[np.float64]
    centroid: NDArray[np.float64]
    edge_normal_angles: NDArray[np.float64]
    edge_distances: NDArray[np.float64]
    edge_lines: NDArray[np.int_]
    area: float

    @property
    def n_edges(self) -> int:
        """Number of edges: 6 for a hexagon, 4 for a parallelogram."""
        return int(self.vertices.shape[0])


def refracted_direction_body(R: ArrayLike, n: float | ArrayLike) -> NDArray[np.float64]:
    """Direction of the beam inside the glass, body frame, for a beam travelling along -z.

    Parameters
    ----------
    R : array_like, shape (..., 3, 3)
    n : float or array_like
        Refractive index.

    Returns
    -------
    ndarray, shape (..., 3)
        Unit vector with negative z component (towards the apex).
    """
    R = np.asarray(R, float)
    n = np.asarray(n, float)
    incident = -R[..., 2, :]  # -R^T z
    dxy = incident[..., :2] / n[..., None]
    dz = -np.sqrt(np.maximum(1.0 - np.sum(dxy * dxy, axis=-1), 0.0))
    return np.concatenate([dxy, dz[..., None]], axis=-1)


def returned_polygon_batch(
    R: ArrayLike, l: float | ArrayLike, n: float | ArrayLike, t_xy: ArrayLike | None = None,  # noqa: E741
    cube: CubeCorner | None = None,
) -> PolygonBatch:
    """Returned-light polygons for a batch of poses (vectorised, no Python loop over poses).

    Parameters
    ----------
    R : array_like, shape (N, 3, 3) or (3, 3)
        Body-to-world rotations.
    l : float or array_like, shape (N,)
        Apex-to-entrance-face distance, mm.
    n : float or array_like, shape (N,)
        Refractive index.
    t_xy : array_like, shape (N, 2) or (2,), optional
        World xy position of the apex, mm (default the origin). Its z does not affect the image.
    cube : CubeCorner, optional
        A real corner whose region is three slabs about ``B`` (docs/cube_corners.md): a
        triangle or a hex cut centred on the apex, solid or hollow, with an entrance border,
        no wedge and no mount. Its slab half-widths replace the triangle's; ``l`` and ``n``
        must be its own.

    Returns
    -------
    PolygonBatch
        Invalid poses (no aperture) carry NaN geometry and ``valid = False``.
    """
    R = np.asarray(R, float)
    if R.ndim == 2:
        R = R[None]
    N = R.shape[0]
    l = np.broadcast_to(np.asarray(l, float), (N,))  # noqa: E741
    n = np.broadcast_to(np.asarray(n, float), (N,))
    t = np.zeros((N, 2)) if t_xy is None else np.broadcast_to(np.asarray(t_xy, float), (N, 2))

    d = refracted_direction_body(R, n)
    B = l[:, None] * d[:, :2] / d[:, 2:3]
    side_normals = CubeCorner().side_normals()  # (3, 2), independent of l and n
    h = (l / np.sqrt(2.0))[:, None] - B @ side_normals.T  # (N, 3)
    if cube is not None:
        h = _cube_half_widths(cube, l, n, B, h, side_normals)
    valid = np.all(h > 0, axis=-1) & (R[:, 2, 2] > 0)

    h_line = h[:, SLAB_OF_LINE]  # (N, 6)
    slab_active = h < (np.sum(h, axis=-1, keepdims=True) - h)  # h_k < h_{k+1} + h_{k+2}
    active = slab_active[:, SLAB_OF_LINE] & valid[:, None]

    # Vertex j: line j meets the next active line (j + 1, or j + 2 past an inactive one).
    nxt = np.arange(6)[None, :] + 1 + ~np.roll(active, -1, axis=1)
    nxt = np.mod(nxt, 6)
    u0 = np.broadcast_to(_LINE_NORMALS, (N, 6, 2))
    u1 = _LINE_NORMALS[nxt]
    h0 = h_line
    h1 = np.take_along_axis(h_line, nxt, axis=1)
    det = u0[..., 0] * u1[..., 1] - u0[..., 1] * u1[..., 0]
    x = (h0 * u1[..., 1] - h1 * u0[..., 1]) / det
    y = (u0[..., 0] * h1 - u1[..., 0] * h0) / det
    local = np.stack([x, y], -1)  # body xy relative to B

    M = R[:, :2, :2]
    c = l[:, None] * R[:, :2, 2] + t
    centroid = np.einsum("nij,nj->ni", M, B) + c
    vertices = np.einsum("nij,nkj->nki", M, local) + centroid[:, None, :]
    vertices = np.where(active[..., None], vertices, np.nan)

    detM = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    inv_t = np.stack(
        [np.stack([M[:, 1, 1], -M[:, 1, 0]], -1), np.stack([-M[:, 0, 1], M[:, 0, 0]], -1)], -2
    ) / detM[:, None, None]  # M^-T
    g = np.einsum("nij,kj->nki", inv_t, _LINE_NORMALS)  # (N, 6, 2)
    g_norm = np.linalg.norm(g, axis=-1)
    line_normal = g / g_norm[..., None]
    line_distance = h_line / g_norm

    # Shoelace over the six slots, an inactive slot repeating the vertex before it.
    filled = np.where(active[..., None], vertices, np.roll(vertices, 1, axis=1))
    rolled = np.roll(filled, -1, axis=1)
    cross = filled[..., 0] * rolled[..., 1] - filled[..., 1] * rolled[..., 0]
    area = 0.5 * np.sum(cross, axis=-1)

    nan2 = np.where(valid[:, None], 0.0, np.nan)
    return PolygonBatch(
        valid=valid,
        centroid=centroid + nan2,
        line_normal=line_normal + nan2[:, :, None],
        line_distance=np.where(valid[:, None], line_distance, np.nan),
        active=active,
        vertices=vertices,
        area=np.where(valid, area, np.nan),
        half_width=h,
        apex_exit_body=B,
    )


def _cube_half_widths(cube: CubeCorner, l: NDArray, n: NDArray, B: NDArray, h: NDArray,  # noqa: E741
                      m: NDArray) -> NDArray:
    """Slab half-widths of a slab-type real corner: its triangle's less the border, and the
    hexagon's ``a - u - |m_k . B|`` (hex ∩ its reflection through B is a slab about B)."""
    if not (np.all(l == cube.l) and np.all(n == cube.n)):
        raise SolverError("returned_polygon_batch: l and n must be the cube's own")
    if (cube.cut == "round" or cube.wedge_arcsec or cube.mount_diameter_mm is not None
            or any(cube.apex_offset_mm)):
        raise SolverError("returned_polygon_batch takes triangle and centred hex cuts without "
                          "wedge or mount; use solver.forward_cut.returned_region")
    u = cube.entrance_chamfer_mm
    if cube.cut == "triangle":
        return h - u
    # Hex normals at 30 + 60 j include +-m_k for every side normal m_k of the triangle.
    return np.minimum(h, cube.cut_inradius - u - np.abs(B @ m.T))


def returned_polygon(
    R: ArrayLike, cube: CubeCorner | None = None, t_xy: ArrayLike | None = None
) -> ReturnedPolygon:
    """The returned-light polygon of one pose.

    Parameters
    ----------
    R : array_like, shape (3, 3)
        Body-to-world rotation.
    cube : CubeCorner, optional
        Default: the seed paper's cube corner (l = 12.1 mm, n = 1.51).
    t_xy : array_like, shape (2,), optional
        World xy of the apex, mm.

    Raises
    ------
    ApertureError
        If the cube corner returns no light at this orientation.
    SolverError
        If ``cube``'s region is not a polygon (a round cut or a mount):
        :func:`solver.forward_cut.returned_region` describes it.

    Notes
    -----
    A corner other than the ideal triangle (docs/cube_corners.md) is handed to
    :func:`solver.forward_cut.returned_region`; its ``edge_lines`` are then -1 (the six-line
    numbering belongs to the ideal corner).
    """
    cube = cube or CubeCorner()
    R = np.asarray(R, float)
    if R.shape != (3, 3):
        raise SolverError(f"R must be a 3x3 rotation matrix, got shape {R.shape}")
    if not cube.is_ideal_triangle:
        return _polygon_of_region(R, cube, t_xy)
    batch = returned_polygon_batch(R, cube.l, cube.n, t_xy)
    if not batch.valid[0]:
        tilt = np.rad2deg(np.arctan2(np.hypot(R[0, 2], R[1, 2]), R[2, 2]))
        raise ApertureError(
            f"no returned light: the aperture vanishes at tilt {tilt:.3f} deg "
            f"for n = {cube.n:g} (every slab half-width must be positive)"
        )
    lines = np.flatnonzero(batch.active[0])
    return ReturnedPolygon(
        vertices=batch.vertices[0, lines],
        centroid=batch.centroid[0],
        edge_normal_angles=batch.line_angle[0, lines],
        edge_distances=batch.line_distance[0, lines],
        edge_lines=lines,
        area=float(batch.area[0]),
    )


def _polygon_of_region(R: NDArray, cube: CubeCorner, t_xy: ArrayLike | None) -> ReturnedPolygon:
    """The :class:`ReturnedPolygon` of a corner whose returned region is a polygon.

    The solver's line model: with dihedral errors it keeps the ideal faces' six lines (the
    region before the exact model of :mod:`solver.forward_dihedral_region`, bit for bit),
    which the inversions fit; ``returned_region`` gives the exact region."""
    from solver.forward_dihedral_region import ideal_faces

    region = returned_region(R, ideal_faces(cube), t_xy)
    if not region.straight:
        raise SolverError(f"the returned region of this {cube.cut} corner is not a polygon: "
                          "use solver.forward_cut.returned_region")
    # Edge i of a ReturnedPolygon ends at vertex i; region edge i starts at corner i.
    vertices = np.roll(region.corners, -1, axis=0)
    k = len(vertices)
    return ReturnedPolygon(
        vertices=vertices,
        centroid=region.centroid,
        edge_normal_angles=np.array([e[0] for e in region.edges]),
        edge_distances=np.array([e[1] for e in region.edges]),
        edge_lines=np.full(k, -1),
        area=region.area,
    )
