"""Headless matplotlib figures written atomically (no pyplot, no global backend state)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cornersim.atomic import write_with_atomic


def new_figure(width_in: float = 6.4, height_in: float = 4.8) -> Any:
    """A matplotlib Figure bound to the Agg canvas (safe in any process, no display)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Any, path: str | Path) -> None:
    """Save a figure as PNG atomically (deterministic metadata: no software/date stamp)."""
    write_with_atomic(path, lambda tmp: fig.savefig(tmp, format="png",
                                                    metadata={"Software": None}))
