"""A corrupt label or ``dataset.json`` is one line naming the file (issue 13, item 14)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from cornersim.dataset import layout
from cornersim.dataset.integrity import load_info
from cornersim.dataset.integrity import load_labels as load_n_labels
from cornersim.errors import CornersimError
from cornersim.io import read_json


def _dataset(tmp_path, labels: list[bytes], info: bytes | None = None):
    root = tmp_path / "ds"
    root.mkdir()
    for i, body in enumerate(labels):
        path = layout.label_path(root, i)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(body)
    (root / layout.DATASET_JSON).write_bytes(
        info if info is not None else json.dumps({"samples": len(labels)}).encode())
    return root


def load_labels(root):
    """The dataset's labels, as validate reads them."""
    return load_n_labels(root, load_info(root)["samples"])


@pytest.mark.parametrize(("label", "words"), [
    (b'{"bad', "is corrupt: not valid JSON"),
    (b"\xff\xfe", "is corrupt: not UTF-8 text"),
    (b"[1, 2]", "is corrupt: not a JSON object"),
])
def test_corrupt_label(tmp_path, label, words):
    root = _dataset(tmp_path, [label])
    with pytest.raises(CornersimError, match=words) as info:
        load_labels(root)
    assert str(layout.label_path(root, 0)) in str(info.value)


@pytest.mark.parametrize(("info", "words"), [
    (b"\xff", "is corrupt: not UTF-8 text"),
    (b"{", "is corrupt: not valid JSON"),
    (b"{}", "'samples' is None, not a sample count"),
    (b'{"samples": "3"}', "'samples' is '3', not a sample count"),
    (b"[1]", "is corrupt: not a JSON object"),
])
def test_corrupt_dataset_json(tmp_path, info, words):
    root = _dataset(tmp_path, [], info)
    with pytest.raises(CornersimError, match=words):
        load_labels(root)


def test_validate_cli_on_a_corrupt_label_is_one_line(tmp_path):
    # Was: a JSONDecodeError traceback.
    root = _dataset(tmp_path, [b'{"bad'])
    r = subprocess.run([sys.executable, "-m", "cornersim", "validate", str(root)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-500:]
    assert len(r.stderr.strip().splitlines()) == 1 and "is corrupt" in r.stderr


def test_read_json_of_a_missing_file(tmp_path):
    with pytest.raises(CornersimError, match="cannot read label .*: No such file"):
        read_json(tmp_path / "nope.json", "label")
