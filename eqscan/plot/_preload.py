"""What the figure workers' fork server imports (:mod:`eqscan.plot.parallel`).

Every figure module, and one throw-away figure drawn with a symmetric-log axis and a
title: matplotlib builds its font cache, the FreeType face and the mathtext parser (the
log axes' tick labels are 10^k in mathtext) on first use, ≈ 0.15-0.2 s that each worker
forked from the server would otherwise pay again on its first figure. Importing this
module has that side effect on purpose; nothing else imports it.
"""

from __future__ import annotations

import eqscan.plot.all  # noqa: F401  (the workers' figure functions, imported once here)
from eqscan.plot.figure import new_figure


def _draw_once() -> None:
    fig, ax = new_figure(1, 1, figsize=(2, 2), margins={})
    ax.plot([0.0, 10.0], [0.0, 100.0])
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_title("warm-up")
    fig.canvas.draw()


_draw_once()
