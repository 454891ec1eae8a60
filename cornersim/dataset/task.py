"""One dataset sample, end to end: pose -> render -> sense -> encoded files.

:func:`compute_sample` is the pure per-sample task every engine runs: from the validated config,
the sample index and the resolved sensor it returns the sample's files as bytes, keyed by their
path relative to the dataset folder. It touches no file system, so it runs alike on any node of
a cluster. Everything random in it derives from ``(seed, index)``, so it gives the same bytes
wherever and whenever it runs. :func:`write_sample` is the one writer, run by the driver only:
each file atomically, the label last (its presence marks the sample complete).
:func:`make_sample` is the two in a row.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

from cornersim.dataset import layout
from cornersim.dataset.config import optical_system, setting
from cornersim.dataset.imperfections import cube_corner, sample_imperfections
from cornersim.dataset.nuisance import sample_nuisances
from cornersim.dataset.poses import noise_seed, sample_pose_draws


def render_params(config: dict[str, Any], pose_deg: tuple[float, float, float],
                  apex_xy_mm: tuple[float, float] = (0.0, 0.0), cube_corner: Any = None) -> Any:
    """The :class:`cornersim.render.RenderParams` of one sample of ``config``.

    ``apex_xy_mm`` is the sample's apex offset nuisance (world x, y of the apex, mm); the image
    centre does not follow it, so the polygon moves by it in the image. ``cube_corner`` is the
    sample's imperfect :class:`~solver.cube_corner.CubeCorner`
    (:mod:`cornersim.dataset.imperfections`), None for the ideal one.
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
        polarization=setting(config, "polarization", "source") or None,
        analyzer=setting(config, "polarization", "analyzer") or None,
        waveplate=setting(config, "polarization", "waveplate") or None,
        spectrum=setting(config, "spectrum", "source") or None,
        spectrum_nodes=setting(config, "spectrum", "nodes"),
    )
    if cube_corner is not None:
        params = dataclasses.replace(params, cube=cube_corner)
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


def resolve_dataset_sensor(config: dict[str, Any]) -> Any:
    """The :class:`~cornersim.sensor.params.SensorParams` of ``config`` (its preset or file).

    The driver resolves it once and hands the parameters to every task, so a sensor TOML file
    needs to exist on the driver's machine only.
    """
    from cornersim.sensor import resolve_sensor

    return resolve_sensor(config["sensor"]["preset"])


def compute_sample(config: dict[str, Any], index: int, sensor: Any = None) -> dict[str, Any]:
    """Compute sample ``index`` of the dataset: its EXR, sensor image, preview and label, as bytes.

    The pixels come from :func:`cornersim.pipeline.run_sample` (pose -> scene -> render ->
    optics -> sense); this function chooses the sample's parameters (pose, nuisances) and
    encodes its files.

    Parameters
    ----------
    config : dict
        The validated config.
    index : int
        Sample index.
    sensor : SensorParams, optional
        The resolved sensor (:func:`resolve_dataset_sensor`); by default resolved here. A
        per-sample sensor nuisance overrides it.

    Returns
    -------
    dict
        ``index``; ``files``: path relative to the dataset folder -> bytes, the label last;
        ``timing_s``: seconds per stage (``render``, ``sense``, ``encode``), which go to
        ``dataset.json`` only, never into a sample's files.
    """
    from cornersim.io import encode_exr, encode_image, json_text
    from cornersim.pipeline import Exposure, SampleSpec, run_sample
    from cornersim.preview import sample_preview

    if sensor is None:
        sensor = resolve_dataset_sensor(config)
    nuisance = sample_nuisances(config, index)
    imperfect = sample_imperfections(config, index)
    pose, draws = _pose(config, index)
    frame_seed = noise_seed(config["seed"], index)
    scale = config["sensor"]["exposure_scale"]
    apex = (0.0, 0.0)
    if nuisance is not None:
        sensor, scale = nuisance["sensor_preset"], scale * nuisance["exposure_scale"]
        apex = (nuisance["apex_x_mm"], nuisance["apex_y_mm"])
    optics = optical_system(config)
    if nuisance is not None and optics is not None:
        optics = dataclasses.replace(optics, focus_mm=optics.focus_mm + nuisance["focus_mm"])
    params = render_params(config, pose, apex)
    if imperfect is not None:
        params = render_params(config, pose, apex, cube_corner(config, imperfect, params.index()))
    spec = SampleSpec(
        render=params, optics=optics,
        exposures=(Exposure(sensor=sensor, seed=frame_seed, exposure_scale=scale),))
    result = run_sample(spec)
    frame = result.frames[0]
    t2 = time.perf_counter()
    suffix = layout.image_suffix(frame.dn.dtype)
    image_name = layout.image_name(index, suffix)
    linear_name = layout.linear_name(index)
    label = dict(result.label)
    label["sensor"] = frame.sensor
    if nuisance is not None:
        label["nuisance"] = nuisance
    if imperfect is not None:
        label["imperfections"] = imperfect
    preview = sample_preview(frame.dn, label, setting(config, "preview", "outline"))
    label["sample"] = {
        "index": index,
        "dataset": config["name"],
        "dataset_seed": config["seed"],
        "noise_seed": frame_seed,
        "image": image_name,
        "linear": linear_name,
    }
    if config["poses"]["distribution"] == "so3":
        label["sample"]["pose_draws"] = draws
    preview_name = f"{layout.PREVIEWS}/{layout.stem(index)}.png"
    files = {
        linear_name: encode_exr(result.irradiance),
        image_name: encode_image(frame.dn, suffix, image_name,
                                 frame.sensor["parameters"].get("bits")),
        preview_name: encode_image(preview, ".png", preview_name),
        layout.label_name(index): json_text(label).encode("utf-8"),
    }
    timing = result.timing_s
    return {"index": index, "files": files,
            "timing_s": {"render": timing["render"] + timing["optics"],
                         "sense": timing["sense"], "encode": time.perf_counter() - t2}}


def write_sample(root: str | os.PathLike, files: dict[str, bytes]) -> float:
    """Write one sample's files under ``root``, each atomically, labels last; return seconds.

    This is the only place dataset samples are written, whichever engine computed them.

    Raises
    ------
    CornersimError
        For a path that leaves ``root`` or a failed write (one line; nothing partial stays).
    """
    from cornersim.atomic import write_bytes_atomic
    from cornersim.errors import CornersimError

    t0 = time.perf_counter()
    root = Path(root)
    labels_last = sorted(files, key=lambda name: name.startswith(f"{layout.LABELS}/"))
    for name in labels_last:
        rel = Path(name)
        if rel.is_absolute() or ".." in rel.parts:
            raise CornersimError(f"sample file {name!r} is not inside the dataset folder")
        try:
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CornersimError(f"cannot write {root / rel}: {exc.strerror}") from None
        write_bytes_atomic(root / rel, files[name])
    return time.perf_counter() - t0


def make_sample(config: dict[str, Any], index: int, out_dir: str) -> dict[str, Any]:
    """Compute sample ``index`` and write its files in ``out_dir`` (both steps in this process).

    Returns
    -------
    dict
        ``index`` and the seconds spent per stage (``render``, ``sense``, ``encode``,
        ``write``).
    """
    result = compute_sample(config, index)
    timing = dict(result["timing_s"])
    timing["write"] = write_sample(out_dir, result["files"])
    return {"index": index, "timing_s": timing}
