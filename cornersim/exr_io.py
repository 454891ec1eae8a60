"""Float32 OpenEXR files: the irradiance images of the pipeline.

Written as one ZIP-compressed channel ``Y``, atomically (:mod:`cornersim.atomic`); read back
with a check of the file's magic number and a clear error for anything that is not an EXR.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from cornersim.atomic import write_with_atomic
from cornersim.errors import CornersimError

#: Name of the single channel (irradiance).
CHANNEL = "Y"

#: First four bytes of every OpenEXR file.
EXR_MAGIC = b"\x76\x2f\x31\x01"


def write_exr(path: str | os.PathLike, image: ArrayLike, attributes: dict | None = None,
              channel: str = CHANNEL) -> None:
    """Write a 2-D image as a one-channel float32 ZIP-compressed EXR, atomically.

    Parameters
    ----------
    path : path-like
    image : array_like, shape (H, W)
        Irradiance; converted to float32.
    attributes : dict of str, optional
        Extra string header attributes.
    channel : str
        Channel name (default ``Y``).
    """
    import OpenEXR

    img = np.ascontiguousarray(np.asarray(image, dtype=np.float32))
    if img.ndim != 2:
        raise CornersimError(f"EXR image must be 2-D, got shape {img.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (attributes or {}).items():
        header[str(k)] = str(v)

    def write(tmp: Path) -> None:
        with OpenEXR.File(header, {channel: img}) as exr:
            exr.write(str(tmp))

    write_with_atomic(path, write)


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
