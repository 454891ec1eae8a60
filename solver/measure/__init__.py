"""Sub-pixel measurement of the returned-light polygon in an image.

Method
------
1. Levels: a threshold halfway between low and high percentiles splits the image; the dark
   level ``b`` and the bright level ``a`` are the means of the pixels well outside and well
   inside the bright region (eroded / dilated masks), their spreads give the noise model
   ``var(I) = s_b^2 + (s_a^2 - s_b^2) (I - b) / (a - b)`` (Poisson plus read noise).
2. Polygon: the largest bright region's convex hull, simplified to its 4 or 6 long edges.
3. Edges: each edge is first located by the *area* method (in every pixel column or row
   crossing the edge the sum of normalised pixel values is the edge position, exact for box
   pixels), then refined by Gauss-Newton on the pixel values of a band along the edge, with
   the corners left out, against the pixel-integrated straight-edge model
   ``I = b + (a - b) F(s)``: ``F`` is the fraction of a box pixel (optionally blurred by a
   Gaussian of ``sigma`` pixels) inside the line at signed distance ``s`` from its centre,
   i.e. the distribution function of ``U(|cos|) + U(|sin|) + N(sigma)``. Weights follow the
   noise model; the covariance of (normal angle, offset) is the inverse Fisher matrix.

Lengths are mm in the world frame (image right +x, up +y) unless they say pixels.

Modules: :mod:`~solver.measure.profile` (edge profile model), :mod:`~solver.measure.polygon`
(finding the polygon), :mod:`~solver.measure.edges` (fitting one edge),
:mod:`~solver.measure.measurement` (:func:`measure_polygon` and its result),
:mod:`~solver.measure.sectors` (the edge model with one level per sector, opt-in).
"""

from solver.measure.edges import (
    BAND_HALF_WIDTH_PX,
    CORNER_CLEARANCE_PX,
    END_TRIM_PX,
    MIN_EDGE_PX,
)
from solver.measure.measurement import (
    LEVEL_BLUR_SIGMAS,
    MIN_CONTRAST_SNR,
    EdgeFit,
    PolygonMeasurement,
    measure_polygon,
)
from solver.measure.polygon import find_polygon
from solver.measure.profile import edge_profile

__all__ = [
    "BAND_HALF_WIDTH_PX", "CORNER_CLEARANCE_PX", "END_TRIM_PX", "LEVEL_BLUR_SIGMAS",
    "MIN_CONTRAST_SNR", "MIN_EDGE_PX", "EdgeFit", "PolygonMeasurement", "edge_profile",
    "find_polygon", "measure_polygon",
]
