"""The renderer: render parameters -> float32 irradiance image and JSON label.

Modules: :mod:`~cornersim.render.params` (:class:`RenderParams` and its validation, with
:mod:`~cornersim.render.budget`, the up-front memory estimate),
:mod:`~cornersim.render.variants` (Mitsuba variant choice, with :mod:`~cornersim.render.llvm`),
:mod:`~cornersim.render.renderer` (:func:`render`, the one entry point, and
:func:`render_paths`, the irradiance per path class of :mod:`~cornersim.render.paths`),
:mod:`~cornersim.render.label`, :mod:`~cornersim.render.scene`, :mod:`~cornersim.render.glass`,
:mod:`~cornersim.render.coatings`, and the specular integrator:
:mod:`~cornersim.render.integrator` (the Mitsuba plugin), :mod:`~cornersim.render.chain` (the
path chain through the faces, on :mod:`~cornersim.render.faces` and
:mod:`~cornersim.render.leaves`), :mod:`~cornersim.render.refine` (edge-cell refinement) and
:mod:`~cornersim.render.splat` (pure-numpy accumulation of leaves into pixels).

Importing the package does not import Mitsuba or Dr.Jit; :func:`select_variant` does.
"""

from cornersim.render.integrator import DEFAULT_ACCEPTANCE_DEG
from cornersim.render.label import make_label
from cornersim.render.params import RenderParams
from cornersim.render.refine import DEFAULT_REFINE
from cornersim.render.renderer import integrator_dict, render, render_paths, scene_spec
from cornersim.render.variants import select_variant

__all__ = [
    "DEFAULT_ACCEPTANCE_DEG",
    "DEFAULT_REFINE",
    "RenderParams",
    "integrator_dict",
    "make_label",
    "render",
    "render_paths",
    "scene_spec",
    "select_variant",
]
