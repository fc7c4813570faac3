"""HDF5 layout of the branch census (group ``/census``, :mod:`eqscan.continuation.census`).

::

    /census                 attrs: eqscan_kind = "census", value_star (T* N for the aircraft),
                            value_units, tol, n_equilibria, n_components, n_branches, plus
                            the caller's (controls, speed parameter, settings_json)
      equilibria/           table (row = multistart equilibrium): component, zero_gravity,
                            zero_seed, the unknowns
      branches/             table (row = branch): label, equilibrium (start), parameter,
                            n_points, n_folds, zero_gravity, end_reason
      crossings/            table: branch, segment, weight, position, refined, equilibrium
                            (−1: none), distance, the unknowns (at value_star)
      edges/                table: a, b (equilibria), branch, parameter, n_folds, folds (text)
      folds/                table: branch, kind, position, value (T N), V_e_mps
      points/               table: branch, value, the unknowns (every branch point)

Every table opens with ``xarray.open_dataset(path, group="census/edges", engine="h5netcdf")``.
"""

from __future__ import annotations

import h5py
import numpy as np

from eqscan.io.hdf5 import read_group, set_attrs, write_json_attr, write_table

GROUP = "census"


def _unknowns(x, names, units) -> dict:
    x = np.asarray(x, float).reshape(-1, len(names))
    return {n: (x[:, j], u, f"unknown {n}") for j, (n, u) in enumerate(zip(names, units))}


def _branch_rows(census) -> dict:
    b = census.branches
    return {"label": (np.array([r.label for r in b], dtype=object), "1", "branch label"),
            "equilibrium": (np.array([r.equilibrium for r in b], np.int64), "1",
                            "equilibrium the branch starts from"),
            "parameter": (np.array([r.parameter for r in b], dtype=object), "1",
                          "continuation parameter"),
            "n_points": (np.array([len(r.value) for r in b], np.int64), "1", "points"),
            "n_folds": (np.array([len(r.folds) for r in b], np.int64), "1", "folds on it"),
            "zero_gravity": (np.array([r.zero_gravity for r in b], bool), "1",
                             "ends at C_W = 0"),
            "end_reason": (np.array([r.end_reason for r in b], dtype=object), "1",
                           "why the branch ended")}


def _fold_rows(census, value_units: str) -> dict:
    rows = [(i, *f) for i, b in enumerate(census.branches) for f in b.folds]
    col = lambda j, dt: np.array([r[j] for r in rows], dtype=dt)
    return {"branch": (col(0, np.int64), "1", "branch row"),
            "kind": (col(1, object), "1", "thrust_fold, C_W_fold or V_e_mps_fold (what turns)"),
            "position": (col(2, float), "1", "i + 1/2: between points i and i + 1"),
            "value": (col(3, float), value_units, "census value at the fold"),
            "V_e_mps": (col(4, float), "m/s", "speed at the fold")}


def _point_rows(census, names, units, value_units: str) -> dict:
    b = census.branches
    n = len(names)
    cols = {"branch": (np.concatenate([np.full(len(r.value), i, np.int64) for i, r in
                                       enumerate(b)] or [np.zeros(0, np.int64)]), "1",
                       "branch row"),
            "value": (np.concatenate([r.value for r in b] or [np.zeros(0)]), value_units,
                      "census value")}
    cols.update(_unknowns(np.concatenate([r.x for r in b] or [np.zeros((0, n))]), names, units))
    return cols


def write_census(root: h5py.Group, census, names, units, *, value_units: str = "1",
                 attrs: dict | None = None) -> h5py.Group:
    """Write a :class:`~eqscan.continuation.census.Census` with unknowns ``names``/``units``."""
    g = root.create_group(GROUP)
    eqs = {"component": (census.component, "1", "connected set of equilibria"),
           "zero_gravity": (census.zero_gravity, "1", "its component reaches C_W = 0"),
           "zero_seed": (census.zero_seed, "1", "matching zero-gravity scan seed, -1 = none")}
    eqs.update(_unknowns(census.x, names, units))
    write_table(g, "equilibria", eqs)
    write_table(g, "branches", _branch_rows(census))
    c = census.crossings
    cross = {"branch": (c["branch"], "1", "branch row"),
             "segment": (c["segment"], "1", "segment [i, i + 1] of the crossing"),
             "weight": (c["weight"], "1", "interpolation weight in the segment"),
             "position": (c["position"], "1", "i + weight along the branch"),
             "refined": (c["refined"], "1", "corrected by the multistart solver"),
             "equilibrium": (c["equilibrium"], "1", "matched equilibrium, -1 = none"),
             "distance": (c["distance"], "1", "scaled distance to the nearest equilibrium")}
    cross.update(_unknowns(c["x"], names, units))
    write_table(g, "crossings", cross)
    e = census.edges
    write_table(g, "edges", {
        "a": (e["a"], "1", "equilibrium the branch starts from"),
        "b": (e["b"], "1", "equilibrium it reaches"), "branch": (e["branch"], "1", "branch row"),
        "parameter": (e["parameter"], "1", "continuation parameter of the branch"),
        "n_folds": (e["n_folds"], "1", "folds between the two"),
        "folds": (e["folds"], "1", "the folds between them (kind at value)")})
    write_table(g, "folds", _fold_rows(census, value_units))
    write_table(g, "points", _point_rows(census, names, units, value_units))
    set_attrs(g, {"eqscan_kind": "census", "value_star": census.value_star,
                  "value_units": value_units, "tol": census.tol,
                  "n_equilibria": len(census.x), "n_components": census.n_components,
                  "n_branches": len(census.branches), "unknown_names": list(names),
                  **{k: v for k, v in (attrs or {}).items() if k != "settings_json"}})
    if attrs and "settings_json" in attrs:
        write_json_attr(g, "settings_json", attrs["settings_json"])
    return g


def read_census(path_or_group) -> dict:
    """``{"attrs", "equilibria", "branches", "crossings", "edges", "folds", "points"}``:
    attributes and each table's columns (plain numpy; strings as str)."""
    tree = read_group(path_or_group, GROUP)
    tables = {name: {k: v for k, v in t["arrays"].items() if k != "row"}
              for name, t in tree["groups"].items()}
    return {"attrs": tree["attrs"], **tables}
