"""Reading camera images for the solver: 8/16-bit PNG and TIFF (OpenCV), float OpenEXR.

Colour images are averaged to grey (an alpha channel is dropped). Every failure is a
:class:`~solver.errors.SolverError` with a one-line message.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError

#: File name endings read with OpenEXR; everything else goes through OpenCV.
EXR_SUFFIXES = (".exr",)


@dataclass(frozen=True)
class Image:
    """A grey image as read.

    Attributes
    ----------
    pixels : ndarray, shape (H, W)
        Integer (DN) or float values, as stored.
    quantization_step : float
        1 for integer images (the step of a digital number), 0 for float images.
    """

    pixels: NDArray
    quantization_step: float


def _to_grey(arr: NDArray, path: str) -> NDArray:
    if arr.ndim == 3:
        if arr.shape[2] in (2, 4):
            arr = arr[:, :, : arr.shape[2] - 1]  # drop alpha
        if arr.shape[2] == 1:
            arr = arr[:, :, 0]
        else:
            dtype = arr.dtype
            arr = arr.astype(np.float64).mean(axis=2)
            if np.issubdtype(dtype, np.integer):
                arr = np.rint(arr).astype(dtype)
    if arr.ndim != 2:
        raise SolverError(f"{path}: unsupported image layout {arr.shape}")
    return arr


def _read_exr(path: str) -> NDArray:
    try:
        import OpenEXR  # lazy: only EXR files need it
    except ImportError as exc:  # pragma: no cover - OpenEXR is a project dependency
        raise SolverError(f"{path}: reading EXR needs the OpenEXR package") from exc
    try:
        channels = OpenEXR.File(path).channels()
    except Exception as exc:  # noqa: BLE001 - OpenEXR raises assorted errors on bad files
        raise SolverError(f"{path}: not a readable OpenEXR file ({exc})") from exc
    if not channels:
        raise SolverError(f"{path}: the EXR file has no channels")
    for name in ("Y", "RGB", "RGBA", "R", "L"):
        if name in channels:
            arr = np.asarray(channels[name].pixels)
            break
    else:
        arr = np.asarray(next(iter(channels.values())).pixels)
    return _to_grey(arr.astype(np.float32, copy=False), path)


def _read_cv2(path: str) -> NDArray:
    import cv2

    data = np.fromfile(path, dtype=np.uint8)
    if data.size == 0:
        raise SolverError(f"{path}: empty file")
    logging = getattr(getattr(cv2, "utils", None), "logging", None)
    level = logging.getLogLevel() if logging else None
    if logging:
        logging.setLogLevel(logging.LOG_LEVEL_SILENT)  # a corrupt file gets our message only
    try:
        arr = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    finally:
        if logging:
            logging.setLogLevel(level)
    if arr is None:
        raise SolverError(f"{path}: not a readable image (PNG, TIFF or EXR expected)")
    return _to_grey(np.asarray(arr), path)


def read_image(path: str | os.PathLike) -> Image:
    """Read a grey image.

    Parameters
    ----------
    path : str or path-like
        PNG or TIFF (8 or 16 bit, or float TIFF) or OpenEXR (float).

    Raises
    ------
    SolverError
        Missing, unreadable, corrupt or non-image file.
    """
    p = os.fspath(path)
    if not os.path.exists(p):
        raise SolverError(f"{p}: no such file")
    if os.path.isdir(p):
        raise SolverError(f"{p}: is a directory, not an image")
    try:
        if p.lower().endswith(EXR_SUFFIXES):
            arr = _read_exr(p)
        else:
            arr = _read_cv2(p)
    except SolverError:
        raise
    except (OSError, ValueError, MemoryError) as exc:
        raise SolverError(f"{p}: cannot read image ({exc})") from exc
    if arr.size == 0:
        raise SolverError(f"{p}: the image has no pixels")
    if np.issubdtype(arr.dtype, np.integer) or arr.dtype == np.bool_:
        return Image(arr, 1.0)
    return Image(arr.astype(np.float32, copy=False), 0.0)


def read_dark_frame(path: str | os.PathLike, shape: tuple[int, int]) -> NDArray[np.float32]:
    """Read a dark frame to subtract from images of ``shape`` (H, W)."""
    img = read_image(path)
    if img.pixels.shape != tuple(shape):
        raise SolverError(
            f"{os.fspath(path)}: dark frame is {img.pixels.shape[1]}x{img.pixels.shape[0]}, "
            f"the image {shape[1]}x{shape[0]}"
        )
    return img.pixels.astype(np.float32)
