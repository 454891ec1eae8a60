"""Mitsuba 3 scene of the solid glass cube corner under coaxial collimated light.

The scene is a plain Mitsuba scene dictionary (``mi.load_dict``):

* ``cube_entrance``: the entrance face, one triangle (outward normal ``R z_b``), a smooth
  ``dielectric`` (``int_ior = n``, ``ext_ior = 1``);
* ``cube_back``: the three back faces, three triangles through the apex (outward normals
  ``-R e_k``), ``dielectric`` when uncoated (total internal reflection) or a ``twosided``
  ``conductor`` with the metal's index relative to the glass when coated;
* ``sensor``: an ``orthographic`` camera looking along -z with the pixel grid of
  docs/conventions.md (``hdrfilm`` W x H, ``box`` reconstruction filter);
* for the stock ``path`` integrator only, ``source``: a disk area emitter of unit radiance far
  up the +z axis whose angular radius is the acceptance half-angle. It stands in for the
  collimated source (a delta that path tracing cannot hit); by reciprocity a camera path that
  leaves the cube within the acceptance cone of +z hits it, and its value is that path's
  throughput, the same normalisation as the specular integrator.

The same scene also exists as XML for ``mi.load_file`` (``scenes/cube_corner.xml``).
Mesh vertices are computed in float64 and stored in world coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.cube_corner import DEFAULT_L_MM, DEFAULT_N, CubeCorner, edge_directions

#: Height (mm) of the orthographic camera above the cube corner's top.
CAMERA_CLEARANCE_MM = 10.0
#: Distance (mm) of the path integrator's stand-in source disk from the origin. At 1e6 mm the
#: disk's angular radius varies by < 3e-5 relative over a 30 mm wide image.
SOURCE_DISTANCE_MM = 1.0e6


@dataclass(frozen=True)
class SceneSpec:
    """Everything a scene is built from. Lengths in mm, angles in degrees.

    Parameters
    ----------
    R : ndarray, shape (3, 3)
        Body-to-world rotation.
    t : ndarray, shape (3,)
        World position of the apex.
    l : float
        Apex-to-entrance-face distance.
    n : float
        Glass refractive index.
    metal_index : complex or None
        Complex index of the back-face metal coating (None: uncoated, TIR).
    ar : bool
        AR-coated entrance face (the stock path integrator cannot model it).
    width, height : int
    pixel_mm : float
    center : tuple of float
        World (x, y) at the image centre.
    acceptance_deg : float
        Acceptance half-angle of the telecentric stop.
    spp : int
    seed : int
    cube : CubeCorner or None
        A real corner: its back-face normals (dihedral errors), wedged entrance face and
        hollow entrance (an open aperture) shape the meshes; the cut, chamfers and mount are
        the specular chain's (:mod:`cornersim.render.cuts`). None: the ideal corner.
    """

    R: NDArray[np.float64]
    t: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    l: float = DEFAULT_L_MM  # noqa: E741
    n: float = DEFAULT_N
    metal_index: complex | None = None
    ar: bool = False
    width: int = 1024
    height: int = 1024
    pixel_mm: float = 0.02
    center: tuple[float, float] = (0.0, 0.0)
    acceptance_deg: float = 0.5
    spp: int = 1
    seed: int = 0
    cube: CubeCorner | None = None


def real_entrance_vertices(cube: CubeCorner) -> NDArray[np.float64]:
    """Body positions of the three entrance vertices of a corner with dihedral errors or a
    wedge, (3, 3): each edge is the line through the apex where two back faces (normals
    :meth:`CubeCorner.face_normals`) meet, and ends on the (wedged) entrance plane through
    ``(0, 0, l)``."""
    f = cube.face_normals()
    nw = cube.entrance_normal()
    e0 = edge_directions()
    out = []
    for k in range(3):
        e = np.cross(f[(k + 1) % 3], f[(k + 2) % 3])
        e *= np.sign(e @ e0[k]) / np.linalg.norm(e)
        out.append(e * (cube.l * nw[2]) / (nw @ e))
    return np.array(out)


def cube_vertices_world(
    R: NDArray[np.float64], t: NDArray[np.float64], l: float,  # noqa: E741
    cube: CubeCorner | None = None,
) -> NDArray[np.float64]:
    """World positions of the apex and the three entrance vertices ``l sqrt 3 e_k``, (4, 3)
    (with ``cube``'s dihedral errors and wedge, :func:`real_entrance_vertices`)."""
    body = np.vstack([np.zeros(3), l * np.sqrt(3.0) * edge_directions()])
    if cube is not None and (any(cube.dihedral_errors_arcsec) or cube.wedge_arcsec):
        body = np.vstack([np.zeros(3), real_entrance_vertices(cube)])
    return body @ np.asarray(R, float).T + np.asarray(t, float)


def face_indices() -> tuple[NDArray[np.uint32], NDArray[np.uint32]]:
    """Triangles (indices into :func:`cube_vertices_world`) of the entrance face and of the
    three back faces, wound so that the geometric normals point out of the glass."""
    entrance = np.array([[1, 2, 3]], np.uint32)  # e_0, e_1, e_2 at 90, 210, 330 deg: ccw from +z
    e = edge_directions()
    back = []
    for k in range(3):
        a, b = (k + 1) % 3, (k + 2) % 3
        # The face opposite edge e_k is spanned by e_a, e_b; its outward normal is -e_k.
        if np.dot(np.cross(e[a], e[b]), e[k]) > 0:
            a, b = b, a
        back.append([0, a + 1, b + 1])
    return entrance, np.array(back, np.uint32)


def _mesh(mi: Any, name: str, vertices: NDArray, faces: NDArray, bsdf: Any) -> Any:
    props = mi.Properties()
    props["bsdf"] = bsdf
    props["face_normals"] = True
    used = np.unique(faces)
    remap = np.zeros(vertices.shape[0], np.uint32)
    remap[used] = np.arange(used.size, dtype=np.uint32)
    mesh = mi.Mesh(name, int(used.size), int(faces.shape[0]), props=props)
    params = mi.traverse(mesh)
    if mi.variant().startswith("scalar"):
        import drjit as dr

        fbuf, ubuf = dr.scalar.ArrayXf, dr.scalar.ArrayXu
    else:
        fbuf, ubuf = mi.Float, mi.UInt32
    params["vertex_positions"] = fbuf(vertices[used].astype(np.float32).ravel())
    params["faces"] = ubuf(remap[faces].ravel())
    params.update()
    return mesh


def sensor_to_world(spec: SceneSpec, z_camera: float) -> NDArray[np.float64]:
    """The orthographic camera's ``to_world`` (4 x 4) for the conventions' pixel grid.

    Mitsuba's orthographic camera maps film x in [0, 1] to camera x from +1 to -1 and film y
    in [0, 1] to camera y from +1/aspect to -1/aspect, looking along camera +z. Scaling by
    ``(-W p / 2, W p / 2, -1)`` turns that into world x growing to the right, y up, looking
    along -z, one pixel per ``p``.
    """
    s = 0.5 * spec.width * spec.pixel_mm
    m = np.diag([-s, s, -1.0, 1.0])
    m[:3, 3] = [spec.center[0], spec.center[1], z_camera]
    return m


def bsdf_dicts(spec: SceneSpec) -> tuple[dict, dict]:
    """Mitsuba BSDF dictionaries of the entrance face and of the back faces."""
    glass = {"type": "dielectric", "int_ior": float(spec.n), "ext_ior": 1.0}
    if spec.cube is not None and spec.cube.hollow:
        glass = {"type": "null"}  # an open aperture; the mirrors are metal in air
    if spec.metal_index is None:
        return glass, dict(glass)
    m = complex(spec.metal_index)
    metal = {"type": "twosided", "bsdf": {
        "type": "conductor", "eta": m.real / spec.n, "k": m.imag / spec.n}}
    return glass, metal


def scene_dict(spec: SceneSpec, integrator: str = "specular") -> dict[str, Any]:
    """The scene as a Mitsuba dictionary. Needs ``mi.set_variant`` to have been called.

    Parameters
    ----------
    spec : SceneSpec
    integrator : {"specular", "path"}
        ``path`` adds the stand-in source disk.
    """
    import mitsuba as mi

    V = cube_vertices_world(spec.R, spec.t, spec.l, spec.cube)
    ent_faces, back_faces = face_indices()
    ent_bsdf, back_bsdf = bsdf_dicts(spec)
    z_cam = float(V[:, 2].max() + CAMERA_CLEARANCE_MM)
    pixel_format = "luminance"
    scene: dict[str, Any] = {
        "type": "scene",
        "cube_entrance": _mesh(mi, "cube_entrance", V, ent_faces, mi.load_dict(ent_bsdf)),
        "cube_back": _mesh(mi, "cube_back", V, back_faces, mi.load_dict(back_bsdf)),
        "sensor": {
            "type": "orthographic",
            "to_world": mi.ScalarTransform4f(sensor_to_world(spec, z_cam)),
            "near_clip": 1e-3,
            "far_clip": z_cam - float(V[:, 2].min()) + 100.0,
            "film": {"type": "hdrfilm", "width": int(spec.width), "height": int(spec.height),
                     "rfilter": {"type": "box"}, "pixel_format": pixel_format,
                     "component_format": "float32"},
            "sampler": {"type": "independent", "sample_count": int(spec.spp),
                        "seed": int(spec.seed)},
        },
    }
    if integrator == "path":
        scene["source"] = source_dict(spec.acceptance_deg)
    return scene


def source_dict(acceptance_deg: float) -> dict[str, Any]:
    """The stand-in source: a unit-radiance disk facing -z, subtending the acceptance cone."""
    import mitsuba as mi

    radius = SOURCE_DISTANCE_MM * np.tan(np.deg2rad(acceptance_deg))
    flip = np.diag([radius, -radius, -1.0, 1.0])  # normal (0, 0, 1) -> (0, 0, -1)
    flip[2, 3] = SOURCE_DISTANCE_MM
    return {"type": "disk", "to_world": mi.ScalarTransform4f(flip),
            "emitter": {"type": "area", "radiance": {"type": "uniform", "value": 1.0}}}


def load_scene(spec: SceneSpec, integrator: str = "specular") -> Any:
    """Build and load the scene (``mi.load_dict``)."""
    import mitsuba as mi

    return mi.load_dict(scene_dict(spec, integrator))
