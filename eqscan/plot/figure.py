"""Figures drawn off-screen without touching pyplot's global state.

A :class:`matplotlib.figure.Figure` with its own Agg canvas: saving a PNG needs no GUI and
never changes the backend of a notebook or script that imports eqscan (importing
matplotlib.pyplot with ``matplotlib.use("Agg")`` would)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def blank_figure(*, figsize) -> Figure:
    """An empty constrained-layout figure on its own Agg canvas (for subfigures)."""
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def new_figure(nrows: int, ncols: int, *, figsize, **subplot_kw):
    """(figure, axes) like ``plt.subplots(nrows, ncols, constrained_layout=True)``."""
    fig = blank_figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **subplot_kw)


def save_png(fig: Figure, out_png, dpi: int) -> Path:
    """Write ``fig`` to ``out_png`` (parent directories created)."""
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi)
    return out_png
