"""The census graph, drawn from ``/census`` of a result file alone.

Nodes are the multistart equilibria (x: component, y: α in deg when the file has it), filled
when their component reaches zero gravity (C_W = 0), hollow when the paper's method cannot
reach them; edges join equilibria on one branch (solid: thrust, dashed: C_W or V_e), each
labelled with the folds between them (kind at T in kN).
"""

from __future__ import annotations

import numpy as np
from matplotlib.patches import FancyArrowPatch

from eqscan.io.census_file import read_census
from eqscan.plot.figure import new_figure, save_png


def _layout(eqs: dict) -> tuple[np.ndarray, np.ndarray]:
    comp = np.asarray(eqs["component"])
    y = (np.rad2deg(eqs["alpha_rad"]) if "alpha_rad" in eqs
         else np.arange(len(comp), dtype=float))
    x = comp.astype(float)
    for c in np.unique(comp):        # spread members of one component a little
        idx = np.flatnonzero(comp == c)
        x[idx] += np.linspace(-0.2, 0.2, len(idx)) if len(idx) > 1 else 0.0
    return x, y


def _edge_label(folds: str, scale_kN: bool) -> str:
    if not folds:
        return "no fold"
    parts = [p.split(" at ") for p in folds.split("; ")]
    fmt = (lambda v: f"{float(v) / 1e3:.1f} kN") if scale_kN else (lambda v: f"{float(v):.3g}")
    return "\n".join(f"{k} {fmt(v)}" for k, v in parts)


def plot_census(h5_path, out_png, *, dpi: int = 120):
    """Draw the census graph of ``h5_path`` into ``out_png``; returns its path."""
    c = read_census(h5_path)
    eqs, edges, a = c["equilibria"], c["edges"], c["attrs"]
    x, y = _layout(eqs)
    fig, ax = new_figure(1, 1, figsize=(7.5, 5.0))
    seen = set()
    kN = a.get("value_units") == "N"
    for i in range(len(edges["a"])):
        pa, pb, par = int(edges["a"][i]), int(edges["b"][i]), str(edges["parameter"][i])
        key = (min(pa, pb), max(pa, pb), par)
        if key in seen:
            continue
        seen.add(key)
        thrust = par == "thrust_N"
        ax.add_patch(FancyArrowPatch((x[pa], y[pa]), (x[pb], y[pb]), arrowstyle="-",
                                     connectionstyle=f"arc3,rad={0.15 if thrust else -0.15}",
                                     linestyle="-" if thrust else "--",
                                     color="tab:blue" if thrust else "tab:orange", lw=1.5))
        ax.annotate(_edge_label(str(edges["folds"][i]), kN),
                    ((x[pa] + x[pb]) / 2, (y[pa] + y[pb]) / 2), fontsize=7, ha="center",
                    color="tab:blue" if thrust else "tab:orange")
    zg = np.asarray(eqs["zero_gravity"]).astype(bool)
    ax.scatter(x[zg], y[zg], s=80, c="k", zorder=3, label="reaches zero gravity")
    ax.scatter(x[~zg], y[~zg], s=80, facecolors="white", edgecolors="k", zorder=3,
               label="not reached from zero gravity")
    for k in range(len(x)):
        ax.annotate(f"m{k}", (x[k], y[k]), textcoords="offset points", xytext=(6, 4), fontsize=8)
    ax.plot([], [], "-", color="tab:blue", label="thrust branch")
    ax.plot([], [], "--", color="tab:orange", label="C_W / V_e branch")
    ax.set_xlabel("component (equilibria joined by branches)")
    ax.set_ylabel("alpha (deg)" if "alpha_rad" in eqs else "equilibrium")
    if len(x):
        ax.set_xticks(np.unique(np.asarray(eqs["component"])))
    value = a.get("value_star", float("nan"))
    ax.set_title(f"branch census at T* = {value / 1e3:.2f} kN" if kN else
                 f"branch census at {value:g}", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    return save_png(fig, out_png, dpi)
