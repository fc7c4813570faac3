"""Every figure a result file supports, drawn from the file alone."""

from __future__ import annotations

import functools
from pathlib import Path

import h5py

from eqscan.plot.atlas import atlas_jobs
from eqscan.plot.branches import branch_parameters, plot_fig2, plot_one_parameter
from eqscan.plot.census import plot_census
from eqscan.plot.certify import plot_certify
from eqscan.plot.eigen import eigenvalue_png, plot_branch_eigenvalues
from eqscan.plot.multistart import plot_multistart
from eqscan.plot.parallel import run_jobs
from eqscan.plot.scan import plot_fig1


def plot_all(h5_path, out_dir=None, workers: int | None = 1) -> list[Path]:
    """Draw the figures of ``h5_path`` into ``out_dir`` (default ``<file>_figures``), over
    ``workers`` processes (:func:`eqscan.plot.parallel.run_jobs`; None: one per CPU)."""
    h5_path = Path(h5_path)
    out_dir = Path(out_dir) if out_dir else h5_path.with_name(h5_path.stem + "_figures")
    jobs = figure_jobs(h5_path, out_dir)
    return run_jobs(jobs, workers, first=long_jobs(jobs))


_LONG = (plot_multistart, plot_fig2)     # ≈ 1.1–1.4 s each, the other figures ≈ 0.5–0.6 s


def long_jobs(jobs: list[tuple]) -> list[int]:
    """Indices of the jobs that draw the figures known to take longest (the multistart's
    basins, all branches in C_W), for the workers to start with."""
    return [i for i, (fn, _) in enumerate(jobs) if getattr(fn, "func", fn) in _LONG]


def figure_jobs(h5_path: Path, out_dir: Path) -> list[tuple]:
    """``[(plot function, args)]`` of every figure the file supports, in drawing order."""
    jobs = []
    with h5py.File(h5_path, "r") as f:
        n_controls = f["scan/case"].shape[0] if "scan" in f else 0
        has_fields = "scan" in f and "sigma_q" in f["scan"]
        has_branches = "continuation/branches" in f and len(f["continuation/branches"]) > 0
        branch_labels = list(f["continuation/branches"]) if has_branches else []
        multistart_parents = multistart_groups(f)
        has_census = "census" in f
        n_certified = int(f["certify"].attrs["n_cases"]) if "certify" in f else 0
        has_atlas = "atlas" in f
    if has_fields:
        for k in range(n_controls):
            suffix = "" if n_controls == 1 else f"_case{k:03d}"
            jobs.append((plot_fig1, (h5_path, out_dir / f"fig1_scan{suffix}.png", k)))
    for parameter in branch_parameters(h5_path) if has_branches else ():
        if parameter == "C_W":
            jobs.append((plot_fig2, (h5_path, out_dir / "fig2_continuation.png")))
        else:
            jobs.append((plot_one_parameter, (h5_path, out_dir / f"branches_{parameter}.png",
                                              parameter)))
    jobs += [(plot_branch_eigenvalues, (h5_path, label, eigenvalue_png(out_dir, label)))
             for label in branch_labels]
    for parent in multistart_parents:
        suffix = "" if parent == "/" else "_" + parent.rsplit("/", 1)[-1]
        jobs.append((functools.partial(plot_multistart, parent=parent),
                     (h5_path, out_dir / f"fig3_multistart{suffix}.png")))
    if has_census:
        jobs.append((plot_census, (h5_path, out_dir / "census_graph.png")))
    for k in range(n_certified):
        suffix = "" if n_certified == 1 else f"_case{k:03d}"
        jobs.append((plot_certify, (h5_path, out_dir / f"certify{suffix}.png", k)))
    if has_atlas:
        jobs += atlas_jobs(h5_path, out_dir)
    return jobs


def multistart_groups(f: h5py.File) -> list[str]:
    """Parents of the ``multistart`` groups: "/" for one case, "/cases/caseNNNN" for several."""
    if "multistart" in f:
        return ["/"]
    return [f"/cases/{k}" for k in sorted(f["cases"])] if "cases" in f else []
