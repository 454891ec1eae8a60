"""``cornersim study tolerance``: the bias of the solved angles against each imperfection.

For each imperfection of a real cube corner alone (docs/cube_corners.md), each magnitude and
each of three poses, the exact returned region of the imperfect corner is measured as lines
(:mod:`cornersim.study.tolerance.bias`) and solved by the lsq solver and the seed's method,
both assuming the ideal seed corner (or the wrong ``n`` / ``l`` of the row). With no noise and
exact lines, the error is the bias the imperfection causes. docs/study.md, "Tolerances of real
cube corners", states the model, its limits and the table.
"""

from cornersim.study.tolerance.cli import register

__all__ = ["register"]
