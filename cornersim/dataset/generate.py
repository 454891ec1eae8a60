"""``cornersim generate``: make a labelled dataset, resumably and reproducibly.

Every sample's pose and noise come from ``(seed, index)`` through ``numpy.random.SeedSequence``,
and every file is written atomically, so any worker count, engine, shard or resumed run gives
the same bytes. Tasks compute and encode samples wherever the engine runs them; this process
alone writes them (:func:`cornersim.dataset.task.write_sample`), holding the folder's lock.
Timings and host facts go only to ``dataset.json``.
"""

from __future__ import annotations

import contextlib
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from cornersim.atomic import remove_temporaries, write_text_atomic
from cornersim.dataset import layout
from cornersim.dataset.card import write_card
from cornersim.dataset.config import setting
from cornersim.dataset.engines import check_engine, run_tasks
from cornersim.dataset.imperfections import check_config as check_imperfections
from cornersim.dataset.lock import LOCK_NAME, folder_lock
from cornersim.dataset.manifest import MANIFEST, sha256_file, write_manifest
from cornersim.dataset.poses import pose_count
from cornersim.dataset.table import label_row, write_parquet
from cornersim.errors import CornersimError
from cornersim.io import json_text, read_json, write_json
from cornersim.sensor.presets import is_sensor_file

#: Most samples one dataset may hold: sample files are named by six-digit indices.
MAX_SAMPLES = 1_000_000


def default_count(config: dict[str, Any]) -> int:
    """Samples of ``config`` when ``-n`` is not given: a grid's or list's size, else ``samples``."""
    return pose_count(config["poses"]) or config["samples"]


def check_count(n: int, what: str = "-n") -> None:
    """Refuse a sample count outside ``[1, MAX_SAMPLES]`` (one line, before any work)."""
    if n < 1:
        raise CornersimError(f"{what} must be at least 1, got {n}")
    if n > MAX_SAMPLES:
        raise CornersimError(f"{what} must be at most {MAX_SAMPLES} (sample files are named by "
                             f"six-digit indices), got {n}")


def input_files(config: dict[str, Any]) -> dict[str, Path]:
    """The files ``config`` refers to by path, keyed ``section.key``: the sensor TOML files of
    ``sensor.preset`` and of the ``nuisance.sensor_preset`` distribution (``[i]`` per choice)."""
    out: dict[str, Path] = {}
    preset = config["sensor"]["preset"]
    if is_sensor_file(preset):
        out["sensor.preset"] = Path(preset)
    dist = setting(config, "nuisance", "sensor_preset")
    for form, value in (dist or {}).items():
        values = value if isinstance(value, list) else [value]
        for i, v in enumerate(values):
            if is_sensor_file(v):
                key = f"nuisance.sensor_preset.{form}" + (f"[{i}]" if isinstance(value, list)
                                                          else "")
                out[key] = Path(v)
    return out


def input_hashes(config: dict[str, Any]) -> dict[str, dict[str, str]]:
    """``section.key`` -> path and SHA-256 of the content of every file ``config`` refers to.

    Raises
    ------
    CornersimError
        When such a file cannot be read.
    """
    return {key: {"path": str(path), "sha256": sha256_file(path)}
            for key, path in input_files(config).items()}


def _read_record(path: Path) -> dict[str, Any]:
    try:
        record = read_json(path, "config record")
    except CornersimError as exc:
        if "not a JSON object" in str(exc):
            raise CornersimError(f"cannot resume: {path} is not a cornersim config record") \
                from None
        raise CornersimError(f"cannot resume: {exc}") from None
    inputs = record.get("inputs", {})
    if (not isinstance(record.get("samples"), int)
            or not isinstance(inputs, dict)
            or not all(isinstance(v, dict) for v in inputs.values())):
        raise CornersimError(f"cannot resume: {path} is not a cornersim config record")
    return record


def prepare_output(root: Path, config: dict[str, Any], n: int | None, resume: bool,
                   inputs: dict[str, dict[str, str]] | None = None) -> tuple[int, list[int]]:
    """Check the (locked, existing) output folder; return the sample count and indices to make.

    Parameters
    ----------
    root : Path
        The dataset folder; the caller holds its lock (:mod:`cornersim.dataset.lock`).
    config : dict
        The validated config.
    n : int or None
        Samples asked for; None for the recorded count on resume, else the config's.
    resume : bool
        Continue the dataset in ``root``.
    inputs : dict, optional
        :func:`input_hashes` of ``config`` (computed here when not given).

    Raises
    ------
    CornersimError
        If the folder is not empty and ``resume`` is false; was made with another config, other
        referenced file contents or another sample count; or cannot be written.
    """
    inputs = input_hashes(config) if inputs is None else inputs
    if any(p.name != LOCK_NAME for p in root.iterdir()) and not resume:
        raise CornersimError(f"{root} is not empty; use --resume to continue it")
    try:
        for sub in (layout.IMAGES, layout.LINEAR, layout.LABELS):
            (root / sub).mkdir(parents=True, exist_ok=True)
        probe = root / ".write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise CornersimError(f"cannot write to {root}: {exc.strerror}") from None
    recorded = root / layout.CONFIG_JSON
    if resume and recorded.exists():
        before = _read_record(recorded)
        if before.get("config") != config:
            raise CornersimError(f"{root} was made with another config; resume needs the same")
        old_inputs = before.get("inputs", {})
        for key in sorted(set(inputs) | set(old_inputs)):
            path = inputs.get(key, old_inputs.get(key, {})).get("path", "?")
            if key not in old_inputs:
                raise CornersimError(f"{root} records no content hash of its {key} file {path} "
                                     "(made by an older cornersim); resume cannot check it")
            if old_inputs[key].get("sha256") != inputs.get(key, {}).get("sha256"):
                raise CornersimError(f"{root} was made with another {key} file: the content of "
                                     f"{path} changed since; resume needs the same")
        held = before["samples"]
        if n is not None and n != held:
            made = sum(layout.label_path(root, i).exists() for i in range(held))
            raise CornersimError(f"{root} holds a dataset of {held} samples ({made} made); "
                                 f"--resume finishes it: leave out -n or give -n {held}")
        n = held
    n = default_count(config) if n is None else n
    check_count(n)
    remove_temporaries(root)
    record: dict[str, Any] = {"config": config, "samples": n}
    if inputs:
        record["inputs"] = inputs
    write_json(recorded, record)
    return n, [i for i in range(n) if not layout.label_path(root, i).exists()]


def versions() -> dict[str, str]:
    """Versions of the packages that decide a sample's bytes."""
    import numpy

    from cornersim import __version__

    out = {"cornersim": __version__, "numpy": numpy.__version__}
    try:
        import drjit
        import mitsuba

        out.update(mitsuba=mitsuba.__version__, drjit=drjit.__version__)
    except ImportError:  # pragma: no cover - both are dependencies
        pass
    return out


def write_tables(root: Path, n: int) -> list[dict[str, Any]]:
    """Gather every sample's label into ``metadata.jsonl`` and ``labels.parquet``."""
    labels = []
    for i in range(n):
        path = layout.label_path(root, i)
        try:
            labels.append(read_json(path, "label"))
        except CornersimError as exc:
            raise CornersimError(f"sample {i} is incomplete: {exc}") from None
    rows = [label_row(label) for label in labels]
    lines = []
    for label, row in zip(labels, rows, strict=True):
        meta = {"file_name": label["sample"]["image"]}
        meta.update(row)
        lines.append(json_text(meta, indent=None))
    write_text_atomic(root / layout.METADATA_JSONL, "\n".join(lines) + "\n")
    write_parquet(root / layout.LABELS_PARQUET, rows)
    return labels


def generate(config: dict[str, Any], out_dir: str | Path, n: int | None = None,
             workers: int = 1, engine: str = "local", resume: bool = False,
             address: str | None = None, show_progress: bool = True) -> dict[str, Any]:
    """Make (or finish) the dataset of ``config`` in ``out_dir``; return ``dataset.json``'s data.

    One process at a time writes a dataset folder: it holds the folder's lock
    (:mod:`cornersim.dataset.lock`) from the first check to ``dataset.json``.

    Parameters
    ----------
    config : dict
        A validated config (:func:`cornersim.dataset.config.validate_config`).
    out_dir : path
        Output folder: empty or absent, or (with ``resume``) an unfinished dataset.
    n : int, optional
        Number of samples, at most :data:`MAX_SAMPLES` (default: on resume the recorded count,
        else the config's ``samples``, or the grid or list size). A resumed dataset refuses
        another count.
    workers, engine, address
        How to run the per-sample tasks (see :mod:`cornersim.dataset.engines`).
    """
    root = Path(out_dir)
    check_engine(engine, workers, address)
    if n is not None:
        check_count(n)
    else:
        check_count(default_count(config), "the config's sample count")
    if root.exists() and not root.is_dir():
        raise CornersimError(f"{root} exists and is not a folder")
    check_imperfections(config)  # a corner the renderer cannot draw fails before any work
    inputs = input_hashes(config)
    fresh = not root.exists()
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CornersimError(f"cannot write to {root}: {exc.strerror}") from None
    with folder_lock(root):
        try:
            n, todo = prepare_output(root, config, n, resume, inputs)
            return _run(config, root, n, todo, workers, engine, address, show_progress, inputs)
        except BaseException:
            if fresh and not any(layout.label_path(root, i).exists()
                                 for i in range(n or 0)):
                shutil.rmtree(root, ignore_errors=True)  # nothing made: leave nothing behind
            raise


def _run(config: dict[str, Any], root: Path, n: int, todo: list[int], workers: int,
         engine: str, address: str | None, show_progress: bool,
         inputs: dict[str, dict[str, str]]) -> dict[str, Any]:
    """Compute the samples ``todo`` on the engine, write them here, then the tables."""
    from cornersim.dataset.task import compute_sample, resolve_dataset_sensor, write_sample

    sensor = resolve_dataset_sensor(config)  # read here: a cluster's nodes need no sensor file
    t0 = time.perf_counter()
    stage_totals: dict[str, float] = {}
    nodes: set[str] = set()
    # count, rate (mean since the start: smoothing 0), elapsed and eta, on stderr only
    with tqdm(total=len(todo), desc="generate", unit="sample", file=sys.stderr,
              disable=not (show_progress and todo), mininterval=0.2, smoothing=0.0) as bar:
        tasks = ((config, i, sensor) for i in todo)
        # closing: a failed write stops the engine's tasks at once
        with contextlib.closing(run_tasks(compute_sample, tasks, engine, workers,
                                          address)) as results:
            for node, result in results:
                timing = dict(result["timing_s"])
                timing["write"] = write_sample(root, result["files"])
                for stage, seconds in timing.items():
                    stage_totals[stage] = stage_totals.get(stage, 0.0) + seconds
                nodes.add(node)
                bar.update()
    elapsed = time.perf_counter() - t0
    labels = write_tables(root, n)
    write_card(root, config, n)
    write_manifest(root, labels)
    info = {
        "name": config["name"],
        "seed": config["seed"],
        "samples": n,
        "config": config,
        "versions": versions(),
        "layout": {"images": layout.IMAGES, "linear": layout.LINEAR, "labels": layout.LABELS,
                   "metadata": layout.METADATA_JSONL, "table": layout.LABELS_PARQUET,
                   "manifest": MANIFEST},
        "run": {
            "made_now": len(todo),
            "wall_s": round(elapsed, 3),
            "stage_s": {k: round(v, 3) for k, v in stage_totals.items()},
            "engine": engine,
            "workers": workers,
            "nodes": len(nodes),
            "host": platform.node(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    }
    if inputs:
        info["inputs"] = inputs
    write_json(root / layout.DATASET_JSON, info)
    return info
