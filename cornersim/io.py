"""The file formats of cornersim, in one place: EXR, PNG/TIFF and JSON, every write atomic.

* EXR (float32 irradiance): :func:`write_exr` writes one ZIP-compressed channel ``Y``;
  :func:`read_exr` is the solver's reader (:func:`solver.image_io.read_exr`, its channel rule:
  ``Y``, else the only non-alpha channel, else the mean of ``R``, ``G``, ``B``, else an error
  naming the channels), its :class:`~solver.errors.SolverError` raised again as a
  :class:`~cornersim.errors.CornersimError` with the same one-line message.
* Images (digital numbers): :func:`write_image` writes PNG (uint8/uint16) or TIFF
  (uint8/uint16/float32) with OpenCV. Images are read with :func:`solver.image_io.read_image`.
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

from cornersim.atomic import write_bytes_atomic, write_text_atomic, write_with_atomic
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
        try:
            with OpenEXR.File(header, {channel: img}) as exr:
                exr.write(str(tmp))
        except RuntimeError as exc:  # OpenEXR's I/O errors: one line, the reason only
            raise CornersimError(f"cannot write {path}: {_exr_reason(exc)}") from None

    write_with_atomic(path, write)


def _exr_reason(exc: Exception) -> str:
    """The reason in an OpenEXR error, without the temporary file's name: ``'Failed to write
    pixel data to image file "/x/.tmp-1.exr". No space left on device.'`` gives ``'No space
    left on device'``."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    if '". ' in text:
        text = text.rsplit('". ', 1)[1]
    return text.rstrip(".")


# -- PNG / TIFF ---------------------------------------------------------------------------------

def check_image_path(path: str | os.PathLike, image_dtype: np.dtype) -> None:
    """Raise CornersimError unless ``path``'s format can hold images of ``image_dtype``."""
    suffix = Path(path).suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise CornersimError(f"output {path}: unsupported format '{suffix}' "
                             f"(use {', '.join(IMAGE_SUFFIXES)})")
    if suffix == ".png" and np.dtype(image_dtype) not in (np.uint8, np.uint16):
        raise CornersimError(f"output {path}: PNG cannot hold {np.dtype(image_dtype)} images; "
                             "a noise-free sensor writes float32: use .tif or .tiff")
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


def write_image(path: str | os.PathLike, image: np.ndarray) -> None:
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

    try:
        ok, encoded = cv2.imencode(path.suffix.lower(), arr)
    except cv2.error as exc:
        raise CornersimError(f"cannot write {path}: {str(exc).strip().splitlines()[-1]}") from None
    if not ok:
        raise CornersimError(f"cannot write {path}: the {path.suffix} encoder failed on a "
                             f"{arr.dtype} image of shape {arr.shape}")
    # Encoded in memory, written by Python: a full disk is an OSError with its reason
    # (atomic_path makes it one line), not an encoder failure.
    write_bytes_atomic(path, encoded.tobytes())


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
