"""The pipeline's stages other than the optics: each a thin, pure call into the module that
does the work (:mod:`cornersim.render`, :mod:`cornersim.sensor`, :mod:`solver.solve`,
:mod:`cornersim.scoring`); the optics stage is :mod:`cornersim.pipeline.imaging`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from cornersim.pipeline.samples import Exposure


def pose_stage(params: Any) -> NDArray[np.float64]:
    """Body-to-world rotation of the render parameters' pose."""
    return params.rotation()


def scene_stage(params: Any) -> Any:
    """The plain-data scene description of the render parameters."""
    from cornersim.render import scene_spec

    return scene_spec(params)


def render_stage(params: Any) -> tuple[NDArray[np.float32], dict[str, Any]]:
    """Render the returned light: float32 irradiance (H, W) and the label."""
    from cornersim.render import render

    return render(params)


def render_paths_stage(params: Any) -> tuple[dict[str, NDArray[np.float32]], dict[str, Any]]:
    """Render the returned light per path class (for coherent optics) and the label."""
    from cornersim.render import render_paths

    return render_paths(params)


def sense_stage(irradiance: NDArray[np.float32], exposure: Exposure
                ) -> tuple[NDArray, dict[str, Any]]:
    """Sense the irradiance with the exposure's camera: DN image and the label's sensor block."""
    from cornersim.sensor import apply_sensor

    return apply_sensor(irradiance, exposure.sensor, exposure.seed, exposure.exposure_scale)


def measure_stage(dn: NDArray, options: Any, quantization_step: float | None = None) -> Any:
    """Measure the polygon's edge lines (:class:`solver.measure.PolygonMeasurement`).

    Raises
    ------
    solver.errors.SolverError
        When the image cannot be measured.
    """
    from solver.solve import measure_array

    return measure_array(dn, options, quantization_step)


def invert_stage(measurement: Any, options: Any, name: str = "<array>") -> dict[str, Any]:
    """Invert a measurement to the orientation: the solver's ``"ok"`` record.

    Raises
    ------
    solver.errors.SolverError
        When the lines do not give a pose.
    """
    from solver.solve import solve_measurement

    return solve_measurement(measurement, options, name)


def solve_stages(dn: NDArray, options: Any, quantization_step: float | None = None,
                 name: str = "<array>") -> dict[str, Any]:
    """Measure, then invert; a failure of either is the record's ``"error"`` (never raises)."""
    from solver.solve import guarded_record

    return guarded_record(
        lambda: invert_stage(measure_stage(dn, options, quantization_step), options, name),
        name, options.method)


def score_stage(R_true: NDArray[np.float64], record: dict[str, Any]) -> dict[str, float] | None:
    """Errors of a record against the truth, radians (None when the record is not ``"ok"``)."""
    from cornersim.scoring import record_errors

    if record.get("status") != "ok":
        return None
    return record_errors(R_true, record)
