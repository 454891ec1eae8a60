"""Float32 single-channel OpenEXR files, written atomically (temp file + ``os.replace``)."""

from __future__ import annotations

import os
import tempfile

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cornersim.errors import CornersimError

#: Name of the single channel (luminance / irradiance).
CHANNEL = "Y"


def write_exr(path: str | os.PathLike, image: ArrayLike, attributes: dict | None = None) -> None:
    """Write a 2-D float32 image as a one-channel ZIP-compressed EXR, atomically.

    The data goes to a temporary file in the same directory, which is then renamed over
    ``path``: readers never see a partial file, and a failed write leaves none behind.

    Parameters
    ----------
    path : path-like
    image : array_like, shape (H, W)
        Irradiance; converted to float32.
    attributes : dict of str, optional
        Extra string header attributes.
    """
    import OpenEXR

    img = np.ascontiguousarray(np.asarray(image, dtype=np.float32))
    if img.ndim != 2:
        raise CornersimError(f"EXR image must be 2-D, got shape {img.shape}")
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (attributes or {}).items():
        header[str(k)] = str(v)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".exr", dir=directory)
    os.close(fd)
    try:
        with OpenEXR.File(header, {CHANNEL: img}) as f:
            f.write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def read_exr(path: str | os.PathLike) -> NDArray[np.float32]:
    """Read the single channel of an EXR written by :func:`write_exr`, shape (H, W)."""
    import OpenEXR

    with OpenEXR.File(os.fspath(path)) as f:
        channels = f.channels()
        if CHANNEL not in channels:
            raise CornersimError(f"{path}: no channel {CHANNEL!r} (has {sorted(channels)})")
        return np.asarray(channels[CHANNEL].pixels, dtype=np.float32)
