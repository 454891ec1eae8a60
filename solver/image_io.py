"""Reading camera images: 8/16-bit PNG and TIFF (OpenCV), float OpenEXR (the project's one
EXR reader, :func:`read_exr`; ``cornersim.io`` wraps it).

Colour PNG/TIFF images are averaged to grey (an alpha channel is dropped); EXR files follow the
channel rule of :func:`read_exr`. Every failure is a :class:`~solver.errors.SolverError` with a
one-line message.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver.errors import SolverError

#: File name endings read with OpenEXR; everything else goes through OpenCV.
EXR_SUFFIXES = (".exr",)

#: First four bytes of every OpenEXR file.
EXR_MAGIC = b"\x76\x2f\x31\x01"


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


def _choose_channel(channels: dict[str, NDArray], channel: str | None, path: str) -> NDArray:
    """Apply the channel rule of :func:`read_exr` to separated EXR channels."""
    names = ", ".join(sorted(channels)) or "none"
    if channel is not None:
        if channel not in channels:
            raise SolverError(f"{path} has no channel '{channel}' (channels: {names})")
        return channels[channel]
    if "Y" in channels:
        return channels["Y"]
    colour = [name for name in channels if name != "A"]
    if len(colour) == 1:
        return channels[colour[0]]
    if {"R", "G", "B"} <= set(channels):
        return (channels["R"].astype(np.float64) + channels["G"] + channels["B"]) / 3.0
    raise SolverError(f"{path}: cannot choose a channel among {names} (name one)")


def read_exr(path: str | os.PathLike, channel: str | None = None) -> NDArray[np.float32]:
    """Read one grey channel of an OpenEXR file as a float32 2-D array (row 0 = top).

    The one EXR reader of the project (``cornersim.io.read_exr`` wraps it). Channel rule,
    unless ``channel`` names one: ``Y`` if present; else the only channel other than the
    alpha ``A``; else the mean of ``R``, ``G`` and ``B`` (equal for grey images, such as the
    project's monochromatic renders); else an error naming the channels.

    Parameters
    ----------
    path : str or path-like
        The EXR file.
    channel : str, optional
        Channel to read instead of the rule above.

    Raises
    ------
    SolverError
        One line: the file is missing, not an OpenEXR file, unreadable, lacks the channel, or
        the rule finds none.
    """
    p = os.fspath(path)
    try:
        with open(p, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise SolverError(f"cannot read {p}: {exc.strerror or exc}") from None
    if magic != EXR_MAGIC:
        raise SolverError(f"{p} is not an OpenEXR file")
    try:
        import OpenEXR  # lazy: only EXR files need it
    except ImportError as exc:  # pragma: no cover - OpenEXR is a project dependency
        raise SolverError(f"{p}: reading EXR needs the OpenEXR package") from exc
    try:
        with OpenEXR.File(p, separate_channels=True) as exr:
            channels = {name: np.asarray(ch.pixels) for name, ch in exr.channels().items()}
    except Exception as exc:  # noqa: BLE001 - the binding raises bare RuntimeError on bad files
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SolverError(f"cannot read EXR {p}: {text}") from None
    data = _choose_channel(channels, channel, p)
    if data.ndim != 2:
        raise SolverError(f"{p}: channel is not a 2-D image (shape {data.shape})")
    return np.ascontiguousarray(data, dtype=np.float32)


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
        raise SolverError(f"cannot read {p}: no such file")
    if os.path.isdir(p):
        raise SolverError(f"{p}: is a directory, not an image")
    try:
        if p.lower().endswith(EXR_SUFFIXES):
            arr = read_exr(p)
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
