"""The file formats of cornersim, in one place: EXR, PNG/TIFF and JSON, every write atomic.

* EXR (float32 irradiance): :func:`write_exr` writes one ZIP-compressed channel ``Y``
  (the bytes of :func:`encode_exr`);
  :func:`read_exr` is the solver's reader (:func:`solver.image_io.read_exr`, its channel rule:
  ``Y``, else the only non-alpha channel, else the mean of ``R``, ``G``, ``B``, else an error
  naming the channels), its :class:`~solver.errors.SolverError` raised again as a
  :class:`~cornersim.errors.CornersimError` with the same one-line message.
* Images (digital numbers): :func:`write_image` writes PNG (uint8/uint16) or TIFF
  (uint8/uint16/float32) with OpenCV (the bytes of :func:`encode_image`); a PNG of fewer
  significant bits than its depth (a 12-bit sensor in 16-bit PNG) gets an ``sBIT`` chunk
  (:mod:`cornersim.png`). Images are read with :func:`solver.image_io.read_image`.
* JSON: one policy, :func:`json_text` / :func:`write_json`: keys sorted (equal objects give
  equal bytes), two-space indent, a final newline, and NaN or infinity refused with a
  one-line CornersimError (strict JSON; nothing is written).

Every writer goes through :mod:`cornersim.atomic` (a temporary file in the destination folder,
then :func:`os.replace`), so a failure never leaves a partial output file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cornersim.atomic import write_bytes_atomic, write_text_atomic
from cornersim.errors import CornersimError

#: Name of the single channel of the irradiance EXR files.
CHANNEL = "Y"

#: Image file suffixes :func:`write_image` accepts.
IMAGE_SUFFIXES = (".png", ".tif", ".tiff")


# -- EXR ----------------------------------------------------------------------------------------

def read_exr(path: str | os.PathLike, channel: str | None = None) -> np.ndarray:
    """Read one channel of an OpenEXR file as a float32 2-D array (row 0 = top).

    Parameters
    ----------
    path : path-like
        The EXR file.
    channel : str, optional
        Channel to read; by default the channel rule of :func:`solver.image_io.read_exr`.

    Raises
    ------
    CornersimError
        If the file is missing, not an EXR, or lacks the channel (the solver's message).
    """
    from solver.errors import SolverError
    from solver.image_io import read_exr as solver_read_exr

    try:
        return solver_read_exr(path, channel)
    except SolverError as exc:
        raise CornersimError(str(exc)) from None


def encode_exr(image: ArrayLike, attributes: dict | None = None,
               channel: str = CHANNEL) -> bytes:
    """The bytes of a one-channel float32 ZIP-compressed EXR of a 2-D image.

    Parameters
    ----------
    image : array_like, shape (H, W)
        Irradiance; converted to float32.
    attributes : dict of str, optional
        Extra string header attributes.
    channel : str
        Channel name (default ``Y``).

    Returns
    -------
    bytes
        Exactly what :func:`write_exr` writes.
    """
    import io

    import OpenEXR

    img = np.ascontiguousarray(np.asarray(image, dtype=np.float32))
    if img.ndim != 2:
        raise CornersimError(f"EXR image must be 2-D, got shape {img.shape}")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for k, v in (attributes or {}).items():
        header[str(k)] = str(v)
    stream = io.BytesIO()
    with OpenEXR.File(header, {channel: img}) as exr:
        exr.write(stream)
    return stream.getvalue()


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
    write_bytes_atomic(path, encode_exr(image, attributes, channel))


# -- PNG / TIFF ---------------------------------------------------------------------------------

def check_image_path(path: str | os.PathLike, image_dtype: np.dtype) -> None:
    """Raise CornersimError unless ``path``'s format can hold images of ``image_dtype``."""
    check_image_format(Path(path).suffix, image_dtype, path)
    check_output_folder(Path(path).parent if str(Path(path).parent) else Path("."))


def check_output_folder(folder: str | os.PathLike) -> None:
    """Raise a one-line CornersimError unless ``folder`` is an existing directory."""
    folder = Path(folder)
    if folder.is_dir():
        return
    # Walk up to the first path that exists: a regular file there is the real fault.
    for above in (folder, *folder.parents):
        if above.exists():
            if not above.is_dir():
                raise CornersimError(f"output folder {folder} cannot exist: {above} is a file, "
                                     "not a directory")
            break
    raise CornersimError(f"output folder {folder} does not exist")


def encode_image(image: np.ndarray, suffix: str, name: str | os.PathLike | None = None,
                 significant_bits: int | None = None) -> bytes:
    """The bytes of a DN image file: PNG (uint8/uint16) or TIFF (uint8/uint16/float32).

    Parameters
    ----------
    image : numpy.ndarray
        The DN image.
    suffix : str
        ``.png``, ``.tif`` or ``.tiff``: the format.
    name : path-like, optional
        The file the bytes are for, named in error messages.
    significant_bits : int, optional
        Bits of the DN that are significant (a 12-bit sensor in a 16-bit PNG): a PNG with
        fewer than its depth gets an ``sBIT`` chunk (:mod:`cornersim.png`).

    Returns
    -------
    bytes
        Exactly what :func:`write_image` writes.

    Parameters
    ----------
    path : path-like
    image : ndarray
    significant_bits : int, optional
        Bits per pixel that carry data (a sensor's ADC bits). A PNG whose bit depth is larger
        gets an ``sBIT`` chunk saying so (:func:`cornersim.png.add_sbit`); the pixel values are
        written unchanged. Ignored for TIFF and when equal to the PNG's depth.

    Raises
    ------
    CornersimError
        For an unsupported suffix or dtype, or when the encoder fails.
    """
    import cv2

    label = name if name is not None else f"image{suffix}"
    check_image_format(suffix, image.dtype, label)
    arr = np.ascontiguousarray(image)
    try:
        ok, encoded = cv2.imencode(suffix, arr)
    except cv2.error as exc:
        raise CornersimError(f"cannot write {label}: {str(exc).strip().splitlines()[-1]}"
                             ) from None
    if not ok:
        raise CornersimError(f"cannot write {label}: the {suffix} encoder failed")
    data = encoded.tobytes()
    if suffix.lower() == ".png" and significant_bits is not None \
            and significant_bits < 8 * arr.dtype.itemsize:
        from cornersim.png import add_sbit

        data = add_sbit(data, int(significant_bits))
    return data


def check_image_format(suffix: str, image_dtype: np.dtype, name: str | os.PathLike) -> None:
    """Raise CornersimError unless the format of ``suffix`` can hold ``image_dtype`` images."""
    suffix = suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise CornersimError(f"output {name}: unsupported format '{suffix}' "
                             f"(use {', '.join(IMAGE_SUFFIXES)})")
    if suffix == ".png" and np.dtype(image_dtype) not in (np.uint8, np.uint16):
        raise CornersimError(f"output {name}: PNG cannot hold {np.dtype(image_dtype)} images; "
                             "a noise-free sensor writes float32: use .tif or .tiff")


def write_image(path: str | os.PathLike, image: np.ndarray,
                significant_bits: int | None = None) -> None:
    """Write a DN image: PNG (uint8/uint16) or TIFF (uint8/uint16/float32), atomically.

    The bytes are :func:`encode_image`'s.

    Raises
    ------
    CornersimError
        For an unsupported suffix or dtype, or when the encoder fails.
    """
    path = Path(path)
    check_image_path(path, image.dtype)
    write_bytes_atomic(path, encode_image(image, path.suffix, path, significant_bits))


# -- JSON ---------------------------------------------------------------------------------------

def json_text(obj: Any, indent: int | None = 2) -> str:
    """``obj`` as JSON text by the project's policy: sorted keys, strict (no NaN/inf).

    Parameters
    ----------
    obj : object
        JSON-ready data (dicts, lists, str, int, float, bool, None).
    indent : int or None
        Indent of nested levels; None writes one line (JSON Lines rows). The text of an
        indented document ends with a newline, a one-line row does not.

    Raises
    ------
    CornersimError
        If ``obj`` holds NaN or infinity, or something JSON cannot hold.
    """
    try:
        text = json.dumps(obj, indent=indent, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise CornersimError(f"cannot be written as JSON: {exc}") from None
    return text + "\n" if indent is not None else text


def read_json(path: str | os.PathLike, what: str = "JSON file") -> dict[str, Any]:
    """Read a JSON object from ``path``.

    Raises
    ------
    CornersimError
        One line naming ``what`` and ``path``: unreadable, not UTF-8, not JSON, or not an
        object.
    """
    try:
        obj = json.loads(Path(path).read_bytes().decode("utf-8"))
    except OSError as exc:
        raise CornersimError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise CornersimError(f"{what} {path} is corrupt: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise CornersimError(f"{what} {path} is corrupt: not valid JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise CornersimError(f"{what} {path} is corrupt: not a JSON object")
    return obj


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` to ``path`` as an indented JSON document (:func:`json_text`), atomically.

    Raises
    ------
    CornersimError
        For NaN/inf or non-JSON values (nothing is written) or an unwritable path.
    """
    try:
        text = json_text(obj)
    except CornersimError as exc:
        raise CornersimError(f"{path}: {exc}") from None
    write_text_atomic(path, text)
