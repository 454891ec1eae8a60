"""What one sample of the pipeline is made of: its specification and its results.

:class:`SampleSpec` (a render, the optics, the exposures to sense, how to solve) goes into
:func:`cornersim.pipeline.run_sample`, :class:`SampleResult` (with one :class:`Frame` per
:class:`Exposure`) comes out; :data:`STAGES` names the stages in their fixed order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: The stages in their fixed order.
STAGES = ("pose", "scene", "render", "optics", "sense", "measure", "invert", "score")

#: The optics of a :class:`SampleSpec` that names none: the physical default, diffraction at
#: the render's stop (:func:`resolve_optics`).
DEFAULT_OPTICS = "diffraction"


@dataclass(frozen=True)
class Exposure:
    """One sensed frame of a sample.

    Attributes
    ----------
    sensor : str, Path or SensorParams
        Sensor preset name, TOML file or parameters (:func:`cornersim.sensor.resolve_sensor`).
    seed : int
        Temporal-noise seed of the frame.
    exposure_scale : float
        Multiplies the preset's exposure time.
    quantization_step : float or None
        The solver's quantisation step, DN (None: 1 for integer images, 0 for float ones).
    """

    sensor: Any = "default"
    seed: int = 0
    exposure_scale: float = 1.0
    quantization_step: float | None = None


@dataclass(frozen=True)
class SampleSpec:
    """Everything one sample depends on.

    Attributes
    ----------
    render : cornersim.render.RenderParams
        Pose, cube, camera grid and renderer settings.
    optics : solver.optics.OpticalSystem, str or None
        The imaging optics (:func:`resolve_optics`): a system, ``"diffraction"`` (the default:
        incoherent light, defocus on, the stop the render's acceptance half-angle, the render's
        wavelength), or ``None`` / ``"ideal"`` for the ideal geometric image.
    exposures : tuple of Exposure
        Frames to sense from the one render (none: stop after the optics).
    solve : solver.solve.SolveOptions or None
        How to measure and invert each frame (None: stop after sensing).
    """

    render: Any
    optics: Any = DEFAULT_OPTICS
    exposures: tuple[Exposure, ...] = ()
    solve: Any = None


@dataclass
class Frame:
    """One sensed frame and what became of it downstream.

    Attributes
    ----------
    exposure : Exposure
    dn : ndarray
        The digital image (uint8/uint16, float32 for a noise-free sensor).
    sensor : dict
        The label's ``"sensor"`` block.
    record : dict or None
        The solver's record (``status`` ``"ok"`` or ``"error"``), when solved.
    errors : dict or None
        Errors against the truth in radians (:func:`score_stage`), when solved ``"ok"``.
    """

    exposure: Exposure
    dn: NDArray
    sensor: dict[str, Any]
    record: dict[str, Any] | None = None
    errors: dict[str, float] | None = None


@dataclass
class SampleResult:
    """The outputs of :func:`run_sample`.

    Attributes
    ----------
    R : ndarray, shape (3, 3)
        True body-to-world rotation.
    irradiance : ndarray of float32, shape (H, W)
        The image at the sensor (after the optics stage).
    label : dict
        The render's label.
    frames : list of Frame
    timing_s : dict
        Seconds per stage that ran (``render``, ``optics``, ``sense``, ``solve``).
    """

    R: NDArray[np.float64]
    irradiance: NDArray[np.float32]
    label: dict[str, Any]
    frames: list[Frame] = field(default_factory=list)
    timing_s: dict[str, float] = field(default_factory=dict)
