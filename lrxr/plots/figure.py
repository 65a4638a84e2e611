"""What every figure function shares: `pyplot` on first use, a new axes when none is given, and
saving a figure atomically."""

from __future__ import annotations

import io
import os
from pathlib import Path

from lrxr import faults

__all__ = ["axes_or_new", "pyplot", "save_figure"]


def pyplot():
    """`matplotlib.pyplot`, imported on first use."""
    # Imported here, not at the top: pyplot costs ~0.5 s to import and only plotting needs it
    # (matplotlib falls back to Agg by itself when there is no display).
    import matplotlib.pyplot as plt

    return plt


def axes_or_new(ax, figsize: tuple[float, float]):
    """`ax`, or the axes of a new figure of `figsize` inches when `ax` is None."""
    if ax is None:
        _, ax = pyplot().subplots(figsize=figsize)
    return ax


def save_figure(fig, path: str | os.PathLike, *, dpi: float = 110) -> Path:
    """Writes `fig` to `path` (the format from its suffix) through `lrxr.faults.write_atomic`:
    a full disk is a one-line `WriteFault`, and never leaves a half-written image."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format=Path(path).suffix.lstrip(".") or "png", dpi=dpi)
    return faults.write_atomic(path, buffer.getvalue(), what="the figure")
