"""An external solver's predictions, read and checked for ``cornersim score``.

A predictions file holds one row per sample of the dataset, in any order, as CSV (``.csv``),
JSON lines (``.jsonl``, ``.ndjson``, ``.json``: one object per line) or Parquet
(``.parquet``, ``.pq``). Its columns, detected by name:

* the sample id, exactly one of: ``sample_index`` (as in ``labels.parquet``; also spelled
  ``index`` or ``id``) or ``file_name`` (as in ``metadata.jsonl``, e.g. ``images/000000.png``;
  also spelled ``image``);
* the estimated body-to-world rotation (docs/conventions.md), exactly one of:
  a unit quaternion ``qw, qx, qy, qz`` (scalar first); a rotation matrix ``r00, r01, ..., r22``
  (``rij`` = row ``i``, column ``j``) or a list column ``R`` (nine numbers row by row, or three
  rows of three; JSON lines and Parquet only); or the angles ``phi_deg, theta_deg, gamma_deg``
  in degrees;
* optionally ``error``: a non-empty text marks a sample the solver failed on (its pose may be
  empty); it is scored as a failure.

Every other column, a missing, unknown or repeated id, a non-finite value, a quaternion that is
not of unit norm or a matrix that is not a rotation (within :data:`ROTATION_TOL`) is refused
with a one-line :class:`~cornersim.errors.CornersimError`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from cornersim.errors import CornersimError

#: Largest entry of ``|R^T R - I|`` (and of ``| |q| - 1 |``) of an accepted rotation. A rotation
#: written as float32 is exact to about 1e-7; 1e-6 accepts that and refuses anything else.
ROTATION_TOL = 1e-6

ID_COLUMNS = {"sample_index": "index", "index": "index", "id": "index",
              "file_name": "file", "image": "file"}
QUATERNION = ("qw", "qx", "qy", "qz")
MATRIX = tuple(f"r{i}{j}" for i in range(3) for j in range(3))
ANGLES = ("phi_deg", "theta_deg", "gamma_deg")
POSE_FORMS = {"quaternion": QUATERNION, "matrix": MATRIX, "R": ("R",), "angles": ANGLES}
SUFFIXES = {".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl", ".json": "jsonl",
            ".parquet": "parquet", ".pq": "parquet"}


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The file's rows as dicts (column -> value), by its suffix.

    Raises
    ------
    CornersimError
        For an unknown suffix, a missing or unreadable file, or no rows.
    """
    import pandas as pd

    kind = SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise CornersimError(f"{path}: unknown predictions format '{path.suffix}' (use "
                             f"{', '.join(SUFFIXES)})")
    if not path.is_file():
        raise CornersimError(f"{path}: no such file")
    try:
        if kind == "jsonl":
            rows = []
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    row = json.loads(line)
                except json.JSONDecodeError as exc:
                    raise CornersimError(f"{path}: line {number} is not JSON ({exc.msg})") \
                        from None
                if not isinstance(row, dict):
                    raise CornersimError(f"{path}: line {number} is not a JSON object")
                rows.append(row)
        else:
            frame = pd.read_csv(path) if kind == "csv" else pd.read_parquet(path)
            rows = frame.to_dict("records")
    except CornersimError:
        raise
    except (OSError, UnicodeDecodeError) as exc:
        raise CornersimError(f"{path}: cannot read: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - pandas/pyarrow raise many types on bad files
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CornersimError(f"{path}: not a readable {kind} file ({text})") from None
    if not rows:
        raise CornersimError(f"{path}: no predictions (the file has no rows)")
    return rows


def detect_columns(path: Path, columns: set[str]) -> tuple[str, str]:
    """The id column and the pose form (a key of :data:`POSE_FORMS`) of a file's columns."""
    ids = sorted(columns & set(ID_COLUMNS))
    if len(ids) != 1:
        raise CornersimError(
            f"{path}: needs exactly one sample-id column (sample_index, index, id, file_name or "
            f"image), found {', '.join(ids) or 'none'}")
    forms = [name for name, cols in POSE_FORMS.items() if set(cols) & columns]
    if len(forms) != 1:
        raise CornersimError(
            f"{path}: needs exactly one pose: qw,qx,qy,qz | r00..r22 | R | "
            f"phi_deg,theta_deg,gamma_deg; found {', '.join(forms) or 'none'}")
    form = forms[0]
    missing = [c for c in POSE_FORMS[form] if c not in columns]
    if missing:
        raise CornersimError(f"{path}: the {form} pose lacks column(s) {', '.join(missing)}")
    unknown = sorted(columns - {ids[0], *POSE_FORMS[form], "error"})
    if unknown:
        raise CornersimError(f"{path}: unknown column(s) {', '.join(map(str, unknown))}")
    return ids[0], form


def _empty(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _flatten(value: Any) -> list[Any]:
    """Nested lists or arrays as one flat list (a scalar as a list of one)."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, list | tuple):
        return [x for item in value for x in _flatten(item)]
    return [value]


def _numbers(path: Path, where: str, values: list[Any], name: str) -> np.ndarray:
    try:
        arr = np.array([float(v) for v in values])
    except (TypeError, ValueError):
        raise CornersimError(f"{path}: {where}: {name} is not a number") from None
    if not np.all(np.isfinite(arr)):
        raise CornersimError(f"{path}: {where}: {name} is not finite")
    return arr


def row_rotation(path: Path, where: str, row: dict[str, Any], form: str) -> np.ndarray:
    """The rotation matrix of one row's pose, checked.

    Raises
    ------
    CornersimError
        For a non-number, a non-finite value, a quaternion off unit norm or a matrix that is
        not a rotation.
    """
    from scipy.spatial.transform import Rotation

    from solver.conventions import rotation_matrix

    if form == "angles":
        angles = _numbers(path, where, [row[c] for c in ANGLES], "phi_deg/theta_deg/gamma_deg")
        return rotation_matrix(*np.deg2rad(angles))
    if form == "quaternion":
        q = _numbers(path, where, [row[c] for c in QUATERNION], "qw/qx/qy/qz")
        norm = float(np.linalg.norm(q))
        if not abs(norm - 1.0) <= ROTATION_TOL:
            raise CornersimError(f"{path}: {where}: the quaternion's norm is {norm:.9g}, not 1")
        w, x, y, z = q / norm
        return Rotation.from_quat([x, y, z, w]).as_matrix()
    if form == "matrix":
        R = _numbers(path, where, [row[c] for c in MATRIX], "r00..r22").reshape(3, 3)
    else:
        flat = _flatten(row["R"])
        if len(flat) != 9:
            raise CornersimError(f"{path}: {where}: R is not a list of 9 numbers")
        R = _numbers(path, where, flat, "R").reshape(3, 3)
    dev = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if not dev <= ROTATION_TOL or np.linalg.det(R) < 0:
        what = "a reflection" if dev <= ROTATION_TOL else f"not orthonormal (by {dev:.3g})"
        raise CornersimError(f"{path}: {where}: the matrix is not a rotation ({what})")
    return R


def read_predictions(path: str | Path, labels: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per label (index order) from a predictions file, every row checked.

    Parameters
    ----------
    path : path
        The predictions file (see the module docstring).
    labels : list of dict
        The dataset's labels, in index order.

    Returns
    -------
    list of dict
        ``{"status": "ok", "error": "", "rotation": R}`` or ``{"status": "error",
        "error": text}`` per label.

    Raises
    ------
    CornersimError
        For a bad file (one line; see the module docstring).
    """
    path = Path(path)
    rows = read_rows(path)
    columns: set[str] = set()
    for row in rows:
        columns |= {str(k) for k in row}
    id_col, form = detect_columns(path, columns)
    by_file = {lb["sample"]["image"]: i for i, lb in enumerate(labels)}
    records: list[dict[str, Any] | None] = [None] * len(labels)
    for number, row in enumerate(rows, 1):
        key = row.get(id_col)
        where = f"row {number}"
        if ID_COLUMNS[id_col] == "index":
            try:
                ok = not isinstance(key, bool) and float(key) == int(float(key))
            except (TypeError, ValueError, OverflowError):
                ok = False
            if not ok:
                raise CornersimError(f"{path}: {where}: {id_col} {key!r} is not a whole number")
            i = int(float(key))
            if not 0 <= i < len(labels):
                raise CornersimError(f"{path}: {where}: no sample {i} in the dataset "
                                     f"(0 .. {len(labels) - 1})")
        else:
            if key not in by_file:
                raise CornersimError(f"{path}: {where}: no sample {key!r} in the dataset")
            i = by_file[key]
        where = f"row {number} (sample {i})"
        if records[i] is not None:
            raise CornersimError(f"{path}: {where}: sample {i} appears twice")
        error = row.get("error")
        if not _empty(error) and str(error).strip():
            records[i] = {"status": "error", "error": str(error).strip()}
        else:
            records[i] = {"status": "ok", "error": "",
                          "rotation": row_rotation(path, where, row, form).tolist()}
    missing = [i for i, r in enumerate(records) if r is None]
    if missing:
        shown = ", ".join(map(str, missing[:5])) + (", ..." if len(missing) > 5 else "")
        raise CornersimError(f"{path}: {len(missing)} sample(s) have no prediction: {shown}")
    return records  # type: ignore[return-value]


def score_predictions(root: str | Path, predictions: str | Path, out: str | Path | None = None,
                      bound: bool = True, apex_on_axis: bool = False) -> dict[str, Any]:
    """Check the dataset, read the predictions, score them and write the report folder.

    Parameters
    ----------
    root : path
        The dataset folder.
    predictions : path
        The predictions file (see the module docstring).
    out : path, optional
        The report folder (default: a new ``root/reports/<predictions stem>-<k>``, never one
        that holds another report).
    bound : bool
        Compute each sample's Cramér–Rao bound.
    apex_on_axis : bool
        The predictions took the apex as known on the axis: score them against the bound
        with the apex known. Default: the bound with the apex position fitted (a nuisance),
        as the project's solver does by default.

    Returns
    -------
    dict
        The summary, as :func:`cornersim.report.evaluate` returns it (its ``bound_apex``
        ``"free"`` or ``"known"``), with ``predictions``.

    Raises
    ------
    CornersimError
        For a damaged dataset or a bad predictions file: nothing is written then.
    """
    from cornersim.dataset.integrity import check_dataset
    from cornersim.report import evaluate

    root, predictions = Path(root), Path(predictions)
    check = check_dataset(root)
    records = read_predictions(predictions, check.labels)
    summary = evaluate(
        root, check, records, out, predictions.stem,
        f"Score of {predictions.name} on {root.name}",
        f"{len(records)} predictions from `{predictions}` scored against their labels "
        "(docs/conventions.md).", bound,
        "known" if apex_on_axis else "free")  # cornersim.bounds.KNOWN_APEX, FREE_APEX
    summary["predictions"] = str(predictions)
    return summary
