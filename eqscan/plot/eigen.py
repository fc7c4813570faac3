"""Eigenvalues along a continuation branch, from a result file (Agg backend, file only).

Left: root locus, the eigenvalues of the complete model at every point of the branch in
the complex plane, coloured by the continuation parameter. Right: their real parts
against the parameter (both on symmetric-log axes, linear within ±1), coloured by mode where a mode can be named, with the special
points (fold, Hopf, branch point) as vertical lines.

The eigenvalues are read from ``/continuation/branches/<label>/eig_real, eig_imag``
(units 1/t̂, t̂ = t·2V_e/c̄) and shown in 1/s, λ_s = λ_t̂ · 2V_e/c̄, when the file's
configuration gives c̄ (``aircraft.cbar_m``); the zero-gravity point (V_e = ∞) then drops out.

Mode names (:func:`name_modes`) come from the eigenvalues alone, not the eigenvectors:
the two leading-edge-flap lags are the real eigenvalues at −1/k3 and −1/k6 (the flap
filter and actuator, ``aircraft.lef_k3_s``, ``lef_k6_s``); if the other eight are three
complex pairs and two reals, the pairs are named by natural frequency |λ| (highest: short
period, middle: Dutch roll, lowest: phugoid) and the reals by |λ| (larger: roll, smaller:
spiral), the conventional ordering of a rigid aircraft near trimmed flight. Any other
pattern is left unnamed. At high-α spin equilibria the modes are coupled and the names
follow that ordering, not a decomposition of the motion.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import h5py
import numpy as np

from eqscan.io.branches import read_branches
from eqscan.plot.figure import new_figure, save_png

MODES = ("short period", "Dutch roll", "phugoid", "roll", "spiral", "flap lag")
_MODE_COLOURS = dict(zip(MODES, ("tab:blue", "tab:orange", "tab:green", "tab:red",
                                 "tab:purple", "tab:brown")))
_INTERVAL_KINDS = ("fold", "hopf", "branch_point")


def name_modes(eig: np.ndarray, flap_poles: tuple[float, ...] = (), rtol: float = 1e-3,
               imag_tol: float = 1e-8) -> np.ndarray:
    """Mode names of one spectrum ``eig`` (10,) complex, in any time unit; "" = unnamed.

    ``flap_poles`` are the flap lags' real eigenvalues in the same unit (matched to
    relative ``rtol``). Both eigenvalues of a pair get the pair's name. Rules: module
    docstring.
    """
    names = np.full(eig.shape, "", dtype=object)
    rest = np.isfinite(eig)
    for pole in flap_poles:
        cand = np.flatnonzero(rest & (np.abs(eig.imag) <= imag_tol)
                              & (np.abs(eig.real - pole) <= rtol * abs(pole)))
        if cand.size:
            i = cand[np.argmin(np.abs(eig.real[cand] - pole))]
            names[i], rest[i] = "flap lag", False
    upper = np.flatnonzero(rest & (eig.imag > imag_tol))
    real = np.flatnonzero(rest & (np.abs(eig.imag) <= imag_tol))
    lower = np.flatnonzero(rest & (eig.imag < -imag_tol))
    if len(upper) != 3 or len(lower) != 3 or len(real) != 2:
        names[rest] = ""
        return names
    for i, name in zip(upper[np.argsort(-np.abs(eig[upper]))], MODES[:3]):
        names[i] = name
        names[lower[np.argmin(np.abs(eig[lower] - np.conj(eig[i])))]] = name
    for i, name in zip(real[np.argsort(-np.abs(eig[real]))], MODES[3:5]):
        names[i] = name
    return names


def _aircraft(h5_path) -> dict:
    with h5py.File(h5_path, "r") as f:
        raw = f.attrs.get("config_json")
    return json.loads(raw).get("aircraft", {}) if raw is not None else {}


def branch_spectrum(h5_path, label: str) -> dict:
    """``{"parameter", "eig" (N, M), "unit", "names" (N, M), "special"}`` of one branch,
    in 1/s when the file gives c̄, else in 1/t̂ (module docstring)."""
    br = read_branches(h5_path, labels=[label])[label]
    c, ev, ac = br["columns"], br["eigenvalues"], _aircraft(h5_path)
    if "cbar_m" in ac:
        with np.errstate(invalid="ignore"):
            ev = ev * (2.0 * c["V_e_mps"] / ac["cbar_m"])[:, None]
        unit = "1/s"
        flaps = tuple(-1.0 / ac[k] for k in ("lef_k3_s", "lef_k6_s") if ac.get(k, 0) > 0)
    else:
        unit, flaps = "1/t_hat", ()
    keep = np.all(np.isfinite(ev), axis=1)
    names = np.array([name_modes(e, flaps) for e in ev[keep]], dtype=object).reshape(-1, ev.shape[1])
    return {"parameter": c["parameter"][keep], "eig": ev[keep], "unit": unit, "names": names,
            "parameter_name": br["attrs"].get("parameter", "parameter"),
            "parameter_units": br["attrs"].get("parameter_units", "1"), "special": br["special"]}


def _special_lines(ax, special: dict) -> None:
    for kind, value in zip(special.get("kind", []), special.get("parameter", [])):
        if kind in _INTERVAL_KINDS:
            ax.axvline(value, color="k", lw=0.8, ls=":")
            ax.annotate(kind, (value, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                        rotation=90, va="top", ha="right")


# fixed margins (one figure per branch: constrained layout would double the drawing time)
_MARGINS = dict(left=0.06, right=0.985, bottom=0.1, top=0.93, wspace=0.16)


def plot_branch_eigenvalues(h5_path, label: str, out_png) -> Path:
    """Root locus and Re(λ) against the parameter for branch ``label`` (module docstring)."""
    s = branch_spectrum(h5_path, label)
    lam, ev, names = s["parameter"], s["eig"], s["names"]
    fig, (ax, bx) = new_figure(1, 2, figsize=(13, 5.2), margins=_MARGINS)
    par = np.broadcast_to(lam[:, None], ev.shape)
    sc = ax.scatter(ev.real.ravel(), ev.imag.ravel(), c=par.ravel(), s=10, cmap="viridis")
    fig.colorbar(sc, ax=ax, label=f"{s['parameter_name']} ({s['parameter_units']})")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xscale("symlog", linthresh=1.0)   # 1/s grows like V_e towards zero gravity
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel(f"Re λ ({s['unit']})")
    ax.set_ylabel(f"Im λ ({s['unit']})")
    ax.set_title(f"branch {label}: root locus", fontsize=10)
    unnamed = names == ""
    bx.scatter(par[unnamed], ev.real[unnamed], s=8, color="0.6", label="not identified")
    for mode in MODES:
        sel = names == mode
        if sel.any():
            bx.scatter(par[sel], ev.real[sel], s=10, color=_MODE_COLOURS[mode], label=mode)
    bx.axhline(0.0, color="k", lw=0.8)
    bx.set_yscale("symlog", linthresh=1.0)
    _special_lines(bx, s["special"])
    bx.set_xlabel(f"{s['parameter_name']} ({s['parameter_units']})")
    bx.set_ylabel(f"Re λ ({s['unit']})")
    bx.set_title("real parts; modes named by frequency ordering (eigenvalues only)", fontsize=10)
    bx.legend(fontsize=7, loc="best")
    for a in (ax, bx):
        a.grid(alpha=0.3)
    return save_png(fig, out_png, dpi=110)


def file_stem(label: str) -> str:
    """A file-name-safe form of a branch label: A' → A_flip, c1-B → c1-B."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", label.replace("'", "_flip"))


def plot_all_branch_eigenvalues(h5_path, out_dir) -> list[Path]:
    """One eigenvalue figure per branch: ``<out_dir>/fig4_eigenvalues_<label>.png``."""
    with h5py.File(h5_path, "r") as f:
        labels = list(f["continuation/branches"]) if "continuation/branches" in f else []
    return [plot_branch_eigenvalues(h5_path, k, eigenvalue_png(out_dir, k)) for k in labels]


def eigenvalue_png(out_dir, label: str) -> Path:
    """``<out_dir>/fig4_eigenvalues_<label>.png`` (label made file-name-safe)."""
    return Path(out_dir) / f"fig4_eigenvalues_{file_stem(label)}.png"
