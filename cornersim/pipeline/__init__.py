"""The one pipeline: pose -> scene -> render -> optics -> sense -> measure -> invert -> score.

Every stage is a pure function on plain data (arrays, dataclasses, dicts); files are written
and read only by the adapters that call the pipeline (:mod:`cornersim.dataset.task`, the
``cornersim render`` command, the studies). :func:`run_sample` composes the stages in their
fixed order for one pose: one render, then any number of sensed frames (exposures), each
optionally measured, inverted and scored against the pose's truth. A study that senses the same
irradiance under several exposure rules asks for several exposures of one sample; a dataset asks
for one exposure and no solve.

Stage by stage
--------------
``pose``
    :func:`pose_stage`: the body-to-world rotation of the render parameters.
``scene``
    :func:`scene_stage`: the plain-data scene description (``SceneSpec``).
``render``
    :func:`render_stage`: irradiance (1.0 = the whole beam returned losslessly) and the label;
    for coherent optics :func:`render_paths_stage`, the irradiance per path class.
``optics``
    :func:`optics_stage`: the imaging optics between the returned light and the sensor. By
    default (:data:`DEFAULT_OPTICS`) the diffraction-limited stop of the render's acceptance,
    incoherent light, defocus on (:func:`resolve_optics`); ``None`` or ``"ideal"`` is the ideal
    geometric image (the irradiance unchanged).
``sense``
    :func:`sense_stage`: photons to digital numbers (EMVA 1288 noise chain).
``measure``
    :func:`measure_stage`: the sub-pixel edge lines of the polygon.
``invert``
    :func:`invert_stage`: the lines to the orientation (a solver record).
``score``
    :func:`score_stage`: the record's errors against the true rotation (radians).

Modules
-------
:mod:`~cornersim.pipeline.samples` (:class:`SampleSpec`, :class:`Exposure`, :class:`Frame`,
:class:`SampleResult`), :mod:`~cornersim.pipeline.stages` (the stages but the optics),
:mod:`~cornersim.pipeline.imaging` (the optics stage), :mod:`~cornersim.pipeline.window` (the
window the diffraction optics render: the frame and the light beyond it),
:mod:`~cornersim.pipeline.run`
(:func:`run_sample`). Every name is importable from ``cornersim.pipeline``.
"""

from cornersim.pipeline.imaging import (
    coherent_field,
    optics_grid,
    optics_label,
    optics_stage,
    phased_field,
    resolve_optics,
    spectral_image,
    spectral_optics,
)
from cornersim.pipeline.run import run_sample
from cornersim.pipeline.samples import (
    DEFAULT_OPTICS,
    STAGES,
    Exposure,
    Frame,
    SampleResult,
    SampleSpec,
)
from cornersim.pipeline.stages import (
    invert_stage,
    measure_stage,
    pose_stage,
    render_paths_stage,
    render_stage,
    scene_stage,
    score_stage,
    sense_stage,
    solve_stages,
)

__all__ = [
    "DEFAULT_OPTICS", "STAGES", "Exposure", "Frame", "SampleResult", "SampleSpec",
    "coherent_field", "invert_stage", "measure_stage", "optics_grid", "optics_label",
    "optics_stage", "phased_field", "pose_stage", "render_paths_stage", "render_stage",
    "resolve_optics", "run_sample", "scene_stage", "score_stage", "sense_stage",
    "solve_stages", "spectral_image", "spectral_optics",
]
