"""The paper's Fig. 2 from a result file: V_e and T against C_W for every continued branch.

Stable stretches solid, unstable dashed (one colour per zero-gravity seed, the flipped
attitude in a lighter shade); special points marked by kind; branch labels at the ends
of the curves. Everything is read from ``/continuation/branches`` (eqscan.io.branches).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from eqscan.io.branches import read_branches  # noqa: E402

SPECIAL_STYLE = {"fold": dict(marker="s", color="tab:red"),
                 "hopf": dict(marker="o", color="tab:purple"),
                 "branch_point": dict(marker="^", color="tab:green"),
                 "thrust_fold": dict(marker="D", color="tab:orange")}
_COLORS = plt.get_cmap("tab10").colors


def _runs(mask: np.ndarray):
    """(start, stop) of the maximal runs of equal ``mask``, overlapping by one point."""
    edges = np.flatnonzero(np.diff(mask.astype(int))) + 1
    bounds = np.concatenate([[0], edges, [mask.size]])
    for a, b in zip(bounds[:-1], bounds[1:]):
        yield a, min(b + 1, mask.size), bool(mask[a])


def _draw_branch(axes, label, br, color, T_scale, k):
    """Curves of one branch in both panels, its label at its last finite point (staggered by k)."""
    c = br["columns"]
    x, ys = c["C_W"], (c["V_e_mps"], c["T_N"] / T_scale)
    stable = c["stable"].astype(bool)
    for ax, y in zip(axes, ys):
        ok = np.isfinite(x) & np.isfinite(y)
        for a, b, st in _runs(stable):
            sel = slice(a, b)
            ax.plot(x[sel][ok[sel]], y[sel][ok[sel]], color=color, lw=1.6,
                    ls="-" if st else "--")
        last = np.flatnonzero(ok)
        if last.size:
            i = last[-1]
            ax.annotate(label, (x[i], y[i]), xytext=(4, 9 * (k % 3) - 9), textcoords="offset points",
                        color=color, fontweight="bold", va="center")


def _draw_special(axes, br, T_scale, seen):
    sp = br["special"]
    kinds = np.asarray(sp["kind"], dtype=object)
    for kind, style in SPECIAL_STYLE.items():
        rows = np.flatnonzero(kinds == kind)
        if not rows.size:
            continue
        seen.add(kind)
        for ax, y in zip(axes, (sp["V_e_mps"][rows], sp["T_N"][rows] / T_scale)):
            ax.plot(sp["C_W"][rows], y, ls="none", ms=7, mfc="none", mew=1.8, zorder=5, **style)


def _legend(ax, seen):
    handles = [Line2D([], [], color="k", ls="-", label="stable"),
               Line2D([], [], color="k", ls="--", label="unstable")]
    handles += [Line2D([], [], ls="none", mfc="none", mew=1.8, ms=7, label=k.replace("_", " "),
                       **SPECIAL_STYLE[k]) for k in SPECIAL_STYLE if k in seen]
    ax.legend(handles=handles, loc="upper right", fontsize=8)


def plot_fig2(h5_path, out_png, V_max_mps: float = 250.0,
              T_range_frac: tuple[float, float] = (-0.25, 3.0)) -> Path:
    """Draw Fig. 2: V_e (top) and T (bottom, kN) against C_W for every branch of the file.

    The T axis spans ``T_range_frac`` × T_max (the branches start at T = ±∞ at C_W = 0);
    dotted lines mark T = 0 and T = T_max.
    """
    branches = read_branches(h5_path)
    if not branches:
        raise ValueError(f"{h5_path}: /continuation/branches holds no branch")
    T_max = float(next(iter(branches.values()))["attrs"].get("T_max_N", np.nan))
    fig, axes = plt.subplots(2, 1, figsize=(8, 8.5), sharex=True, constrained_layout=True)
    seeds = sorted({int(b["attrs"]["seed_index"]) for b in branches.values()})
    seen: set[str] = set()
    for n, (label, br) in enumerate(branches.items()):
        k = seeds.index(int(br["attrs"]["seed_index"]))
        color = _COLORS[k % len(_COLORS)]
        if label.endswith("'"):
            color = tuple(0.55 * np.asarray(color) + 0.45)
        _draw_branch(axes, label, br, color, 1e3, n)
        _draw_special(axes, br, 1e3, seen)
    axes[0].set_ylim(0, V_max_mps)
    axes[0].set_ylabel("V_e (m/s)")
    if np.isfinite(T_max):
        axes[1].set_ylim(T_range_frac[0] * T_max / 1e3, T_range_frac[1] * T_max / 1e3)
        for level, text in ((0.0, "T = 0"), (T_max / 1e3, "T_max")):
            axes[1].axhline(level, color="0.5", lw=0.8, ls=":")
            axes[1].annotate(text, (0, level), xytext=(3, 2), textcoords="offset points",
                             xycoords=("axes fraction", "data"), color="0.4", fontsize=8)
    axes[1].set_ylabel("T (kN)")
    axes[1].set_xlabel("C_W")
    axes[1].set_xlim(left=0)
    _legend(axes[0], seen)
    fig.suptitle("Fig. 2: equilibrium speed V_e and thrust T vs C_W (labels: zero-gravity seeds,"
                 " ' = flipped attitude)", fontsize=10)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=130)
    plt.close(fig)
    return out_png
