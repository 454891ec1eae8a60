"""The composition: :func:`run_sample` runs one sample through the stages in their fixed order
(:mod:`cornersim.pipeline`)."""

from __future__ import annotations

import time

from cornersim.pipeline.imaging import (
    optics_grid,
    optics_label,
    optics_stage,
    resolve_optics,
    spectral_image,
    spectral_optics,
)
from cornersim.pipeline.samples import Frame, SampleResult, SampleSpec
from cornersim.pipeline.stages import (
    pose_stage,
    render_paths_stage,
    render_stage,
    score_stage,
    sense_stage,
    solve_stages,
)


def run_sample(spec: SampleSpec) -> SampleResult:
    """Run one sample through the stages in their fixed order (see the module docstring).

    Returns
    -------
    SampleResult
    """
    R = pose_stage(spec.render)
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    optics = spectral_optics(spec.render, resolve_optics(spec.render, spec.optics))
    render_params, k = optics_grid(spec.render, optics)
    spectral = optics is not None and optics.spectrum is not None
    if optics is not None and optics.coherent:
        irradiance, label = render_paths_stage(render_params)
    elif spectral:
        irradiance, label = spectral_image(render_params, optics, spec.render, k)
    else:
        irradiance, label = render_stage(render_params)
    t1 = time.perf_counter()
    if not spectral:
        irradiance = optics_stage(irradiance, optics, spec.render, k)
    if optics is not None:
        import dataclasses

        from cornersim.render import make_label

        camera = dataclasses.replace(spec.render, acceptance_deg=optics.acceptance_deg,
                                     wavelength_nm=spec.render.spectrum_center_nm())
        entry = label.get("spectrum")
        label = make_label(camera, label["variant"])
        if entry is not None:
            label["spectrum"] = entry
    label["optics"] = optics_label(optics, k, spec.render)
    t2 = time.perf_counter()
    timing["render"], timing["optics"] = t1 - t0, t2 - t1
    result = SampleResult(R=R, irradiance=irradiance, label=label, timing_s=timing)
    for exposure in spec.exposures:
        t3 = time.perf_counter()
        dn, sensor = sense_stage(irradiance, exposure)
        t4 = time.perf_counter()
        frame = Frame(exposure=exposure, dn=dn, sensor=sensor)
        if spec.solve is not None:
            frame.record = solve_stages(dn, spec.solve, exposure.quantization_step)
            frame.errors = score_stage(R, frame.record)
        timing["sense"] = timing.get("sense", 0.0) + (t4 - t3)
        timing["solve"] = timing.get("solve", 0.0) + (time.perf_counter() - t4)
        result.frames.append(frame)
    return result
