"""File adapters of the sensor stage: read irradiance EXR, write DN images and JSON atomically.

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

#: First four bytes of every OpenEXR file.
EXR_MAGIC = b"\x76\x2f\x31\x01"

#: Image file suffixes :func:`write_image` accepts.
IMAGE_SUFFIXES = (".png", ".tif", ".tiff")


def read_exr(path: str | Path, channel: str | None = None) -> np.ndarray:
    """Read one channel of an OpenEXR file as a float32 2-D array (row 0 = top).

    Parameters
    ----------
    path : str or Path
        The EXR file.
    channel : str, optional
        Channel to read. By default: ``Y`` if present, else the only channel, else the mean of
        ``R``, ``G``, ``B`` (equal for the project's monochromatic renders).

    Raises
    ------
    CornersimError
        If the file is missing, not an EXR, or lacks the channel.
    """
    import OpenEXR

    path = Path(path)
    try:
        with open(path, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise CornersimError(f"cannot read {path}: {exc.strerror}") from None
    if magic != EXR_MAGIC:
        raise CornersimError(f"{path} is not an OpenEXR file")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as exr:
            channels = {name: np.array(ch.pixels) for name, ch in exr.channels().items()}
    except Exception as exc:  # the OpenEXR binding raises bare RuntimeError for bad files
        raise CornersimError(f"cannot read EXR {path}: {str(exc).splitlines()[0]}") from None
    names = sorted(channels)
    if channel is not None:
        if channel not in channels:
            raise CornersimError(f"{path} has no channel '{channel}' "
                                 f"(channels: {', '.join(names)})")
        data = channels[channel]
    elif "Y" in channels:
        data = channels["Y"]
    elif len(channels) == 1:
        data = channels[names[0]]
    elif {"R", "G", "B"} <= set(channels):
        data = (channels["R"].astype(np.float64) + channels["G"] + channels["B"]) / 3.0
    else:
        raise CornersimError(f"{path}: cannot choose a channel among {', '.join(names)} "
                             "(use --channel)")
    if data.ndim != 2:
        raise CornersimError(f"{path}: channel is not a 2-D image (shape {data.shape})")
    return np.ascontiguousarray(data, dtype=np.float32)


def write_exr(path: str | Path, image: np.ndarray, channel: str = "Y") -> None:
    """Write a 2-D float image as a one-channel float32 OpenEXR file (atomically)."""
    import OpenEXR

    arr = np.ascontiguousarray(image, dtype=np.float32)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}

    def write(tmp: str) -> None:
        with OpenEXR.File(header, {channel: arr}) as exr:
            exr.write(tmp)

    write_with_atomic(path, lambda tmp: write(str(tmp)))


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
