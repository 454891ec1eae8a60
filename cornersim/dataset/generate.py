"""``cornersim generate``: make a labelled dataset, resumably and reproducibly.

Every sample's pose and noise come from ``(seed, index)`` through ``numpy.random.SeedSequence``,
and every file is written atomically, so any worker count, engine, shard or resumed run gives
the same bytes. Timings and host facts go only to ``dataset.json``.
"""

from __future__ import annotations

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
from cornersim.dataset.engines import run_tasks
from cornersim.dataset.poses import pose_count
from cornersim.dataset.table import flatten_label, write_parquet
from cornersim.errors import CornersimError
from cornersim.io import json_text, read_json, write_json


def prepare_output(root: Path, config: dict[str, Any], n: int, resume: bool) -> list[int]:
    """Check the output folder and return the sample indices still to make.

    Raises
    ------
    CornersimError
        If the folder is not empty and ``resume`` is false, was made with another config, or
        cannot be written.
    """
    if root.exists() and not root.is_dir():
        raise CornersimError(f"{root} exists and is not a folder")
    if root.exists() and any(root.iterdir()) and not resume:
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
        before = read_json(recorded, layout.CONFIG_JSON)
        if before.get("config") != config:
            raise CornersimError(f"{root} was made with another config; resume needs the same")
        n = max(n, int(before.get("samples", n)))
    remove_temporaries(root)
    write_json(recorded, {"config": config, "samples": n})
    return [i for i in range(n) if not layout.label_path(root, i).exists()]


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
    rows = [flatten_label(label) for label in labels]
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

    Parameters
    ----------
    config : dict
        A validated config (:func:`cornersim.dataset.config.validate_config`).
    out_dir : path
        Output folder: empty or absent, or (with ``resume``) an unfinished dataset.
    n : int, optional
        Number of samples (default: the config's ``samples``, or the grid or list size).
    workers, engine, address
        How to run the per-sample tasks (see :mod:`cornersim.dataset.engines`).
    """
    root = Path(out_dir)
    n = n if n is not None else (pose_count(config["poses"]) or config["samples"])
    if n < 1:
        raise CornersimError(f"-n must be at least 1, got {n}")
    fresh = not root.exists()
    todo = prepare_output(root, config, n, resume)
    try:
        return _run(config, root, n, todo, workers, engine, address, show_progress)
    except BaseException:
        if fresh and not any(layout.label_path(root, i).exists() for i in range(n)):
            shutil.rmtree(root, ignore_errors=True)  # nothing made: leave nothing behind
        raise


def _run(config: dict[str, Any], root: Path, n: int, todo: list[int], workers: int,
         engine: str, address: str | None, show_progress: bool) -> dict[str, Any]:
    """Make the samples ``todo``, then the tables and ``dataset.json``."""
    from cornersim.dataset.task import make_sample

    n = max(n, max(todo, default=-1) + 1)
    t0 = time.perf_counter()
    stage_totals: dict[str, float] = {}
    # count, rate (mean since the start: smoothing 0), elapsed and eta, on stderr only
    with tqdm(total=len(todo), desc="generate", unit="sample", file=sys.stderr,
              disable=not (show_progress and todo), mininterval=0.2, smoothing=0.0) as bar:
        for result in run_tasks(make_sample, [(config, i, str(root)) for i in todo], engine,
                                workers, address):
            for stage, seconds in result["timing_s"].items():
                stage_totals[stage] = stage_totals.get(stage, 0.0) + seconds
            bar.update()
    elapsed = time.perf_counter() - t0
    write_tables(root, n)
    info = {
        "name": config["name"],
        "seed": config["seed"],
        "samples": n,
        "config": config,
        "versions": versions(),
        "layout": {"images": layout.IMAGES, "linear": layout.LINEAR, "labels": layout.LABELS,
                   "metadata": layout.METADATA_JSONL, "table": layout.LABELS_PARQUET},
        "run": {
            "made_now": len(todo),
            "wall_s": round(elapsed, 3),
            "stage_s": {k: round(v, 3) for k, v in stage_totals.items()},
            "engine": engine,
            "workers": workers,
            "host": platform.node(),
            "python": platform.python_version(),
            "cpus": os.cpu_count(),
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    }
    write_json(root / layout.DATASET_JSON, info)
    return info
