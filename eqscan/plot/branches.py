"""Branch figures from a result file: Fig. 2 (the C_W branches) and one-parameter diagrams.

Stable stretches solid, unstable dashed; special points marked by kind and labelled with
AUTO's type names (LP fold, HB Hopf, BP branch point; TF a thrust fold of a speed-family
branch). Everything is read from ``/continuation/branches`` (eqscan.io.branches).

* :func:`plot_fig2`: the C_W branches of the paper's stage, in physical terms: T against
  V_e (the paper's question: which speed for which thrust), α, β, |ω| and γ against V_e, and
  T against C_W. (The paper's top panel, V_e against C_W, is the same curve
  V_e = √(mg/(½ρSC_W)) for every branch and is not drawn.)
* :func:`plot_one_parameter`: every branch continued in one parameter, a chosen list of
  quantities (α, β, V_e, |ω|, T, γ, any column) against the parameter.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.lines import Line2D

from eqscan.continuation.equilibrium import flight_path_rad
from eqscan.io.branches import read_branch_attrs, read_branches
from eqscan.plot.figure import new_figure, save_png

SPECIAL_STYLE = {"fold": dict(marker="s", color="tab:red"),
                 "hopf": dict(marker="o", color="tab:purple"),
                 "branch_point": dict(marker="^", color="tab:green"),
                 "thrust_fold": dict(marker="D", color="tab:orange")}
SPECIAL_LABEL = {"fold": "LP", "hopf": "HB", "branch_point": "BP", "thrust_fold": "TF"}
QUANTITIES = {"alpha_deg": "α (deg)", "beta_deg": "β (deg)", "V_e_mps": "V_e (m/s)",
              "omega_radps": "|ω| (rad/s)", "T_kN": "T (kN)", "gamma_deg": "γ (deg)",
              "C_W": "C_W", "parameter": "parameter"}
_COLORS = matplotlib.colormaps["tab10"].colors


def quantity(cols: dict, name: str) -> np.ndarray:
    """A plotted quantity from branch (or special-point) columns; NaN where it is missing."""
    n = len(cols.get("C_W", cols.get("parameter", [])))
    derived = {"alpha_deg": lambda: np.rad2deg(cols["alpha_rad"]),
               "beta_deg": lambda: np.rad2deg(cols["beta_rad"]),
               "T_kN": lambda: np.asarray(cols["T_N"]) / 1e3,
               "gamma_deg": lambda: np.rad2deg(flight_path_rad(np.stack(
                   [cols[k] for k in ("v", "alpha_rad", "beta_rad", "p_hat", "q_hat", "r_hat",
                                      "lef_cmd_deg", "lef_deg", "theta_rad", "phi_rad")], -1)))}
    try:
        values = derived[name]() if name in derived else cols[name]
    except KeyError:
        return np.full(n, np.nan)
    return np.asarray(values, dtype=float)


def _runs(mask: np.ndarray):
    """(start, stop) of the maximal runs of equal ``mask``, overlapping by one point."""
    edges = np.flatnonzero(np.diff(mask.astype(int))) + 1
    bounds = np.concatenate([[0], edges, [mask.size]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        yield a, min(b + 1, mask.size), bool(mask[a])


def _curve(ax, x, y, stable, color, label=None, k=0):
    """Stable solid, unstable dashed; ``label`` at the last finite point (staggered by k)."""
    ok = np.isfinite(x) & np.isfinite(y)
    for a, b, st in _runs(stable):
        sel = slice(a, b)
        ax.plot(x[sel][ok[sel]], y[sel][ok[sel]], color=color, lw=1.6, ls="-" if st else "--")
    last = np.flatnonzero(ok)
    if label and last.size:
        i = last[-1]
        ax.annotate(label, (x[i], y[i]), xytext=(4, 9 * (k % 3) - 9), textcoords="offset points",
                    color=color, fontweight="bold", va="center", fontsize=8)


def _special_xy(br, xname, yname):
    """(kind, x, y) of the interval special points; y from the special table, or
    interpolated along the branch when the table lacks that quantity."""
    sp, cols = br["special"], br["columns"]
    if not sp:
        return []
    kinds = np.asarray(sp["kind"], dtype=object)
    xs, ys = quantity(sp, xname), quantity(sp, yname)
    out = []
    for r in np.flatnonzero(np.isin(kinds, list(SPECIAL_STYLE))):
        i = int(sp["index"][r])
        x, y = xs[r], ys[r]
        t = _fraction(sp["detail"][r], cols["ds"], i)
        for value, name in ((x, xname), (y, yname)):
            if not np.isfinite(value):
                line = quantity(cols, name)
                value = line[i] if i + 1 >= line.size else (1 - t) * line[i] + t * line[i + 1]
                x, y = (value, y) if name == xname else (x, value)
        out.append((str(kinds[r]), x, y))
    return out


def _fraction(detail: str, ds: np.ndarray, i: int) -> float:
    """Where on interval [i, i + 1] a special point lies: arclength s / ds (0.5 unknown)."""
    s = json.loads(detail or "{}").get("s")
    return 0.5 if s is None or i + 1 >= ds.size or ds[i + 1] == 0 else float(s / ds[i + 1])


def _draw_special(ax, br, xname, yname, seen):
    for kind, x, y in _special_xy(br, xname, yname):
        seen.add(kind)
        ax.plot(x, y, ls="none", ms=7, mfc="none", mew=1.8, zorder=5, **SPECIAL_STYLE[kind])
        ax.annotate(SPECIAL_LABEL[kind], (x, y), xytext=(5, 5), textcoords="offset points",
                    fontsize=7, color=SPECIAL_STYLE[kind]["color"])


def _legend(ax, seen):
    handles = [Line2D([], [], color="k", ls="-", label="stable"),
               Line2D([], [], color="k", ls="--", label="unstable")]
    handles += [Line2D([], [], ls="none", mfc="none", mew=1.8, ms=7,
                       label=f"{SPECIAL_LABEL[k]} {k.replace('_', ' ')}", **SPECIAL_STYLE[k])
                for k in SPECIAL_STYLE if k in seen]
    ax.legend(handles=handles, loc="best", fontsize=7)


def _colour(k: int, label: str):
    color = _COLORS[k % len(_COLORS)]
    return tuple(0.55 * np.asarray(color) + 0.45) if label.endswith("'") else color


def _save(fig, out_png) -> Path:
    return save_png(fig, out_png, dpi=130)


def _of_parameter(branches: dict, parameter: str) -> dict:
    return {k: b for k, b in branches.items() if b["attrs"].get("parameter", "C_W") == parameter}


_FIG2_PANELS = (("V_e_mps", "T_kN"), ("V_e_mps", "alpha_deg"), ("V_e_mps", "beta_deg"),
                ("V_e_mps", "omega_radps"), ("V_e_mps", "gamma_deg"), ("C_W", "T_kN"))


# fixed margins (constrained layout measured every text first: ≈ 0.4 s of the figure's 1.2)
_FIG2_MARGINS = dict(left=0.075, right=0.985, bottom=0.05, top=0.955, wspace=0.2, hspace=0.2)


def plot_fig2(h5_path, out_png, V_max_mps: float = 250.0,
              T_range_frac: tuple[float, float] = (-0.25, 3.0)) -> Path:
    """Fig. 2 from the C_W branches: T, α, β, |ω|, γ against V_e and T against C_W.

    The V_e axes end at ``V_max_mps``; the T axes span ``T_range_frac`` × T_max (the
    branches start at T = ±∞ at C_W = 0); dotted lines mark T = 0 and T = T_max.
    """
    branches = _of_parameter(read_branches(h5_path), "C_W")
    if not branches:
        raise ValueError(f"{h5_path}: /continuation/branches holds no C_W branch")
    T_max = float(next(iter(branches.values()))["attrs"].get("T_max_N", np.nan))
    fig, axes = new_figure(3, 2, figsize=(10, 10.5), margins=_FIG2_MARGINS)
    seeds = sorted({int(b["attrs"]["seed_index"]) for b in branches.values()})
    seen: set[str] = set()
    for n, (label, br) in enumerate(branches.items()):
        color = _colour(seeds.index(int(br["attrs"]["seed_index"])), label)
        stable = br["columns"]["stable"].astype(bool)
        slow = br["columns"]["V_e_mps"] <= V_max_mps     # autoscale on the drawn speeds
        for ax, (xn, yn) in zip(axes.flat, _FIG2_PANELS):
            x = np.where(slow, quantity(br["columns"], xn), np.nan)
            _curve(ax, x, quantity(br["columns"], yn), stable, color, label, n)
            _draw_special(ax, br, xn, yn, seen)
    for ax, (xn, yn) in zip(axes.flat, _FIG2_PANELS):
        ax.set_xlabel(QUANTITIES[xn])
        ax.set_ylabel(QUANTITIES[yn])
        if yn == "T_kN" and np.isfinite(T_max):
            ax.set_ylim(T_range_frac[0] * T_max / 1e3, T_range_frac[1] * T_max / 1e3)
            for level in (0.0, T_max / 1e3):
                ax.axhline(level, color="0.5", lw=0.8, ls=":")
    axes[-1, -1].set_xlim(left=0)
    _legend(axes[0, 0], seen)
    fig.suptitle("Fig. 2: the C_W branches on the complete model (labels: zero-gravity seeds, "
                 "' = flipped attitude; dotted: T = 0, T_max)", fontsize=10)
    return _save(fig, out_png)


def plot_one_parameter(h5_path, out_png, parameter: str,
                       quantities: tuple[str, ...] | None = None,
                       labels: tuple[str, ...] | None = None) -> Path:
    """One-parameter diagram: ``quantities`` against ``parameter`` for every branch of the file
    continued in it (or the branches ``labels``), one panel per quantity.

    Default quantities: α, β, |ω| and V_e, or T instead of V_e when every branch was
    continued at fixed speed.
    """
    branches = _of_parameter(read_branches(h5_path), parameter)
    if labels is not None:
        branches = {k: b for k, b in branches.items() if k in labels}
    if not branches:
        raise ValueError(f"{h5_path}: no branch continued in {parameter!r}")
    if quantities is None:
        speed = all(b["attrs"].get("hold", "speed") == "speed" for b in branches.values())
        quantities = ("alpha_deg", "beta_deg", "T_kN" if speed else "V_e_mps", "omega_radps")
    units = next(iter(branches.values()))["attrs"].get("parameter_units", "")
    rows = -(-len(quantities) // 2)
    fig, axes = new_figure(rows, 2 if len(quantities) > 1 else 1, squeeze=False,
                           figsize=(10, 3.4 * rows + 0.6))
    seen: set[str] = set()
    for n, (label, br) in enumerate(branches.items()):
        stable = br["columns"]["stable"].astype(bool)
        for ax, yn in zip(axes.flat, quantities):
            _curve(ax, quantity(br["columns"], "parameter"), quantity(br["columns"], yn), stable,
                   _colour(n, label), label, n)
            _draw_special(ax, br, "parameter", yn, seen)
    for ax, yn in zip(axes.flat, quantities):
        ax.set_xlabel(f"{parameter} ({units})")
        ax.set_ylabel(QUANTITIES.get(yn, yn))
    for ax in list(axes.flat)[len(quantities):]:
        ax.set_visible(False)
    _legend(axes.flat[0], seen)
    holds = sorted({str(b["attrs"].get("hold", "speed")) for b in branches.values()})
    fig.suptitle(f"equilibria against {parameter} (at fixed {' or '.join(holds)})", fontsize=10)
    return _save(fig, out_png)


def branch_parameters(h5_path) -> list[str]:
    """The parameters of the file's branches, C_W first."""
    names = {a.get("parameter", "C_W") for a in read_branch_attrs(h5_path).values()}
    return sorted(names, key=lambda p: (p != "C_W", p))
