"""The dataset's hash manifest: a SHA-256 of every file ``generate`` wrote.

``DIR/sha256sums.txt`` holds one line ``<hex digest>  <path>`` per file (paths relative to
DIR, sorted), the format of coreutils ``sha256sum``, so ``cd DIR && sha256sum -c
sha256sums.txt`` checks a dataset without cornersim. It lists the config record, the two tables
and every sample's image, irradiance EXR and label; ``dataset.json`` (run facts, timings) and the
manifest itself are not listed. Written last by ``generate``; ``cornersim validate`` verifies it.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from cornersim.atomic import write_text_atomic
from cornersim.dataset import layout
from cornersim.errors import CornersimError

#: The manifest's file name inside the dataset folder.
MANIFEST = "sha256sums.txt"

_CHUNK = 1 << 20


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes.

    Raises
    ------
    CornersimError
        If the file cannot be read.
    """
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as handle:
            while chunk := handle.read(_CHUNK):
                digest.update(chunk)
    except OSError as exc:
        raise CornersimError(f"cannot read {path}: {exc.strerror or exc}") from None
    return digest.hexdigest()


def dataset_files(labels: list[dict[str, Any]]) -> list[str]:
    """The files of a dataset the manifest lists, relative to its folder, sorted."""
    names = [layout.CONFIG_JSON, layout.METADATA_JSONL, layout.LABELS_PARQUET, layout.CARD]
    for label in labels:
        sample = label["sample"]
        stem = layout.stem(int(sample["index"]))
        names += [sample["image"], sample["linear"], f"{layout.LABELS}/{stem}.json",
                  f"{layout.PREVIEWS}/{stem}.png"]
    return sorted(names)


def write_manifest(root: Path, labels: list[dict[str, Any]]) -> None:
    """Hash every file of the finished dataset in ``root`` into :data:`MANIFEST`, atomically."""
    lines = [f"{sha256_file(root / name)}  {name}" for name in dataset_files(labels)]
    write_text_atomic(root / MANIFEST, "\n".join(lines) + "\n")


def read_manifest(root: Path) -> dict[str, str] | None:
    """The recorded digests by relative path; None when the dataset has no manifest.

    Raises
    ------
    CornersimError
        If the manifest cannot be read or a line is not ``<64 hex digits>  <path>``.
    """
    path = root / MANIFEST
    if not path.exists():
        return None
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CornersimError(f"{path} is unreadable: {exc}") from None
    out: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), 1):
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64 or not all(c in "0123456789abcdef" for c in digest):
            raise CornersimError(f"{path} is corrupt: line {number} is not '<sha256>  <path>'")
        out[name] = digest
    return out


def verify_manifest(root: Path, labels: list[dict[str, Any]]) -> int | None:
    """Check every listed file against its recorded digest; return how many were checked.

    Returns
    -------
    int or None
        The number of files verified; None when the dataset has no manifest (made before
        hashes were recorded): nothing to verify.

    Raises
    ------
    CornersimError
        On the first file that is missing, unreadable or changed, or one of the dataset's files
        that the manifest does not list (one line naming the file).
    """
    recorded = read_manifest(root)
    if recorded is None:
        return None
    for name in dataset_files(labels):
        if name not in recorded:
            raise CornersimError(f"{root / name} is not in {MANIFEST}: the dataset changed "
                                 "after it was generated")
    for name in sorted(set(recorded) - set(dataset_files(labels))):
        raise CornersimError(f"{MANIFEST} lists {name}, which is not a file of the dataset's "
                             f"{len(labels)} samples")
    for name, digest in sorted(recorded.items()):
        path = root / name
        if not path.is_file():
            raise CornersimError(f"{path} is missing (listed in {MANIFEST})")
        if sha256_file(path) != digest:
            raise CornersimError(f"{path} is corrupt: its SHA-256 differs from the one "
                                 f"recorded at generation ({MANIFEST})")
    return len(recorded)
