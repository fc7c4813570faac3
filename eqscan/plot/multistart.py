"""The multistart's equilibria and basins from a result file (Agg backend, file only).

Left: α–β projection of the converged final states coloured by the unique equilibrium
they reached, basin counts in the legend, the unique equilibria marked (star: stable,
X: unstable; hollow: symmetric) and labelled with their index and, when the file holds a
cross-check, the continuation branch they lie on; labels green when stable, red when not.
Right: one panel per start coordinate (V, α, β, Ω, θ, φ): for each of its grid values (or
bins, for Sobol' starts) the fraction of the starts there that reached each equilibrium
(same colours; grey: not converged), i.e. the basins' share along each coordinate.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import matplotlib
import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.lines import Line2D

from eqscan.io.multistart_file import read_multistart
from eqscan.plot.figure import blank_figure, save_png
from eqscan.plot.scan import stability_colour

_MAX_LEGEND = 20
# fixed margins (constrained layout measured every text first: ≈ 0.65 s of the figure's 1.6)
_LEFT = dict(left=0.045, right=0.445, bottom=0.085, top=0.895)
_RIGHT = dict(left=0.49, right=0.99, bottom=0.085, top=0.87, wspace=0.06, hspace=0.3)


def _colours(k: int) -> np.ndarray:
    """Distinct colours: tab10, then the dark and light halves of tab20b."""
    cmap = matplotlib.colormaps
    base = np.vstack([cmap["tab10"](np.arange(10)), cmap["tab20b"](np.arange(20))])
    return base[np.arange(k) % len(base)]


def basin_fractions(values: np.ndarray, cluster: np.ndarray, k_all: int,
                    max_bins: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Basin shares along one start coordinate.

    ``values`` (N,) of the coordinate, ``cluster`` (N,) the equilibrium reached (−1: none).
    Groups are the distinct values when there are at most ``max_bins`` of them (a grid),
    else ``max_bins`` equal bins. Returns the group centres (G,) and the fractions (G,
    k_all + 1): column k the share of the group's starts that reached equilibrium k, the
    last column those that did not converge; each row sums to 1.
    """
    u = np.unique(np.round(values, 12))
    if u.size <= max_bins:
        centres, group = u, np.searchsorted(u, np.round(values, 12))
    else:
        edges = np.linspace(values.min(), values.max(), max_bins + 1)
        centres = 0.5 * (edges[:-1] + edges[1:])
        group = np.clip(np.searchsorted(edges, values, side="right") - 1, 0, max_bins - 1)
    target = np.where(cluster >= 0, cluster, k_all)
    counts = np.zeros((centres.size, k_all + 1))
    np.add.at(counts, (group, target), 1.0)
    return centres, counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0)


def _coordinate_axis(name: str, unit: str, values: np.ndarray) -> tuple[np.ndarray, str]:
    """Values and axis label for display: radians in degrees."""
    if unit in ("rad", "rad/s"):
        base = name.rsplit("_rad", 1)[0]
        return np.rad2deg(values), f"{base} ({'deg' if unit == 'rad' else 'deg/s'})"
    return values, f"{name} ({unit})"


def _draw_basin_panels(axes, m: dict, colours: np.ndarray) -> None:
    ps, k_all = m["per_start"], len(m["clusters"]["count"])
    names = m["attrs"]["start_names"]
    units = m["attrs"].get("start_units") or ["1"] * len(names)
    grey = np.array([[0.75, 0.75, 0.75, 1.0]])
    all_colours = np.vstack([colours, grey]) if k_all else grey
    for j, ax in enumerate(np.ravel(axes)[:len(names)]):
        centres, frac = basin_fractions(ps["starts"][:, j], ps["cluster"], k_all)
        x, label = _coordinate_axis(names[j], units[j], centres)
        width = 0.8 * (np.min(np.diff(x)) if x.size > 1 else 1.0)
        ax.add_collection(_stacked_bars(x, frac, width, all_colours))
        ax.autoscale_view()
        ax.set_xlabel(label, fontsize=8)
        ax.set_ylim(0, 1)
        ax.tick_params(labelsize=7)
    for ax in np.ravel(axes)[len(names):]:
        ax.set_visible(False)
    np.ravel(axes)[0].set_ylabel("fraction of starts", fontsize=8)


def _stacked_bars(x: np.ndarray, frac: np.ndarray, width: float,
                  colours: np.ndarray) -> PolyCollection:
    """The stacked bars of ``frac`` (G, K) at ``x`` (G,), column k in ``colours[k]``, as one
    collection of G·K rectangles (one ``bar`` call per column cost ≈ 1 ms a rectangle)."""
    top = np.cumsum(frac, axis=1)
    bottom = top - frac
    left = np.broadcast_to((x - width / 2)[:, None], top.shape)
    right = np.broadcast_to((x + width / 2)[:, None], top.shape)
    verts = np.stack([np.stack([left, bottom], -1), np.stack([right, bottom], -1),
                      np.stack([right, top], -1), np.stack([left, top], -1)], axis=2)
    keep = (frac > 0).ravel()
    faces = np.broadcast_to(colours[None, :, :], top.shape + (colours.shape[1],))
    return PolyCollection(verts.reshape(-1, 4, 2)[keep], facecolors=faces.reshape(-1, 4)[keep],
                          linewidths=0)


def _labels(m: dict, k_all: int) -> list[str]:
    cc = m["crosscheck"]
    branch = cc["equilibria"]["branch"] if cc is not None else [""] * k_all
    return [f"{k} ({branch[k]})" if branch[k] else str(k) for k in range(k_all)]


def plot_multistart(h5_path, out_png, *, parent: str = "/") -> Path:
    """Draw the figure from ``<parent>/multistart`` of ``h5_path`` alone (module docstring)."""
    with h5py.File(h5_path, "r") as f:
        m = read_multistart(f[parent])
    ps, cl, at = m["per_start"], m["clusters"], m["attrs"]
    conv = ps["cluster"] >= 0
    lab, k_all = ps["cluster"][conv], len(cl["count"])
    colours, names = _colours(k_all), _labels(m, k_all)
    fig = blank_figure(figsize=(16, 6.8), margins={})
    ax = fig.add_gridspec(1, 1, **_LEFT).subplots()
    x = ps["x"][conv]
    ax.scatter(np.rad2deg(x[:, 2]), np.rad2deg(x[:, 1]), s=60, c=colours[lab], lw=0, alpha=0.5)
    _draw_basin_panels(fig.add_gridspec(2, 3, **_RIGHT).subplots(sharey=True), m, colours)
    fig.text((_RIGHT["left"] + _RIGHT["right"]) / 2, 0.905, "basin fractions per start "
             "coordinate (same colours; grey: not converged)", fontsize=10, ha="center")
    handles = []
    for k in range(k_all):
        a_k, b_k = np.rad2deg(cl["alpha_rad"][k]), np.rad2deg(cl["beta_rad"][k])
        marker = "*" if cl["stable"][k] else "X"
        face = "none" if cl["symmetric"][k] else colours[k]
        ax.scatter([b_k], [a_k], s=190, marker=marker, facecolors=face, edgecolors="k",
                   lw=1.2, zorder=3)
        ax.annotate(names[k], (b_k, a_k), xytext=(7, 5), textcoords="offset points", fontsize=9,
                    color=stability_colour(bool(cl["stable"][k])), fontweight="bold")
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
    ax.set_xlabel("β (deg)")
    ax.set_ylabel("α (deg)")
    ax.grid(alpha=0.3)
    u = (at["da_deg"], at["de_deg"], at["dr_deg"])
    other = ", ".join(f"{v} {key.replace('_', ' ')}" for key, v in counts.items()
                      if key != "converged" and v)
    fig.suptitle(f"Multistart, T/T_max = {at['thrust_fraction']:g}, u = ({u[0]:g}, {u[1]:g}, "
                 f"{u[2]:g}) deg: {at['n_starts']} starts, {int(conv.sum())} converged; {other}",
                 fontsize=10)
    return save_png(fig, out_png, dpi=120)
