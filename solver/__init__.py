"""solver: measure the returned-light polygon of a cube corner and invert it to orientation.

Stands alone on numpy, scipy and OpenCV (it never imports mitsuba, drjit or cornersim), so it
runs on real camera images on any machine. Angles are radians in the Python API and degrees at the
command line and in JSON; lengths are millimetres.
"""

from solver.conventions import (
    angles_from_rotation,
    canonical_gamma,
    quaternion_from_rotation,
    rotation_from_quaternion,
    rotation_matrix,
)
from solver.cube_corner import CubeCorner
from solver.errors import ApertureError, SolverError
from solver.forward import ReturnedPolygon, returned_polygon, returned_polygon_batch
from solver.metrics import angle_errors, geodesic_error, normal_error

__version__ = "0.1.0"

__all__ = [
    "ApertureError",
    "CubeCorner",
    "ReturnedPolygon",
    "SolverError",
    "angle_errors",
    "angles_from_rotation",
    "canonical_gamma",
    "geodesic_error",
    "normal_error",
    "quaternion_from_rotation",
    "returned_polygon",
    "returned_polygon_batch",
    "rotation_from_quaternion",
    "rotation_matrix",
]
