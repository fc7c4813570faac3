"""HDF5 of a multistart's completeness report and deflation restarts (inside ``/multistart``).

::

    /multistart/completeness    attrs: every number of
                                :func:`eqscan.multistart.completeness.completeness_report`
                                (n_starts, status counts, n_converged, n_clusters, f1, f2,
                                good_turing_missing, good_turing_bound_95, chao1_unseen,
                                basin_fraction_95, added_<method>, added_total)
      basins/                   table (row): count, the plain basins largest first
    /multistart/deflation       attrs: n_local_min, n_restarts, n_new, the settings
      restarts/                 table (row = restarted start): start, found (new cluster
                                row of /multistart/clusters, −1 = none), status (last
                                deflated solve, flag_values of eqscan.solve.status)
"""

from __future__ import annotations

import h5py
import numpy as np

from eqscan.io.hdf5 import read_group, set_attrs, write_mask, write_table
from eqscan.solve.status import STATUS_MEANINGS


def write_completeness(g: h5py.Group, report: dict) -> h5py.Group:
    """``g/completeness`` from a completeness report."""
    h = g.create_group("completeness")
    set_attrs(h, {k: v for k, v in report.items() if k != "basins"})
    write_table(h, "basins", {"count": (np.asarray(report["basins"], np.int64), "1",
                                        "starts that converged to each equilibrium")})
    return h


def write_deflation(g: h5py.Group, deflation: dict, n_clusters_before: int,
                    settings: dict) -> h5py.Group:
    """``g/deflation``: the restarted starts, what each found (rows of the cluster table)."""
    h = g.create_group("deflation")
    set_attrs(h, {"n_local_min": deflation["n_local_min"], "n_restarts": deflation["n_restarts"],
                  "n_new": len(deflation["x"]), **{k: v for k, v in settings.items()}})
    found = np.asarray(deflation["found"], np.int64)
    t = write_table(h, "restarts", {
        "start": (deflation["starts"], "1", "restarted start (index into /multistart/start)"),
        "found": (np.where(found >= 0, found + n_clusters_before, -1), "1",
                  "cluster row it found, -1 = none")})
    status = np.asarray(deflation["status"])
    write_mask(t, "status", np.where(status < 0, 255, status),
               {**STATUS_MEANINGS, 255: "not_run"}, dims=("row",),
               long_name="status of the last deflated solve")
    return h


def read_completeness(f: h5py.Group, parent: str = "/") -> dict | None:
    """The completeness attributes (plus ``basins``) of ``<parent>/multistart`` of an open
    file, or None when it has none."""
    name = f"{parent.rstrip('/')}/multistart/completeness"
    if name not in f:
        return None
    g = read_group(f, name)
    return {**g["attrs"], "basins": g["groups"]["basins"]["arrays"]["count"]}
