"""lsq for round and hex cuts: a fit of the image's outline and dark bands (docs/cube_corners.md,
section 11).

:mod:`~solver.outline.model`
    The exact coverage of the forward model's region (less its dark bands) on listed pixels.
:mod:`~solver.outline.fit`
    The start from the region's moments and the weighted Levenberg-Marquardt fit.
:mod:`~solver.outline.solve`
    The record of ``python -m solver solve``: the tilt sign, the roll (null where a round
    cut's outline cannot give it), the notes.
"""
