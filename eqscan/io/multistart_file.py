"""HDF5 layout of the 6-D multistart (group ``/multistart``), written and read back.

::

    /multistart                  attrs: thrust_fraction, thrust_N, T_max_N, reference_speed_mps,
                                 da_deg, de_deg, dr_deg, n_starts, n_clusters, status_counts
                                 (JSON), timing (JSON), settings_json, eqscan_kind = "multistart"
      start (start)              dimension scale, start index
      coordinate (coordinate)    string dimension scale: the start columns' names
      coordinate_units (coordinate)  each start column's unit (auxiliary coordinate)
      unknown (unknown)          string dimension scale: the unknowns' names (v, alpha_rad, ...)
      unknown_units (unknown)    each unknown's unit (auxiliary coordinate)
      starts (start, coordinate) start points: V ft/s, α, β rad, Ω rad/s (signed), θ, φ rad;
                                 no single units attribute (see coordinate_units)
      x (start, unknown)         last iterate X = (v, α, β, p̂, q̂, r̂, θ, φ) at V_ref;
                                 ``xarray: ds.x.sel(unknown="alpha_rad")``
      status (start)             uint8, flag_values / flag_meanings of eqscan.solve.status
      iterations (start)         residual + Jacobian evaluations
      residual (start)           max |f| of the weighted residual at x
      cluster (start)            unique equilibrium reached (−1: not converged)
      symmetric (start)          uint8 0/1: converged to a symmetric state
      clusters/                  table (row): cluster, count (basin), representative (start),
                                 symmetric, stable, n_unstable, residual, residual_rhs,
                                 spread, the unknowns, V_mps, p/q/r_radps
        mode (mode)              dimension scale, eigenvalue index (10)
        eig_real, eig_imag (row, mode)  1/t_hat at the equilibrium's own speed
        eig_per_s_real, eig_per_s_imag (row, mode)  1/s
      crosscheck/                (when given) attrs tol, refined, thrust_N
        equilibria/              table (row = cluster): branch, point, distance, matched
        branch_points/           table: label, segment, weight, V_e_mps, the unknowns,
                                 refined, found, equilibrium

The reader needs only h5py and numpy.
"""

from __future__ import annotations

import json
import os

import h5py
import numpy as np

from eqscan._settings import settings_to_dict
from eqscan.io.hdf5 import (atomic_h5, attach_dims, filters, flag_meanings, make_dimension,
                            read_group, set_attrs, write_array, write_json_attr, write_mask,
                            write_table)
from eqscan.io.completeness_file import write_completeness, write_deflation
from eqscan.io.provenance import provenance, write_provenance
from eqscan.solve.status import STATUS_MEANINGS

GROUP = "multistart"
_LONG = {"v": "speed ratio V/V_ref", "alpha_rad": "angle of attack", "beta_rad": "sideslip",
         "p_hat": "roll rate pb/2V_ref", "q_hat": "pitch rate qc/2V_ref",
         "r_hat": "yaw rate rb/2V_ref", "theta_rad": "pitch angle", "phi_rad": "roll angle"}
_SI = (("V_mps", "m/s", "flight speed"), ("p_radps", "rad/s", "roll rate"),
       ("q_radps", "rad/s", "pitch rate"), ("r_radps", "rad/s", "yaw rate"))
_FLAG01 = {0: "false", 1: "true"}


def _unknowns(result: dict) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Names and units of the unknowns, as the solved system declares them."""
    n = np.shape(result["per_start"]["x"])[1]
    names = tuple(result.get("unknown_names") or (f"x{j}" for j in range(n)))
    units = tuple(result.get("unknown_units") or ("1",) * n)
    return names, units


def _unknown_columns(x, names, units) -> dict:
    x = np.asarray(x).reshape(-1, len(names))
    return {n: (x[:, j], u, _LONG.get(n, n)) for j, (n, u) in enumerate(zip(names, units))}


def _write_clusters(g: h5py.Group, c: dict, names, units) -> None:
    k = len(c["count"])
    cols = {"cluster": (np.arange(k, dtype=np.int64), "1", "unique equilibrium index"),
            "count": (c["count"], "1", "basin count: starts converged to it"),
            "representative": (c["representative"], "1", "start whose state is reported"),
            "symmetric": (np.asarray(c["symmetric"], bool), "1", "beta = p = r = 0 within tol"),
            "stable": (np.asarray(c["stable"], bool), "1", "no eigenvalue with Re > tol"),
            "n_unstable": (c["n_unstable"], "1", "eigenvalues with Re > unstable_tol"),
            "residual": (c["residual"], "1", "max |weighted residual|"),
            "residual_rhs": (c["residual_rhs"], "1", "max |eom.rhs| (10 rows, t_hat at V_ref)"),
            "spread": (c["spread"], "1", "largest scaled distance of a member")}
    if "found_by" in c:
        cols["found_by"] = (c["found_by"], "1", "found by: 0 multistart, 1 deflation")
    cols.update(_unknown_columns(c["x"], names, units))
    cols.update({n: (c[n], u, ln) for n, u, ln in _SI})
    t = write_table(g, "clusters", cols)
    make_dimension(t, "mode", np.arange(c["eig"].shape[1] if k else 10, dtype=np.int64), "1",
                   "eigenvalue index (sorted by real, then imaginary part)")
    for key, units, what in (("eig", "1/t_hat", "t_hat = t 2V_e/c at the equilibrium's speed"),
                             ("eig_per_s", "1/s", "per second")):
        ev = np.asarray(c[key]).reshape(k, -1) if k else np.zeros((0, 10), complex)
        for part in ("real", "imag"):
            write_array(t, f"{key}_{part}", getattr(ev, part), units=units, dims=("row", "mode"),
                        long_name=f"{part} part of the complete-model eigenvalues, {what}")


def _write_crosscheck(g: h5py.Group, cc: dict, names, units) -> None:
    h = g.create_group("crosscheck")
    set_attrs(h, {"tol": cc["tol"], "refined": bool(cc["refined"]), "thrust_N": cc["thrust_N"]})
    e = cc["equilibria"]
    write_table(h, "equilibria", {
        "branch": (np.asarray(e["branch"], dtype=object), "1", "branch label, '' = on no branch"),
        "point": (e["point"], "1", "matched branch point (row of branch_points), -1 = none"),
        "distance": (e["distance"], "1", "scaled distance to the nearest branch point"),
        "matched": (np.asarray(e["matched"], bool), "1", "matched within tol")})
    p = cc["branch_points"]
    cols = {"label": (np.asarray(p["label"], dtype=object), "1", "branch label"),
            "segment": (p["segment"], "1", "branch point index k of the segment [k, k+1]"),
            "weight": (p["weight"], "1", "interpolation weight in the segment"),
            "V_e_mps": (p["V_e_mps"], "m/s", "speed interpolated in thrust")}
    cols.update(_unknown_columns(p["x"], names, units))
    cols.update({"refined": (np.asarray(p["refined"], bool), "1", "corrected by the solver"),
                 "found": (np.asarray(p["found"], bool), "1", "matched by an equilibrium"),
                 "equilibrium": (p["equilibrium"], "1", "matching cluster, -1 = missed")})
    write_table(h, "branch_points", cols)


def _write_columns(g: h5py.Group, name: str, values, dim: str, names, units, what: str,
                   long_name: str, comp) -> None:
    """A (start, column) array whose columns have different units: the dimension ``dim`` is
    a string coordinate of the column names (``ds[name].sel({dim: "alpha_rad"})``) and
    ``<dim>_units`` the auxiliary coordinate of each column's unit. The array has no single
    ``units`` attribute, since none would be true for every column (CF 1.10, sec. 3.1)."""
    if len(names) != len(units) or len(names) != values.shape[1]:
        raise ValueError(f"{name}: {values.shape[1]} columns, {len(names)} names, "
                         f"{len(units)} units")
    make_dimension(g, dim, np.asarray(names, dtype=object), "1", f"{what} name")
    write_array(g, f"{dim}_units", np.asarray(units, dtype=object), units="1", dims=(dim,),
                long_name=f"units of each {what}")
    ds = g.create_dataset(name, data=np.asarray(values), **filters(comp))
    set_attrs(ds, {"long_name": long_name, "coordinates": f"{dim}_units"})
    attach_dims(ds, ("start", dim))


def write_multistart(root: h5py.Group, result: dict, crosscheck: dict | None = None) -> h5py.Group:
    """Write :func:`eqscan.multistart.run.run_multistart`'s result (and a cross-check)."""
    g = root.create_group(GROUP)
    ps = result["per_start"]
    n = ps["x"].shape[0]
    names = tuple(result.get("start_names", ())) or tuple(
        f"c{j}" for j in range(ps["starts"].shape[1]))
    x_names, x_units = _unknowns(result)
    start_units = tuple(result.get("start_units") or ("1",) * ps["starts"].shape[1])
    make_dimension(g, "start", np.arange(n, dtype=np.int64), "1", "start index")
    comp = "gzip" if n > 4096 else None
    _write_columns(g, "starts", ps["starts"], "coordinate", names, start_units,
                   "start coordinate", "start points (" + ", ".join(names) + ")", comp)
    _write_columns(g, "x", ps["x"], "unknown", x_names, x_units, "unknown",
                   "last iterate (" + ", ".join(x_names) + ")", comp)
    write_mask(g, "status", ps["status"], STATUS_MEANINGS, long_name="why the solve stopped",
               dims=("start",), compression=comp)
    write_array(g, "iterations", ps["iterations"], units="1", dims=("start",), compression=comp,
                long_name="residual and Jacobian evaluations")
    write_array(g, "residual", ps["residual"], units="1", dims=("start",), compression=comp,
                long_name="max |weighted residual| at the last iterate")
    write_array(g, "cluster", ps["cluster"], units="1", dims=("start",), compression=comp,
                long_name="unique equilibrium reached, -1 = not converged")
    write_mask(g, "symmetric", ps["symmetric"], _FLAG01, dims=("start",), compression=comp,
               long_name="converged to a symmetric state")
    _write_clusters(g, result["clusters"], x_names, x_units)
    if crosscheck is not None:
        _write_crosscheck(g, crosscheck, x_names, x_units)
    if "completeness" in result:
        write_completeness(g, result["completeness"])
    if "deflation" in result:
        d = result["deflation"]
        write_deflation(g, d, len(result["clusters"]["count"]) - len(d["x"]),
                        settings_to_dict(result["settings"].deflation))
    u = result["controls_deg"]
    set_attrs(g, {"eqscan_kind": "multistart", "thrust_N": result["thrust_N"],
                  "T_max_N": result["T_max_N"], "reference_speed_mps": result["reference_speed_mps"],
                  "thrust_fraction": result["settings"].thrust_fraction, "da_deg": u[0],
                  "de_deg": u[1], "dr_deg": u[2], "n_starts": n,
                  "n_clusters": len(result["clusters"]["count"])})
    write_json_attr(g, "status_counts", result["status_counts"])
    write_json_attr(g, "timing", {k: float(v) for k, v in result["timing"].items()})
    write_json_attr(g, "settings_json", settings_to_dict(result["settings"]))
    return g


def save_multistart(path: str | os.PathLike, result: dict, crosscheck: dict | None = None, *,
                    table_hash: str | None = None, overwrite: bool = False) -> None:
    """A self-contained file: provenance and ``/multistart``."""
    with atomic_h5(path, overwrite=overwrite) as h5:
        write_provenance(h5, provenance(table_hash))
        write_multistart(h5, result, crosscheck)


def _table(tree: dict) -> dict:
    return {k: v for k, v in tree["arrays"].items() if k not in ("row", "mode")}


def read_multistart(path_or_group) -> dict:
    """``{"attrs", "per_start", "clusters", "eigenvalues", "eigenvalues_per_s", "status_meanings",
    "crosscheck"}``: per-start arrays by name, the cluster table's columns, complex (K, 10)
    eigenvalues, ``{code: meaning}``, and the cross-check tables (or None)."""
    tree = read_group(path_or_group, GROUP)
    a = tree["arrays"]
    per_start = {k: a[k] for k in ("starts", "x", "status", "iterations", "residual", "cluster",
                                   "symmetric")}
    cl = _table(tree["groups"]["clusters"])
    ev = {key: cl.pop(f"{key}_real") + 1j * cl.pop(f"{key}_imag") for key in ("eig", "eig_per_s")}
    attrs = dict(tree["attrs"])
    for key in ("status_counts", "timing", "settings_json"):
        attrs[key] = json.loads(attrs[key])
    if "coordinate_units" in a:
        attrs["start_names"] = [str(v) for v in a["coordinate"]]
        attrs["start_units"] = [str(v) for v in a["coordinate_units"]]
        attrs["unknown_names"] = [str(v) for v in a["unknown"]]
    else:  # schema 0: integer coordinates, names and units as attributes
        coord = tree["array_attrs"]["coordinate"]
        attrs["start_names"], attrs["start_units"] = coord["names"], coord["coordinate_units"]
        attrs["unknown_names"] = list(tree["array_attrs"]["unknown"].get(
            "names", ("v", "alpha_rad", "beta_rad", "p_hat", "q_hat", "r_hat", "theta_rad",
                      "phi_rad")))
    cc = tree["groups"].get("crosscheck")
    cross = None if cc is None else {"attrs": cc["attrs"],
                                     "equilibria": _table(cc["groups"]["equilibria"]),
                                     "branch_points": _table(cc["groups"]["branch_points"])}
    return {"attrs": attrs, "per_start": per_start, "clusters": cl, "eigenvalues": ev["eig"],
            "eigenvalues_per_s": ev["eig_per_s"],
            "status_meanings": flag_meanings(tree["array_attrs"]["status"]), "crosscheck": cross}
