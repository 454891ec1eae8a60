"""Helpers shared by the dataset tests: configs from a raw dict, a dataset's reproducible bytes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cornersim.dataset import layout
from cornersim.dataset.config import validate_config


def config_from(raw: dict[str, Any], **changes: dict[str, Any]) -> dict[str, Any]:
    """``raw`` with each section updated by ``changes``, validated."""
    raw = json.loads(json.dumps(raw))
    for section, values in changes.items():
        raw.setdefault(section, {}).update(values)
    return validate_config(raw)


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every file of a dataset that must be reproducible (dataset.json holds the timings)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != layout.DATASET_JSON}
