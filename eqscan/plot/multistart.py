"""The multistart's equilibria and basins from a result file (Agg backend, file only).

Left: α–β projection of the converged final states coloured by the unique equilibrium
they reached, basin counts in the legend, the unique equilibria marked (star: stable,
X: unstable; hollow: symmetric) and labelled with their index and, when the file holds a
cross-check, the continuation branch they lie on. Right: the same colours at the starts'
α and β (jittered within the grid spacing), i.e. where each basin starts.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import matplotlib
import numpy as np
from matplotlib.lines import Line2D

from eqscan.io.multistart_file import read_multistart
from eqscan.plot.figure import new_figure, save_png

_MAX_LEGEND = 20


def _colours(k: int) -> np.ndarray:
    """Distinct colours: tab10, then the dark and light halves of tab20b."""
    cmap = matplotlib.colormaps
    base = np.vstack([cmap["tab10"](np.arange(10)), cmap["tab20b"](np.arange(20))])
    return base[np.arange(k) % len(base)]


def _jitter(values_deg, rng, frac: float = 0.35) -> np.ndarray:
    """Uniform jitter of ± frac × the smallest spacing between distinct values."""
    u = np.unique(np.round(values_deg, 9))
    step = np.min(np.diff(u)) if u.size > 1 else 1.0
    return values_deg + rng.uniform(-frac * step, frac * step, values_deg.shape)


def _labels(m: dict, k_all: int) -> list[str]:
    cc = m["crosscheck"]
    branch = cc["equilibria"]["branch"] if cc is not None else [""] * k_all
    return [f"{k} ({branch[k]})" if branch[k] else str(k) for k in range(k_all)]


def plot_multistart(h5_path, out_png, *, seed: int = 0, parent: str = "/") -> Path:
    """Draw the figure from ``<parent>/multistart`` of ``h5_path`` alone (module docstring)."""
    with h5py.File(h5_path, "r") as f:
        m = read_multistart(f[parent])
    ps, cl, at = m["per_start"], m["clusters"], m["attrs"]
    conv = ps["cluster"] >= 0
    lab, k_all = ps["cluster"][conv], len(cl["count"])
    colours, names = _colours(k_all), _labels(m, k_all)
    fig, (ax, bx) = new_figure(1, 2, figsize=(14, 6.5))
    x = ps["x"][conv]
    ax.scatter(np.rad2deg(x[:, 2]), np.rad2deg(x[:, 1]), s=60, c=colours[lab], lw=0, alpha=0.5)
    rng = np.random.default_rng(seed)
    a0 = _jitter(np.rad2deg(ps["starts"][conv, 1]), rng)
    b0 = _jitter(np.rad2deg(ps["starts"][conv, 2]), rng)
    bx.scatter(b0, a0, s=3, c=colours[lab], lw=0, alpha=0.6)
    handles = []
    for k in range(k_all):
        a_k, b_k = np.rad2deg(cl["alpha_rad"][k]), np.rad2deg(cl["beta_rad"][k])
        marker = "*" if cl["stable"][k] else "X"
        face = "none" if cl["symmetric"][k] else colours[k]
        ax.scatter([b_k], [a_k], s=190, marker=marker, facecolors=face, edgecolors="k",
                   lw=1.2, zorder=3)
        ax.annotate(names[k], (b_k, a_k), xytext=(7, 5), textcoords="offset points", fontsize=9)
        stab = "stable" if cl["stable"][k] else f"{cl['n_unstable'][k]} unstable"
        sym = ", symmetric" if cl["symmetric"][k] else ""
        if k < _MAX_LEGEND:
            handles.append(Line2D([], [], ls="", marker="o", color=colours[k], label=(
                f"{names[k]}: {cl['count'][k]} starts, V = {cl['V_mps'][k]:.1f} m/s, "
                f"{stab}{sym}")))
    counts = at["status_counts"]
    ax.legend(handles=handles, loc="best", fontsize=7, title=f"{k_all} unique equilibria "
              "(star stable, X unstable, hollow symmetric)", title_fontsize=7)
    ax.set_title("converged final states, coloured by equilibrium reached", fontsize=10)
    bx.set_title("start points (jittered) of the converged starts, same colours", fontsize=10)
    for a in (ax, bx):
        a.set_xlabel("β (deg)")
        a.set_ylabel("α (deg)")
        a.grid(alpha=0.3)
    u = (at["da_deg"], at["de_deg"], at["dr_deg"])
    other = ", ".join(f"{v} {key.replace('_', ' ')}" for key, v in counts.items()
                      if key != "converged" and v)
    fig.suptitle(f"Multistart, T/T_max = {at['thrust_fraction']:g}, u = ({u[0]:g}, {u[1]:g}, "
                 f"{u[2]:g}) deg: {at['n_starts']} starts, {int(conv.sum())} converged; {other}",
                 fontsize=10)
    return save_png(fig, out_png, dpi=120)
