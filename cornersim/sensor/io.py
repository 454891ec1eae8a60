"""File adapters of the sensor stage: read irradiance EXR, write DN images and JSON atomically.

EXR reading and writing live in :mod:`cornersim.exr_io`.

Every writer goes through :mod:`cornersim.atomic` (a temporary file in the destination folder,
then :func:`os.replace`), so a failure never leaves a partial output file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from cornersim.atomic import write_with_atomic
from cornersim.errors import CornersimError

#: Image file suffixes :func:`write_image` accepts.
IMAGE_SUFFIXES = (".png", ".tif", ".tiff")


def check_image_path(path: str | Path, image_dtype: np.dtype) -> None:
    """Raise CornersimError unless ``path``'s format can hold images of ``image_dtype``."""
    suffix = Path(path).suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise CornersimError(f"output {path}: unsupported format '{suffix}' "
                             f"(use {', '.join(IMAGE_SUFFIXES)})")
    if suffix == ".png" and np.dtype(image_dtype) not in (np.uint8, np.uint16):
        raise CornersimError(f"output {path}: PNG cannot hold {np.dtype(image_dtype)} images; "
                             "a noise-free sensor writes float32: use .tif or .tiff")
    if not Path(path).parent.is_dir() and str(Path(path).parent):
        raise CornersimError(f"output folder {Path(path).parent} does not exist")


def write_image(path: str | Path, image: np.ndarray) -> None:
    """Write a DN image: PNG (uint8/uint16) or TIFF (uint8/uint16/float32), atomically.

    Raises
    ------
    CornersimError
        For an unsupported suffix or dtype, or when the encoder fails.
    """
    import cv2

    path = Path(path)
    check_image_path(path, image.dtype)
    arr = np.ascontiguousarray(image)

    def write(tmp: str) -> None:
        if not cv2.imwrite(tmp, arr):
            raise CornersimError(f"cannot write {path}: the {path.suffix} encoder failed")

    try:
        write_with_atomic(path, lambda tmp: write(str(tmp)))
    except cv2.error as exc:
        raise CornersimError(f"cannot write {path}: {str(exc).strip().splitlines()[-1]}") from None


def read_image(path: str | Path) -> np.ndarray:
    """Read a PNG or TIFF exactly as stored (bit depth and dtype unchanged)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise CornersimError(f"cannot read image {path}")
    return img


def write_json(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented JSON, atomically."""
    text = json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n"

    def write(tmp: str) -> None:
        Path(tmp).write_text(text, encoding="utf-8")

    write_with_atomic(path, lambda tmp: write(str(tmp)))
