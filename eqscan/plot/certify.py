"""The certificate's boxes over the α–β plane, from a result file (Agg backend, file only).

One panel per root p₁, p₂: excluded boxes light (by the test that excluded them), unique
boxes green, undecided boxes red (and their centres marked, since most are tiny); certified equilibria as green dots, the scan's
equilibria (from ``/scan/equilibria`` when present) as black crosses.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import h5py  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from eqscan.io.certify_file import read_certify  # noqa: E402
from eqscan.io.scan_file import read_equilibria  # noqa: E402
from eqscan.plot.figure import save_png  # noqa: E402

_COLOURS = {"excluded_no_domain": "#e8e8e8", "excluded_f0": "#cfe0f3", "excluded_f1": "#f3e3cf",
            "excluded_krawczyk": "#d9d2ea", "unique": "#2ca02c", "undecided": "#d62728"}


def _rects(b, sel):
    a0, a1, c0, c1 = (b[k][sel] for k in ("alpha_lo_deg", "alpha_hi_deg", "beta_lo_deg",
                                            "beta_hi_deg"))
    return np.stack([np.stack([c0, a0], 1), np.stack([c1, a0], 1), np.stack([c1, a1], 1),
                     np.stack([c0, a1], 1)], 1)


def plot_certify(h5_path, out_png, case: int = 0) -> Path:
    """Draw case ``case`` of ``/certify`` in ``h5_path`` into ``out_png``."""
    c = read_certify(h5_path)
    with h5py.File(h5_path, "r") as f:
        scan = read_equilibria(f) if "scan/equilibria" in f else None
    b, meanings = c["boxes"], c["status_meanings"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 6.5), sharey=True)
    for root, ax in zip((1, 2), axes):
        here = (b["case"] == case) & (b["root"] == root)
        for code, name in meanings.items():
            sel = here & (b["status"] == code)
            if sel.any():
                ax.add_collection(PolyCollection(_rects(b, sel), facecolors=_COLOURS[name],
                                                 edgecolors="none" if sel.sum() > 2000 else "#999999",
                                                 linewidths=0.1))
        und = here & np.isin(b["status"], [k for k, n in meanings.items() if n == "undecided"])
        ax.plot(0.5 * (b["beta_lo_deg"][und] + b["beta_hi_deg"][und]),
                0.5 * (b["alpha_lo_deg"][und] + b["alpha_hi_deg"][und]), "s", ms=2.5,
                color=_COLOURS["undecided"], label="undecided (centres)")
        e = c["equilibria"]
        mine = (e["case"] == case) & (e["root"] == root)
        ax.plot(e["beta_deg"][mine], e["alpha_deg"][mine], "o", ms=7, mfc="none", mec="#0b5d0b",
                mew=1.5, label="certified (unique)")
        if scan is not None:
            s = (scan["control_index"] == case) & (scan["root"] == root)
            ax.plot(scan["beta_deg"][s], scan["alpha_deg"][s], "kx", ms=6, label="scan")
        ax.set(title=f"root p{root}", xlabel="beta (deg)", xlim=(b["beta_lo_deg"].min(),
               b["beta_hi_deg"].max()), ylim=(b["alpha_lo_deg"].min(), b["alpha_hi_deg"].max()))
    axes[0].set_ylabel("alpha (deg)")
    handles = [Patch(color=_COLOURS[n], label=n) for n in meanings.values()]
    handles += axes[0].get_legend_handles_labels()[0]
    area = c["cases"]["undecided_area_deg2"][case]
    fig.suptitle(f"interval certificate, case {case}: {c['cases']['n_unique'][case]} unique, "
                 f"undecided area {area:.3g} deg²")
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    out_png = save_png(fig, out_png, dpi=120)
    plt.close(fig)
    return out_png
