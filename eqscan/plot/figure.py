"""Figures drawn off-screen without touching pyplot's global state.

A :class:`matplotlib.figure.Figure` with its own Agg canvas: saving a PNG needs no GUI and
never changes the backend of a notebook or script that imports eqscan (importing
matplotlib.pyplot with ``matplotlib.use("Agg")`` would)."""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

#: zlib level of the PNGs: Pillow's default, 6, took 0.1-0.3 s more CPU on the study's
#: eleven figures (4.23-4.32 s against 4.01-4.13 s); level 1 writes them 13 % larger
#: (1.24 -> 1.40 MB), the pixels the same (docs/performance.md)
PNG_COMPRESS_LEVEL = 1


def blank_figure(*, figsize, margins: dict | None = None) -> Figure:
    """An empty figure on its own Agg canvas (for subfigures): constrained layout, or,
    with ``margins`` (keywords of :meth:`~matplotlib.figure.Figure.subplots_adjust`),
    those fixed margins. Constrained layout measures every text before the figure is drawn,
    which costs about as much as drawing it: figures drawn many times over (one per
    branch) fix their margins instead."""
    if margins is None:
        fig = Figure(figsize=figsize, layout="constrained")
    else:
        fig = Figure(figsize=figsize)
        fig.subplots_adjust(**margins)
    FigureCanvasAgg(fig)
    return fig


def new_figure(nrows: int, ncols: int, *, figsize, margins: dict | None = None, **subplot_kw):
    """(figure, axes) like ``plt.subplots(nrows, ncols, constrained_layout=True)``, or with
    fixed ``margins`` (:func:`blank_figure`)."""
    fig = blank_figure(figsize=figsize, margins=margins)
    return fig, fig.subplots(nrows, ncols, **subplot_kw)


def save_png(fig: Figure, out_png, dpi: int) -> Path:
    """Write ``fig`` to ``out_png`` (parent directories created), deflated at zlib level 1
    (:data:`PNG_COMPRESS_LEVEL`)."""
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=dpi, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    return out_png

