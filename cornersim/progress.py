"""A minimal progress bar on stderr with rate and ETA (no dependency, silent when not a TTY
unless forced)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Count finished items and show ``done/total``, items per second and time left.

    Parameters
    ----------
    total : int
        Number of items expected.
    label : str
        Text before the bar.
    stream : file, optional
        Where to draw (default stderr).
    every_s : float
        Least time between redraws, seconds.
    """

    def __init__(self, total: int, label: str = "", stream: TextIO | None = None,
                 every_s: float = 0.2) -> None:
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream or sys.stderr
        self.every_s = every_s
        self.done = 0
        self.start = time.perf_counter()
        self._last = 0.0
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def advance(self, n: int = 1) -> None:
        """Record ``n`` more finished items and redraw when due."""
        self.done += n
        now = time.perf_counter()
        if now - self._last >= self.every_s or self.done >= self.total:
            self._last = now
            self._draw(now)

    def line(self, now: float | None = None) -> str:
        """The progress text as it would be drawn now."""
        now = time.perf_counter() if now is None else now
        elapsed = max(now - self.start, 1e-9)
        rate = self.done / elapsed
        left = (self.total - self.done) / rate if rate > 0 else float("inf")
        width = 24
        filled = int(width * self.done / self.total) if self.total else width
        bar = "#" * filled + "-" * (width - filled)
        eta = f"{left:5.0f} s" if left != float("inf") else "    ? s"
        return (f"{self.label} [{bar}] {self.done}/{self.total} {rate:6.2f}/s "
                f"elapsed {elapsed:5.0f} s eta {eta}")

    def _draw(self, now: float) -> None:
        end = "\r" if self._tty and self.done < self.total else "\n"
        if not self._tty and self.done < self.total and self.done % max(self.total // 10, 1):
            return  # in logs, about ten lines in all
        self.stream.write(self.line(now) + end)
        self.stream.flush()
