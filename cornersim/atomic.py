"""Atomic file writes: a file appears whole under its final name, or not at all.

Data go to a temporary file in the destination's directory (same file system), are flushed
and fsync'ed, then renamed over the final name with :func:`os.replace`. A crash or ``kill -9``
can leave only a temporary file, whose name starts with :data:`TEMP_PREFIX`, never a partial
final file. The final file gets the mode an ordinary ``open(path, "w")`` would give it:
``0o666`` less the process's umask (:func:`tempfile.mkstemp` alone makes it ``0o600``). The file
formats on top of it (EXR, images, the JSON policy) are in
:mod:`cornersim.io`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

from cornersim.errors import CornersimError

#: Prefix of temporary files; anything so named in an output folder is debris of a crash.
TEMP_PREFIX = ".tmp-"

#: Mode of a new file before the umask (what :func:`open` asks for).
FILE_MODE = 0o666


def current_umask() -> int:
    """The process's umask, read without changing it where the system allows.

    Linux reports it in ``/proc/self/status``; elsewhere it is read by setting and restoring it
    (:func:`os.umask` has no read-only form).
    """
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path to write to; on success it is renamed to ``path``.

    The temporary name keeps ``path``'s suffix, so libraries that choose a format by suffix
    (OpenCV, OpenEXR) work on it. On any exception the temporary file is removed; an
    ``OSError`` becomes a one-line :class:`~cornersim.errors.CornersimError`.
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=TEMP_PREFIX, suffix=path.suffix, dir=directory)
    except OSError as exc:
        raise CornersimError(f"cannot write {path}: {exc.strerror}") from None
    tmp_path = Path(tmp)
    try:
        os.fchmod(fd, FILE_MODE & ~current_umask())
    finally:
        os.close(fd)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp_path, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if isinstance(exc, OSError):
            raise CornersimError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_with_atomic(path: str | Path, writer: Callable[[Path], None]) -> None:
    """Call ``writer(tmp_path)`` and move its output to ``path`` atomically."""
    with atomic_path(path) as tmp:
        writer(tmp)


def remove_temporaries(directory: str | Path) -> int:
    """Delete crash debris (files named :data:`TEMP_PREFIX`...) below ``directory``; count them."""
    count = 0
    for p in Path(directory).rglob(f"{TEMP_PREFIX}*"):
        with contextlib.suppress(OSError):
            p.unlink()
            count += 1
    return count
