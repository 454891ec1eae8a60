"""Flat label rows for tables: ``metadata.jsonl`` and ``labels.parquet``.

A row is the label flattened (:func:`flatten_label`: nested keys joined by ``_``; these columns
are contracts and keep their names) plus columns a loader likes (:func:`loader_columns`):

=====================  =====================================================================
``qw, qx, qy, qz``     the body-to-world rotation ``R`` as a unit quaternion, **scalar first**
                       (``w >= 0``; :func:`solver.conventions.quaternion_from_rotation`)
``R_row_major``        ``R``'s nine entries row by row (a fixed-size list of 9 in Parquet)
``width_px``,          the image size in pixels (the same as ``width``, ``height``, with the
``height_px``          unit in the name)
=====================  =====================================================================

In ``labels.parquet`` every column has a type even where all its values are null (glass,
beam radius, f-number: see :data:`NULLABLE`), ``R`` is a fixed-size 3 x 3 list and
``R_row_major`` a fixed-size list of 9, so ``pandas.read_parquet`` gives floats (NaN for
null) rather than ``object`` columns of None.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cornersim.atomic import write_with_atomic

#: Columns that may be null in every row, and their Arrow type.
NULLABLE = {
    "glass": "string",
    "beam_radius_1e2_mm": "float64",
    "coatings_metal_index": "float64",
    "sensor_parameters_beam_area_mm2": "float64",
    "sensor_parameters_beam_power_w": "float64",
    "sensor_parameters_f_number": "float64",
}

#: Fixed-size list columns: name -> shape.
FIXED_LISTS = {"R": (3, 3), "R_row_major": (9,)}


def flatten_label(label: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested dicts into ``outer_inner`` keys; lists and scalars stay as they are."""
    out: dict[str, Any] = {}
    for key, value in label.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_label(value, f"{name}_"))
        else:
            out[name] = value
    return out


def loader_columns(label: dict[str, Any]) -> dict[str, Any]:
    """The columns added for loaders (module docstring): quaternion, flat R, sizes in px."""
    import numpy as np

    from solver.conventions import quaternion_from_rotation

    R = np.asarray(label["R"], dtype=float)
    q = quaternion_from_rotation(R)
    return {"qw": float(q[0]), "qx": float(q[1]), "qy": float(q[2]), "qz": float(q[3]),
            "R_row_major": [float(v) for v in R.ravel()],
            "width_px": int(label["width"]), "height_px": int(label["height"])}


def label_row(label: dict[str, Any]) -> dict[str, Any]:
    """One table row of a label: :func:`flatten_label`, then :func:`loader_columns`."""
    row = flatten_label(label)
    row.update(loader_columns(label))
    return row


def arrow_table(rows: list[dict[str, Any]]) -> Any:
    """Rows as a :class:`pyarrow.Table` with the types of :data:`NULLABLE` and
    :data:`FIXED_LISTS` (other columns as pandas infers them)."""
    import pandas as pd
    import pyarrow as pa

    table = pa.Table.from_pandas(pd.DataFrame(rows), preserve_index=False)
    for name, kind in NULLABLE.items():
        if name in table.column_names and pa.types.is_null(table.schema.field(name).type):
            column = table.column(name).cast(pa.string() if kind == "string" else pa.float64())
            table = table.set_column(table.column_names.index(name), name, column)
    for name, shape in FIXED_LISTS.items():
        if name in table.column_names:
            kind: Any = pa.float64()
            for size in reversed(shape):
                kind = pa.list_(kind, size)
            column = table.column(name).cast(kind)
            table = table.set_column(table.column_names.index(name), name, column)
    return table


def write_parquet(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write label rows (all with the same keys) to a Parquet file atomically."""
    import pyarrow.parquet as pq

    table = arrow_table(rows)
    write_with_atomic(path, lambda tmp: pq.write_table(table, tmp))
