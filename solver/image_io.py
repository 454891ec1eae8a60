"""Reading camera images: 8/16-bit PNG and TIFF (OpenCV), float OpenEXR (the project's one
EXR reader, :func:`read_exr`; ``cornersim.io`` wraps it).

Colour PNG/TIFF images are averaged to grey (an alpha channel is dropped); EXR files follow the
channel rule of :func:`read_exr`. Every failure is a :class:`~solver.errors.SolverError` with a
one-line message.
"""

from __future__ import annotations

import contextlib
import io
import os
import struct
import sys
import tempfile
import threading
from collections.abc import Iterator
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
    with _captured_output() as chatter:
        try:
            with OpenEXR.File(p, separate_channels=True) as exr:
                channels = {name: np.asarray(ch.pixels) for name, ch in exr.channels().items()}
            failure = None
        except Exception as exc:  # noqa: BLE001 - the binding raises bare RuntimeError
            failure = exc
    if failure is not None:
        raise SolverError(f"cannot read EXR {p}: the file is corrupt or truncated "
                          f"({_exr_reason(failure, chatter.read(), p)})") from None
    data = _choose_channel(channels, channel, p)
    if data.ndim != 2:
        raise SolverError(f"{p}: channel is not a 2-D image (shape {data.shape})")
    return np.ascontiguousarray(data, dtype=np.float32)


#: One capture of the process's output at a time (file descriptors are process-wide).
_CAPTURE_LOCK = threading.Lock()


@contextlib.contextmanager
def _captured_output() -> Iterator[io.StringIO]:
    """Send what C libraries print on file descriptors 1 and 2 to a buffer while inside.

    libOpenEXR prints ``Warning: ...`` on stdout and details on stderr for a damaged file;
    stdout is the solver's JSON-lines channel, so that chatter must never reach it. The
    buffer, filled on exit, holds it for the error message.
    """
    buffer = io.StringIO()
    with _CAPTURE_LOCK, tempfile.TemporaryFile() as sink:
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        saved = [os.dup(1), os.dup(2)]
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield buffer
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
            sink.seek(0)
            buffer.write(sink.read().decode("utf-8", "replace"))
            buffer.seek(0)


def _exr_reason(exc: Exception, chatter: str, path: str) -> str:
    """The most telling line about why OpenEXR could not read ``path``, without its name."""
    lines = [ln.strip() for ln in chatter.splitlines() if ln.strip()]
    detail = [ln for ln in lines if not ln.startswith("Warning:")]
    text = detail[0] if detail else (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    for prefix in (f"{path}: ", f"'{path}' "):
        text = text.replace(prefix, "")
    return text.rstrip(".")


#: First eight bytes of every PNG file; its IHDR chunk (width, height) follows.
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _cv2_reason(exc: Exception, data: NDArray[np.uint8]) -> str:
    """Why OpenCV could not decode ``data``, in words (its size, for a huge header)."""
    text = str(exc)
    if "CV_IO_MAX_IMAGE_PIXELS" in text or "validateInputImageSize" in text:
        size = ""
        if bytes(data[:8]) == PNG_MAGIC and data.size >= 24:
            w, h = struct.unpack(">II", bytes(data[16:24]))
            size = f" ({w} x {h})"
        return (f"the image header claims more pixels{size} than OpenCV decodes (at most "
                "2^30): a corrupt header, or an image too large to read")
    return "not a readable image (corrupt file?)"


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
    except cv2.error as exc:  # OpenCV's assertion text is no message for a user
        raise SolverError(f"{path}: {_cv2_reason(exc, data)}") from None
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
