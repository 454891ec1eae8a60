"""One writer per dataset folder: an exclusive lock on ``DIR/.lock`` holding the owner's pid.

The lock is :func:`fcntl.flock` on the lock file, so the kernel releases it when its owner dies
in any way (``kill -9`` included): a lock file left by a dead process is stale and simply taken
over. The owner writes its pid in the file, which names it to a second writer. The file is
removed when the owner lets go, so a finished dataset holds no lock file.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from cornersim.errors import CornersimError

#: Name of the lock file inside a dataset folder.
LOCK_NAME = ".lock"


def _holder(path: Path) -> str:
    """The pid written in a lock file, or ``unknown`` when it cannot be read."""
    try:
        text = path.read_text().strip()
    except OSError:
        return "unknown"
    return text if text.isdigit() else "unknown"


def acquire(root: str | os.PathLike) -> int:
    """Take the write lock of the dataset folder ``root``; return its file descriptor.

    Raises
    ------
    CornersimError
        ``DIR is being written by pid N`` when another live process holds it, or when the lock
        file cannot be created.
    """
    path = Path(root) / LOCK_NAME
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise CornersimError(f"cannot write to {root}: {exc.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise CornersimError(f"{root} is being written by pid {_holder(path)}") from None
        # The previous owner may have removed the file between our open and our lock: then
        # we hold a lock on an unlinked file and must start again.
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def release(root: str | os.PathLike, fd: int) -> None:
    """Remove the lock file of ``root`` and let go of the lock ``fd`` (in that order)."""
    with contextlib.suppress(OSError):
        os.unlink(Path(root) / LOCK_NAME)
    os.close(fd)


@contextlib.contextmanager
def folder_lock(root: str | os.PathLike) -> Iterator[None]:
    """Hold the write lock of the dataset folder ``root`` for the ``with`` block."""
    fd = acquire(root)
    try:
        yield
    finally:
        release(root, fd)
