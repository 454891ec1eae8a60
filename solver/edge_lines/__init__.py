"""Orientation from the three edge lines (the seed's first approach, Bridges et al.).

Modules: :mod:`~solver.edge_lines.angles` (the seed's P, Y, R and the conversions),
:mod:`~solver.edge_lines.model` (system (1) as printed, refraction-corrected, and from the
geometry), :mod:`~solver.edge_lines.closed_form` (the closed form and Newton),
:mod:`~solver.edge_lines.search` (the refraction-corrected roots),
:mod:`~solver.edge_lines.solve` (every root of three slopes) and
:mod:`~solver.edge_lines.polygon` (the lines CC', DD', EE' of a measured hexagon).
docs/edge_lines.md derives them.
"""

from solver.edge_lines.solve import EdgeLineSolution, solve_line_angles, solve_slopes

__all__ = ["EdgeLineSolution", "solve_line_angles", "solve_slopes"]
