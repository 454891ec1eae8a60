"""Inversion of measured edge lines to orientation: weighted least squares on the exact model.

Layout
------
:mod:`~solver.invert.line_model`
    The six lines in closed form with their Jacobian; centroid radius; slab half-width.
:mod:`~solver.invert.features`, :mod:`~solver.invert.result`
    Input lines; statuses, their messages and :class:`InversionResult`.
:mod:`~solver.invert.matching`
    Measured lines to model lines ("slots") and the initial poses.
:mod:`~solver.invert.least_squares`
    Gauss-Newton and the batched Levenberg-Marquardt of the general path.
:mod:`~solver.invert.fast`, :mod:`~solver.invert.fast_model`
    The fast batch path (known apex, rows it can prove).
:mod:`~solver.invert.finalise`
    The one finalisation of both paths; :mod:`~solver.invert.inversion` drives them.

Parameters
----------
The fit runs over the tilt vector ``(x, y) = theta (cos phi, sin phi)`` and ``gamma`` (smooth
at ``theta = 0``, where ``phi`` is undefined) and, with a free apex position, ``t = (t_x, t_y)``.

Identifiability
---------------
The polygon's shape (its lines relative to its centroid) is the same for ``R`` and for the
mirror pose ``D R Rz(60 deg) D`` with ``D = diag(1, 1, -1)``, i.e. ``(phi + 180 deg, theta,
gamma + 60 deg)`` up to the 120-degree symmetry; only the centroid tells them apart, and only
when the apex position ``t`` is known (the centroid then lies on the tilt side at distance
``C(theta)``, the mirror's on the opposite side). ``invert_lines``'s default is ``t = (0, 0)``
known (docs/conventions.md); with ``t`` free (``t_xy=None``, the default of
:mod:`solver.solve`) both poses fit exactly, the one needing the smaller ``|t|`` is reported,
and it counts as resolved only where the mirror's apex ``t + 2 C(theta) u(phi)`` lies beyond
``apex_max_mm`` (and the reported one within it), by three standard deviations of the fitted
apex; elsewhere the status is :data:`AMBIGUOUS_TILT`.

Line matching: the initial pose comes from the centroid (``phi``, ``theta`` through
``C(theta)``) and from the edge directions (``psi`` modulo 60 degrees, two candidates); each
measured line is matched to the model line nearest in angle, the better candidate kept, then
Levenberg-Marquardt on all lines weighted by their covariances. Everything is vectorised over
the batch.
"""

from solver.invert.features import LineFeatures
from solver.invert.inversion import CHUNK, FAST_CHUNK, invert_lines
from solver.invert.line_model import (
    LineModel,
    centroid_radius,
    line_model,
    theta_from_centroid_radius,
)
from solver.invert.result import (
    AMBIGUOUS_TILT,
    BAD_INPUT,
    EXCESS_RESIDUAL,
    GOOD_STATUSES,
    MISFIT,
    MISFIT_CHI2,
    NO_APERTURE,
    NO_CONVERGENCE,
    OK,
    RESIDUAL_ALPHA,
    STATUS_TEXT,
    THETA_ZERO,
    InversionResult,
)

__all__ = [
    "AMBIGUOUS_TILT", "BAD_INPUT", "CHUNK", "EXCESS_RESIDUAL", "FAST_CHUNK", "GOOD_STATUSES",
    "MISFIT", "MISFIT_CHI2", "NO_APERTURE", "NO_CONVERGENCE", "OK", "RESIDUAL_ALPHA",
    "STATUS_TEXT", "THETA_ZERO",
    "InversionResult", "LineFeatures", "LineModel", "centroid_radius", "invert_lines",
    "line_model", "theta_from_centroid_radius",
]
