"""Locate a libLLVM that Dr.Jit's LLVM backend can use.

Dr.Jit 1.x needs a libLLVM newer than 15: with LLVM 15 the first kernel aborts the process with
``LLVM ERROR: Cannot select ... fminimum``. Dr.Jit reads the library's path from the
environment variable ``DRJIT_LIBLLVM_PATH`` when it is first imported, so
:func:`configure_llvm` must run before ``import drjit`` (or ``import mitsuba``).
"""

from __future__ import annotations

import glob
import os
import re
import subprocess

#: The oldest libLLVM major version that works with Dr.Jit 1.x.
MIN_LLVM_MAJOR = 16

_SEARCH_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/lib64/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM.dylib",
)
_VERSION = re.compile(r"libLLVM(?:-|\.so\.)(\d+)")


def _llvm_major(path: str) -> int | None:
    """Return the LLVM major version encoded in a library file name, or None."""
    match = _VERSION.search(os.path.basename(path))
    return int(match.group(1)) if match else None


def _candidates() -> list[str]:
    """Every libLLVM file the dynamic linker or the usual directories know of."""
    paths: list[str] = []
    try:
        out = subprocess.run(
            ["ldconfig", "-p"], capture_output=True, text=True, check=False, timeout=10
        ).stdout
        paths += [line.rsplit("=>", 1)[-1].strip() for line in out.splitlines() if "LLVM" in line]
    except (OSError, subprocess.SubprocessError):
        pass
    for pattern in _SEARCH_GLOBS:
        paths += glob.glob(pattern)
    return paths


def find_libllvm() -> str | None:
    """Return the path of the newest usable libLLVM (major >= 16), or None if there is none."""
    best: tuple[int, str] | None = None
    for path in _candidates():
        major = _llvm_major(path)
        if major is None or major < MIN_LLVM_MAJOR or not os.path.exists(path):
            continue
        if best is None or major > best[0]:
            best = (major, path)
    return best[1] if best else None


def configure_llvm() -> str | None:
    """Point Dr.Jit at a usable libLLVM unless the user already chose one.

    Returns
    -------
    str or None
        The library path in ``DRJIT_LIBLLVM_PATH`` afterwards, or None when no usable libLLVM
        exists (the LLVM variants of Mitsuba are then unavailable).
    """
    chosen = os.environ.get("DRJIT_LIBLLVM_PATH")
    if chosen and os.path.exists(chosen):
        return chosen
    found = find_libllvm()
    if found:
        os.environ["DRJIT_LIBLLVM_PATH"] = found
    return found
