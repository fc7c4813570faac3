"""The paper's Fig. 1 from a result file: zero contours of σ_q (solid) and σ_r (dotted)
in the α–β plane, Δ < 0 shaded, equilibria marked and labelled, one panel per root."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from eqscan.io.scan_file import case_index, read_equilibria
from eqscan.plot.figure import new_figure, save_png

FLAG_NO_ROOT = 1
STABLE_COLOUR, UNSTABLE_COLOUR = "tab:green", "tab:red"


def stability_colour(stable: bool) -> str:
    """The colour of a stable (green) or unstable (red) equilibrium's marker and label."""
    return STABLE_COLOUR if stable else UNSTABLE_COLOUR


def plot_fig1(h5_path, out_png, control_index: int = 0, window_deg=None) -> Path:
    """Draw Fig. 1 for one case (flat index of sweep point and control vector);
    ``window_deg`` = (α0, α1, β0, β1) zooms."""
    with h5py.File(h5_path, "r") as f:
        g = f["scan"]
        if "sigma_q" not in g:
            raise ValueError(f"{h5_path}: /scan has no grid fields (scan.store_fields = false)")
        a, b = g["alpha_deg"][()], g["beta_deg"][()]
        idx = case_index(g, control_index)
        sq, sr, flags = (g[n][idx] for n in ("sigma_q", "sigma_r", "flags"))
        u = [g[n][control_index] for n in ("da_deg", "de_deg", "dr_deg")]
    eq = read_equilibria(h5_path)
    fig, axes = new_figure(1, 2, figsize=(12, 5.2), sharey=True)
    for r, ax in enumerate(axes):
        no_root = (flags[r] & FLAG_NO_ROOT) != 0
        ax.contourf(b, a, no_root.astype(float), levels=[0.5, 1.5], colors=["0.85"])
        ax.contour(b, a, sq[r], levels=[0.0], colors="k", linewidths=1.0, linestyles="solid")
        ax.contour(b, a, sr[r], levels=[0.0], colors="tab:blue", linewidths=1.2,
                   linestyles="dotted")
        rows = np.flatnonzero((eq["control_index"] == control_index) & (eq["root"] == r + 1))
        for i in rows:
            colour = stability_colour(bool(eq["stable"][i]))
            ax.plot(eq["beta_deg"][i], eq["alpha_deg"][i], "o", ms=7, mfc="none",
                    mec=colour, mew=2)
            ax.annotate(eq["label"][i], (eq["beta_deg"][i], eq["alpha_deg"][i]),
                        xytext=(5, 5), textcoords="offset points", color=colour,
                        fontweight="bold")
        ax.set_title(f"root p{r + 1}: σ_q = 0 (solid), σ_r = 0 (dotted), Δ < 0 shaded")
        ax.set_xlabel("β (deg)")
        if window_deg is not None:
            ax.set_ylim(window_deg[0], window_deg[1])
            ax.set_xlim(window_deg[2], window_deg[3])
    axes[0].set_ylabel("α (deg)")
    fig.suptitle(f"Zero-gravity equilibria, u = (δa, δe, δr) = ({u[0]:g}, {u[1]:g}, {u[2]:g}) deg;"
                 " circles and labels: equilibria (green stable, red unstable)")
    return save_png(fig, out_png, dpi=130)
