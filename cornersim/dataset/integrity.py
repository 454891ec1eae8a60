"""Integrity of a generated dataset, checked before anything is scored.

:func:`check_dataset` reads ``dataset.json`` and every label, and checks, in this order: the
sample count; every label's index and that its ``angles_deg`` give its ``R``; that every
listed image and irradiance EXR exists, reads, and has the label's size; that
``metadata.jsonl`` and ``labels.parquet`` exist and agree with the labels; and the SHA-256
recorded at generation (:mod:`cornersim.dataset.manifest`). The first problem is raised as a
one-line :class:`~cornersim.errors.CornersimError` naming the file (the commands exit 2).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cornersim.dataset import layout
from cornersim.dataset.manifest import verify_manifest
from cornersim.dataset.table import label_row
from cornersim.errors import CornersimError
from cornersim.io import read_json

#: Largest entry of ``|rotation_matrix(angles_deg) - R|`` of a consistent label. The label's
#: ``R`` and angles are both float64 from one pose; the round trip through the trigonometric
#: functions costs a few ulps (1e-15), so 1e-9 flags only a changed value.
ANGLES_R_TOL = 1e-9


@dataclass
class DatasetCheck:
    """A dataset that passed :func:`check_dataset`.

    Attributes
    ----------
    info : dict
        ``dataset.json``.
    labels : list of dict
        Every sample's label, in index order.
    levels : list of float
        Every sample's lit irradiance level (:func:`cornersim.bounds.lit_level` of its EXR).
    hashed : int or None
        Files whose SHA-256 matched the manifest; None when the dataset has none (made
        before hashes were recorded).
    """

    info: dict[str, Any]
    labels: list[dict[str, Any]]
    levels: list[float]
    hashed: int | None


def load_info(root: Path) -> dict[str, Any]:
    """``dataset.json``, checked to be an object with a whole ``samples`` count >= 1."""
    path = root / layout.DATASET_JSON
    if not root.is_dir() or not path.is_file():
        raise CornersimError(f"{root} is not a cornersim dataset (no {layout.DATASET_JSON})")
    info = read_json(path, "dataset record")
    n = info.get("samples")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise CornersimError(f"{path} is corrupt: 'samples' is {n!r}, not a sample count >= 1")
    return info


def load_labels(root: Path, n: int) -> list[dict[str, Any]]:
    """The ``n`` labels in index order, each checked for its index and angles."""
    from solver.conventions import rotation_matrix

    found = sum(1 for _ in (root / layout.LABELS).glob("*.json"))
    if found > n:
        raise CornersimError(f"{root / layout.DATASET_JSON} says {n} samples; "
                             f"{root / layout.LABELS} holds {found} labels")
    labels = []
    for i in range(n):
        path = layout.label_path(root, i)
        if not path.is_file():
            raise CornersimError(f"{root} is incomplete: sample {i} has no label "
                                 "(finish it with cornersim generate --resume)")
        label = read_json(path, "label")
        try:
            index = label["sample"]["index"]
            angles = [label["angles_deg"][k] for k in ("phi", "theta", "gamma")]
            R = np.asarray(label["R"], float)
            image, linear = label["sample"]["image"], label["sample"]["linear"]
        except (KeyError, TypeError, ValueError):
            raise CornersimError(f"{path} is corrupt: not a cornersim label") from None
        if index != i or R.shape != (3, 3) or not isinstance(image, str) \
                or not isinstance(linear, str):
            raise CornersimError(f"{path} is corrupt: not the label of sample {i}")
        dev = float(np.max(np.abs(rotation_matrix(*np.deg2rad(angles)) - R)))
        if not dev <= ANGLES_R_TOL:
            raise CornersimError(f"{path}: angles_deg disagree with R (by {dev:.3g} in the "
                                 "matrix)")
        labels.append(label)
    return labels


def _png_size(path: Path) -> tuple[int, int] | None:
    """(height, width) from a PNG's IHDR chunk without decoding it; None if not a PNG."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[20:24], "big"), int.from_bytes(head[16:20], "big")


def check_files(root: Path, labels: list[dict[str, Any]]) -> list[float]:
    """Every sample's image and EXR read and have the label's size; return the lit levels."""
    from cornersim.bounds import lit_level
    from cornersim.io import read_exr
    from solver.errors import SolverError
    from solver.image_io import read_image

    out = []
    for label in labels:
        shape = (int(label["height"]), int(label["width"]))
        image, linear = root / label["sample"]["image"], root / label["sample"]["linear"]
        for path in (image, linear):
            if not path.is_file():
                raise CornersimError(f"{path} is missing (listed in the label of sample "
                                     f"{label['sample']['index']})")
        claimed = _png_size(image)
        if claimed is not None and claimed != shape:
            raise CornersimError(f"{image} is corrupt: its header claims {claimed[1]} x "
                                 f"{claimed[0]} pixels; its label says {shape[1]} x {shape[0]}")
        try:
            pixels = read_image(image).pixels
        except SolverError as exc:
            raise CornersimError(f"{image} is corrupt: {exc}") from None
        except Exception:  # noqa: BLE001 - OpenCV raises cv2.error (assertion text) on some files
            raise CornersimError(f"{image} is corrupt: it cannot be decoded") from None
        irradiance = read_exr(linear)  # its one-line error names the file
        for path, arr in ((image, pixels), (linear, irradiance)):
            if arr.shape != shape:
                raise CornersimError(f"{path} is {arr.shape[1]} x {arr.shape[0]} pixels; its "
                                     f"label says {shape[1]} x {shape[0]}")
        out.append(lit_level(irradiance))
    return out


def _same(a: Any, b: Any) -> bool:
    """Table value ``a`` (numpy-typed from Parquet, or JSON) equals label value ``b``."""
    if isinstance(b, list):
        try:
            return np.array_equal(np.asarray(a.tolist() if hasattr(a, "tolist") else a,
                                             dtype=object).tolist(), b)
        except (TypeError, ValueError):
            return False
    if b is None:
        return a is None or (isinstance(a, float) and np.isnan(a))
    return bool(a == b)


def check_tables(root: Path, labels: list[dict[str, Any]]) -> None:
    """``metadata.jsonl`` and ``labels.parquet`` exist, hold one row per label, and agree."""
    import pandas as pd

    rows = [label_row(label) for label in labels]
    meta_path = root / layout.METADATA_JSONL
    if not meta_path.is_file():
        raise CornersimError(f"{meta_path} is missing")
    try:
        lines = meta_path.read_text(encoding="utf-8").splitlines()
        meta = [json.loads(line) for line in lines]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CornersimError(f"{meta_path} is corrupt: {exc}") from None
    if len(meta) != len(rows):
        raise CornersimError(f"{meta_path} has {len(meta)} rows; the dataset has {len(rows)} "
                             "samples")
    for i, (m, row) in enumerate(zip(meta, rows, strict=True)):
        expect = {"file_name": row["sample_image"], **row}
        if m != expect:
            raise CornersimError(f"{meta_path}: row {i} disagrees with labels/"
                                 f"{layout.stem(i)}.json")
    table_path = root / layout.LABELS_PARQUET
    if not table_path.is_file():
        raise CornersimError(f"{table_path} is missing")
    try:
        table = pd.read_parquet(table_path)
    except Exception as exc:  # noqa: BLE001 - pyarrow raises several types on a bad file
        raise CornersimError(f"{table_path} is corrupt: {str(exc).splitlines()[0]}") from None
    if len(table) != len(rows) or set(table.columns) != set(rows[0]):
        raise CornersimError(f"{table_path} does not hold the dataset's {len(rows)} labels")
    for i, row in enumerate(rows):
        rec = table.iloc[i]
        for key, value in row.items():
            if not _same(rec[key], value):
                raise CornersimError(f"{table_path}: row {i} column {key} disagrees with "
                                     f"labels/{layout.stem(i)}.json")


def check_dataset(root: str | Path) -> DatasetCheck:
    """Check a dataset's integrity (see the module docstring); return what was read.

    Raises
    ------
    CornersimError
        On the first problem, in one line naming the file.
    """
    root = Path(root)
    info = load_info(root)
    labels = load_labels(root, int(info["samples"]))
    hashed = verify_manifest(root, labels)
    levels = check_files(root, labels)
    check_tables(root, labels)
    return DatasetCheck(info, labels, levels, hashed)
