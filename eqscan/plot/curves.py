"""Generic bifurcation figures drawn from a result file (layout: :mod:`eqscan.io.curves`).

* :func:`plot_parameter_plane`: fold (LP) and Hopf (HB) curves in the ``(p1, p2)`` plane,
  neutral saddles (the continuation of a Hopf curve beyond a Bogdanov–Takens point) dotted,
  codimension-2 points (CP, BT, ZH, GH, BP) marked and labelled with their AUTO type.
* :func:`plot_diagram`: one state against the parameter for every branch of a one-parameter
  diagram; stable stretches solid, unstable dashed; special points marked and labelled.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np

from eqscan.io.curves import read_curve, read_diagram
from eqscan.plot.figure import new_figure, save_png

TYPE_STYLE = {"LP": dict(marker="s", color="tab:red"), "HB": dict(marker="o", color="tab:blue"),
              "BP": dict(marker="^", color="tab:green"), "UZ": dict(marker="x", color="k"),
              "CP": dict(marker="P", color="tab:brown"), "BT": dict(marker="D", color="tab:purple"),
              "ZH": dict(marker="*", color="tab:orange"), "GH": dict(marker="v", color="tab:pink")}
CURVE_COLOR = {"fold": "tab:red", "hopf": "tab:blue"}


def _mark(ax, xs, ys, types, labels) -> None:
    """Markers by type; one annotation per place and type ("BP 2,6" for points that coincide)."""
    places: dict[tuple, list] = {}
    for x, y, ty, lab in zip(xs, ys, types, labels):
        if ty == "EP":
            continue
        ax.plot(x, y, linestyle="none", markersize=7, **TYPE_STYLE[ty])
        places.setdefault((ty, float(np.round(x, 6)), float(np.round(y, 6))), []).append(str(lab))
    for (ty, x, y), labs in places.items():
        ax.annotate(f"{ty} {','.join(labs)}", (x, y), textcoords="offset points", xytext=(4, 4),
                    fontsize=7)


def _stretches(mask: np.ndarray):
    """Masks of the stretches where ``mask`` holds, each grown by one point to join the next."""
    grown = mask.copy()
    grown[1:] |= mask[:-1]
    return grown


def plot_parameter_plane(path: str | Path, names: Sequence[str], out_png: str | Path, *,
                         title: str | None = None) -> Path:
    """Curves ``names`` (groups written by :func:`eqscan.io.curves.write_curve`) in one plane."""
    fig, ax = new_figure(1, 1, figsize=(6.4, 4.8))
    p_names = None
    for name in names:
        c = read_curve(path, name)
        p_names = p_names or list(c["attrs"]["parameters"])
        if list(c["attrs"]["parameters"]) != p_names:
            raise ValueError(f"{name!r}: parameters {c['attrs']['parameters']} differ from {p_names}")
        p1, p2 = (c["columns"][k] for k in p_names)
        kind = c["attrs"]["curve_kind"]
        if kind == "hopf":
            hopf = np.isfinite(c["columns"]["omega"])
            ax.plot(np.where(_stretches(~hopf), p1, np.nan), np.where(_stretches(~hopf), p2, np.nan),
                    ":", color=CURVE_COLOR[kind], linewidth=0.8)
            p1, p2 = np.where(hopf, p1, np.nan), np.where(hopf, p2, np.nan)
        ax.plot(p1, p2, "-", color=CURVE_COLOR[kind], label=f"{name}: {kind} curve")
        sp = c["special"]
        _mark(ax, sp[p_names[0]], sp[p_names[1]], sp["type"], sp["label"])
    ax.set_xlabel(_axis_label(path, names[0], p_names[0]))
    ax.set_ylabel(_axis_label(path, names[0], p_names[1]))
    ax.legend(fontsize=8)
    ax.set_title(title or "fold (LP) and Hopf (HB) curves")
    return _save(fig, out_png)


def _axis_label(path, name, column) -> str:
    units = read_curve(path, name)["units"].get(column) or "1"
    return column if units == "1" else f"{column} [{units}]"


def plot_diagram(path: str | Path, name: str, state: str, out_png: str | Path, *,
                 title: str | None = None) -> Path:
    """``state`` against the parameter, every branch of diagram ``name``."""
    d = read_diagram(path, name)
    pname = d["attrs"]["parameter"]
    if state not in d["attrs"]["state_names"]:
        raise ValueError(f"state {state!r}: the diagram has {d['attrs']['state_names']}")
    fig, ax = new_figure(1, 1, figsize=(6.4, 4.8))
    marks = []
    for k, b in d["branches"].items():
        lam, y, stable = b["columns"][pname], b["columns"][state], b["columns"]["stable"].astype(bool)
        color = matplotlib.colormaps["tab10"].colors[k % 10]
        ax.plot(np.where(_stretches(stable), lam, np.nan), np.where(_stretches(stable), y, np.nan),
                "-", color=color, label=f"branch {k}")
        ax.plot(np.where(_stretches(~stable), lam, np.nan), np.where(_stretches(~stable), y, np.nan),
                "--", color=color)
        sp = b["special"]
        marks += list(zip(sp[pname], sp[state], sp["type"], sp["label"]))
    if marks:
        _mark(ax, *zip(*marks))
    ax.set_xlabel(pname)
    ax.set_ylabel(state)
    ax.legend(fontsize=8)
    ax.set_title(title or "bifurcation diagram (stable solid, unstable dashed)")
    return _save(fig, out_png)


def _save(fig, out_png) -> Path:
    return save_png(fig, out_png, dpi=120)
