"""Flat label rows for tables: ``metadata.jsonl`` and ``labels.parquet``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cornersim.atomic import write_with_atomic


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


def write_parquet(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write label rows (all with the same keys) to a Parquet file atomically."""
    import pandas as pd

    frame = pd.DataFrame(rows)
    write_with_atomic(path, lambda tmp: frame.to_parquet(tmp, index=False))
