"""One dataset sample, end to end: pose -> render -> sense -> files.

:func:`make_sample` is the pure per-sample task every engine runs. Its inputs are the validated
config, the sample index and the output folder; everything random in it derives from
``(seed, index)``, so it writes the same bytes wherever and whenever it runs. The label is
written last: its presence marks the sample complete.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

from cornersim.dataset import layout
from cornersim.dataset.config import setting
from cornersim.dataset.nuisance import sample_nuisances
from cornersim.dataset.poses import noise_seed, sample_pose_draws


def render_params(config: dict[str, Any], pose_deg: tuple[float, float, float],
                  apex_xy_mm: tuple[float, float] = (0.0, 0.0)) -> Any:
    """The :class:`cornersim.render.RenderParams` of one sample of ``config``.

    ``apex_xy_mm`` is the sample's apex offset nuisance (world x, y of the apex, mm); the image
    centre does not follow it, so the polygon moves by it in the image.
    """
    from cornersim.render import DEFAULT_ACCEPTANCE_DEG, RenderParams

    cube, render = config["cube"], config["render"]
    phi, theta, gamma = pose_deg
    params = RenderParams(
        phi_deg=phi, theta_deg=theta, gamma_deg=gamma,
        t=(float(apex_xy_mm[0]), float(apex_xy_mm[1]), 0.0),
        l=cube["l_mm"],
        n=None if cube["glass"] else cube["n"],
        glass=cube["glass"] or None,
        wavelength_nm=cube["wavelength_nm"],
        coating=cube["coating"],
        ar_coating=cube["ar_coating"],
        acceptance_deg=render["acceptance_deg"] or DEFAULT_ACCEPTANCE_DEG,
        pixel_mm=render["pixel_mm"],
        width=render["width_px"],
        height=render["height_px"],
        center=(render["center_x_mm"], render["center_y_mm"]),
        integrator=render["integrator"],
        spp=render["spp"] or None,
        variant=None if render["variant"] == "auto" else render["variant"],
        seed=config["seed"],
    )
    if render["center_on"] == "polygon":
        params = dataclasses.replace(params, center=_polygon_centre(params))
    return params


def _polygon_centre(params: Any) -> tuple[float, float]:
    """World xy (mm) of the ideal returned-light polygon's centroid plus ``params.center``.

    Where no light returns, the apex (plus the offset).
    """
    import numpy as np

    from solver.forward import returned_polygon_batch

    batch = returned_polygon_batch(params.rotation(), params.l, params.index())
    c = batch.centroid[0] if batch.valid[0] else np.zeros(2)
    return float(c[0] + params.center[0]), float(c[1] + params.center[1])


def _pose(config: dict[str, Any], index: int) -> tuple[tuple[float, float, float], int]:
    """Sample ``index``'s pose (degrees) and the rotations drawn for it (``so3``: rejections)."""
    poses = config["poses"]
    if poses["distribution"] != "so3":
        return sample_pose_draws(poses, config["seed"], index)
    cube = render_params(config, (0.0, 0.0, 0.0))  # only its l and index matter here
    return sample_pose_draws(poses, config["seed"], index, cube.l, cube.index())


def write_preview(root: Path, index: int, dn: Any, label: dict[str, Any],
                  outline: bool = False) -> None:
    """Write sample ``index``'s 8-bit quick look (:func:`cornersim.preview.sample_preview`)."""
    from cornersim.io import write_image
    from cornersim.preview import sample_preview

    path = layout.preview_path(root, index)
    path.parent.mkdir(exist_ok=True)
    write_image(path, sample_preview(dn, label, outline))


def make_sample(config: dict[str, Any], index: int, out_dir: str) -> dict[str, Any]:
    """Make sample ``index`` of the dataset in ``out_dir``: its EXR, sensor image and label.

    The pixels come from :func:`cornersim.pipeline.run_sample` (pose -> scene -> render ->
    optics -> sense); this function only chooses the sample's parameters and writes its files.

    Returns
    -------
    dict
        ``index`` and the seconds spent per stage (``render``, ``sense``, ``write``); the
        timings go to ``dataset.json`` only, never into a sample's files.
    """
    from cornersim.io import write_exr, write_image, write_json
    from cornersim.pipeline import Exposure, SampleSpec, run_sample

    root = Path(out_dir)
    nuisance = sample_nuisances(config, index)
    pose, draws = _pose(config, index)
    frame_seed = noise_seed(config["seed"], index)
    preset, scale = config["sensor"]["preset"], config["sensor"]["exposure_scale"]
    apex = (0.0, 0.0)
    if nuisance is not None:
        preset, scale = nuisance["sensor_preset"], scale * nuisance["exposure_scale"]
        apex = (nuisance["apex_x_mm"], nuisance["apex_y_mm"])
    spec = SampleSpec(
        render=render_params(config, pose, apex),
        exposures=(Exposure(sensor=preset, seed=frame_seed, exposure_scale=scale),))
    result = run_sample(spec)
    frame = result.frames[0]
    t2 = time.perf_counter()
    write_exr(layout.linear_path(root, index), result.irradiance)
    image_name = layout.image_name(index, layout.image_suffix(frame.dn.dtype))
    write_image(root / image_name, frame.dn, frame.sensor["parameters"].get("bits"))
    label = dict(result.label)
    label["sensor"] = frame.sensor
    if nuisance is not None:
        label["nuisance"] = nuisance
    write_preview(root, index, frame.dn, label, setting(config, "preview", "outline"))
    label["sample"] = {
        "index": index,
        "dataset": config["name"],
        "dataset_seed": config["seed"],
        "noise_seed": frame_seed,
        "image": image_name,
        "linear": f"{layout.LINEAR}/{layout.stem(index)}.exr",
    }
    if config["poses"]["distribution"] == "so3":
        label["sample"]["pose_draws"] = draws
    write_json(layout.label_path(root, index), label)
    t3 = time.perf_counter()
    timing = result.timing_s
    return {"index": index, "timing_s": {"render": timing["render"] + timing["optics"],
                                         "sense": timing["sense"], "write": t3 - t2}}
