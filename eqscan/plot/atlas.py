"""Maps of the equilibrium atlas over a plane of two case dimensions, from the file alone.

``atlas_counts.png``: the number of equilibria, of stable ones and of spin equilibria at
each case (cells labelled with the count; a dot where a multistart ran, folds between
neighbours as short bars across the edge they lie on). ``atlas_sheet.png``: one chosen
connected set of equilibria (``sheet``, default the largest) — its α, β and |ω| over the
plane (blank where it does not exist). The plane is spanned by the first two dimensions of
``/atlas`` (other dimensions at their first value; a 1-D atlas is a plane one cell high).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from eqscan.plot.figure import new_figure, save_png

_COUNTS = (("n_equilibria", "equilibria"), ("n_stable", "stable equilibria"),
           ("n_spin", "spin equilibria"))


def _plane(a: np.ndarray, ndim: int) -> np.ndarray:
    """The first two case dimensions of ``a`` (others at index 0), as (n0, n1, …)."""
    a = a[(slice(None),) * min(ndim, 2) + (0,) * max(ndim - 2, 0)]
    return a[:, None] if ndim == 1 else a


def _read(path) -> dict:
    with h5py.File(path, "r") as f:
        g = f["atlas"]
        dims = [str(d) for d in np.atleast_1d(g.attrs["dimensions"])]
        out = {"dims": dims, "axes": [g[d][()] for d in dims],
               "units": [str(g[d].attrs["units"]) for d in dims]}
        for name in ("n_equilibria", "n_stable", "n_spin", "multistarted", "sheet", "present",
                     "alpha_deg", "beta_deg", "omega_radps"):
            if name in g:
                out[name] = _plane(g[name][()], len(dims))
        folds = g["folds"]
        out["folds"] = {k: folds[k][()] for k in ("src_case", "dst_case", "dimension", "value")}
    if len(out["axes"]) == 1:
        out["axes"].append(np.array([0.0]))
        out["dims"].append("")
        out["units"].append("1")
    return out


def _mesh_edges(v: np.ndarray) -> np.ndarray:
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _map(ax, d: dict, z: np.ndarray, title: str, cmap: str, label_cells: bool) -> None:
    x, y = d["axes"][0], d["axes"][1]
    m = ax.pcolormesh(_mesh_edges(x), _mesh_edges(y), z.T, cmap=cmap, shading="flat")
    ax.figure.colorbar(m, ax=ax)
    if label_cells and z.size <= 900:
        for i, xv in enumerate(x):
            for j, yv in enumerate(y):
                if np.isfinite(z[i, j]):
                    ax.text(xv, yv, f"{z[i, j]:.0f}", ha="center", va="center", fontsize=6)
    ax.set_title(title)
    ax.set_xlabel(f"{d['dims'][0]} ({d['units'][0]})")
    ax.set_ylabel(f"{d['dims'][1]} ({d['units'][1]})" if d["dims"][1] else "")


def _mark_multistarts_and_folds(ax, d: dict) -> None:
    x, y = d["axes"][0], d["axes"][1]
    ms = np.argwhere(d["multistarted"] > 0)
    ax.plot(x[ms[:, 0]], y[ms[:, 1]], "k.", ms=3, label="multistart")
    shape = (x.size, y.size)
    f = d["folds"]
    for i, dim, value in zip(f["src_case"], f["dimension"], f["value"]):
        if dim > 1 or i >= np.prod(shape):
            continue
        a = np.unravel_index(i, shape)
        if dim == 0:
            ax.plot([value, value], [y[a[1]] - 0.3 * _step(y), y[a[1]] + 0.3 * _step(y)], "r-",
                    lw=1)
        else:
            ax.plot([x[a[0]] - 0.3 * _step(x), x[a[0]] + 0.3 * _step(x)], [value, value], "r-",
                    lw=1)


def _step(v: np.ndarray) -> float:
    return float(np.min(np.abs(np.diff(v)))) if v.size > 1 else 1.0


def plot_atlas_counts(path, out_png) -> Path:
    """Number of equilibria, stable ones and spin equilibria over the plane."""
    d = _read(path)
    fig, axes = new_figure(1, 3, figsize=(15, 4.5))
    for ax, (name, title) in zip(axes, _COUNTS):
        _map(ax, d, d[name].astype(float), title, "viridis", True)
        _mark_multistarts_and_folds(ax, d)
    axes[0].legend(loc="upper right", fontsize=7)
    return save_png(fig, out_png, 120)


def plot_atlas_sheet(path, out_png, sheet: int = 0) -> Path:
    """α, β and |ω| of the equilibria of one ``sheet`` over the plane."""
    d = _read(path)
    fig, axes = new_figure(1, 3, figsize=(15, 4.5))
    on = (d["sheet"] == sheet) & (d["present"] > 0)
    first = np.argmax(on, axis=-1)
    has = on.any(axis=-1)
    for ax, name, title in zip(axes, ("alpha_deg", "beta_deg", "omega_radps"),
                               ("alpha (deg)", "beta (deg)", "|omega| (rad/s)")):
        col = np.take_along_axis(d[name], first[..., None], axis=-1)[..., 0]
        _map(ax, d, np.where(has, col, np.nan), f"sheet {sheet}: {title}", "coolwarm", False)
    return save_png(fig, out_png, 120)


def atlas_jobs(path, out_dir) -> list[tuple]:
    """``[(plot function, args)]`` of every atlas figure of ``path`` into ``out_dir``."""
    out_dir = Path(out_dir)
    return [(plot_atlas_counts, (path, out_dir / "atlas_counts.png")),
            (plot_atlas_sheet, (path, out_dir / "atlas_sheet.png"))]


def plot_atlas(path, out_dir) -> list[Path]:
    """Every atlas figure of ``path`` into ``out_dir``."""
    return [fn(*args) for fn, args in atlas_jobs(path, out_dir)]
