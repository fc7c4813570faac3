"""HDF5 layout of continued equilibrium branches (group ``/continuation/branches``).

::

    /continuation/branches/<label>     attrs: label, seed_index, parameter, parameter_units,
                                       lam_definition, hold ("speed"/"thrust"), start
                                       (description), end_status (+ meaning), end_reason,
                                       reference_speed_mps, T_max_N, n_points,
                                       eqscan_kind = "branch"
      point (point)                    dimension scale, point index along the branch
      mode (mode)                      dimension scale, eigenvalue index
      parameter, lam (point)           continuation parameter (its units) and variable
      v, alpha_rad, beta_rad, p_hat, q_hat, r_hat, lef_cmd_deg, lef_deg, theta_rad, phi_rad
                                       state at the point's own V_e (v = 1)
      da_deg, de_deg, dr_deg (point)   controls
      C_W, C_T, T_N, V_e_mps, gamma_rad, omega_radps (point)
      ds, newton_iters, residual, n_unstable (point)
      stable, feasible (point)         uint8 flags 0/1
      step_status (point)              uint8 flags, eqscan.continuation.StepStatus meanings
      eig_real, eig_imag (point, mode) complete 10th-order model, units of t̂ = t·2V_e/c̄
      eig_per_s_real, eig_per_s_imag (point, mode)   the same in 1/s (NaN at V_e = ∞)
      special_points/                  table (row): kind, index, parameter, C_W, V_e_mps, T_N,
                                       C_T, status, residual, the ten state columns, detail (JSON)

The reader needs only h5py and numpy; files written before ``hold``, ``start``,
``omega_radps`` and the 1/s eigenvalues existed read back without them.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

import h5py
import numpy as np

from eqscan.continuation.branch import END_STATUS_MEANING, STEP_STATUS_MEANING
from eqscan.continuation.equilibrium import EquilibriumBranch
from eqscan._settings import settings_to_dict
from eqscan.model import eom
from eqscan.io.hdf5 import (atomic_h5, make_dimension, read_attrs, read_group, set_attrs,
                            write_array, write_json_attr, write_mask, write_table)
from eqscan.io.provenance import provenance, write_provenance

GROUP = "continuation/branches"
STATE_COLUMNS = eom.STATE_COLUMNS
_POINT_COLUMNS = (("C_W", "1", "weight coefficient mg/(0.5 rho V_e^2 S)"),
                  ("C_T", "1", "thrust coefficient T/(0.5 rho V_e^2 S)"),
                  ("T_N", "N", "thrust m g C_T / C_W"),
                  ("V_e_mps", "m/s", "equilibrium speed sqrt(m g / (0.5 rho S C_W))"),
                  ("gamma_rad", "rad", "flight-path angle, > 0 climbing"),
                  ("omega_radps", "rad/s", "rotation rate |omega|"))
_FLAG01 = {0: "false", 1: "true"}


def _branch_columns(b: EquilibriumBranch) -> dict:
    core = b.branch
    cols = {"parameter": (b.parameter_value, b.parameter_units,
                          f"continuation parameter {b.parameter}"),
            "lam": (core.lam, "1", f"continuation variable {b.lam_definition}")}
    for j, (name, units, long_name) in enumerate(STATE_COLUMNS):
        cols[name] = (b.state[:, j], units, long_name)
    for j, name in enumerate(("da_deg", "de_deg", "dr_deg")):
        cols[name] = (b.controls_deg[:, j], "deg", f"{name[:2]} deflection")
    for name, units, long_name in _POINT_COLUMNS:
        cols[name] = (getattr(b, name), units, long_name)
    cols["ds"] = (core.ds, "1", "arclength of the step to this point (scaled space)")
    cols["newton_iters"] = (core.newton_iters, "1", "Newton iterations of that step")
    cols["residual"] = (core.residual, "1", "max |f| of the continuation system")
    cols["n_unstable"] = (core.n_unstable, "1", "eigenvalues with Re > unstable_tol")
    return cols


def _special_columns(b: EquilibriumBranch) -> dict:
    sp = b.special
    cols = {"kind": (np.array([p.kind for p in sp], dtype=object), "1", "kind of point"),
            "index": (np.array([p.index for p in sp], dtype=np.int64), "1",
                      "point index (interval kinds: between index and index + 1)")}
    for name, units, long_name in (("parameter", b.parameter_units, "parameter"),
                                   *_POINT_COLUMNS[:4], ("residual", "1", "max |f| there")):
        cols[name] = (np.array([getattr(p, name) for p in sp], dtype=float), units, long_name)
    cols["status"] = (np.array([p.status for p in sp], dtype=object), "1", "located or not")
    for j, (name, units, long_name) in enumerate(STATE_COLUMNS):
        cols[name] = (np.array([p.state[j] for p in sp], dtype=float), units, long_name)
    cols["detail"] = (np.array([json.dumps(p.detail, sort_keys=True) for p in sp], dtype=object),
                      "1", "kind-specific values (JSON)")
    return cols


def write_branch(parent: h5py.Group, b: EquilibriumBranch) -> h5py.Group:
    """Write one branch as ``parent/<label>`` (layout in the module docstring)."""
    if not b.label or "/" in b.label:
        raise ValueError(f"branch label {b.label!r}: must be non-empty and contain no '/'")
    g = parent.create_group(b.label)
    n, m = len(b), b.branch.eigenvalues.shape[1]
    make_dimension(g, "point", np.arange(n, dtype=np.int64), "1", "point index along the branch")
    make_dimension(g, "mode", np.arange(m, dtype=np.int64), "1", "eigenvalue index")
    for name, (values, units, long_name) in _branch_columns(b).items():
        write_array(g, name, np.asarray(values), units=units, long_name=long_name, dims=("point",))
    write_mask(g, "stable", b.branch.stable, _FLAG01, long_name="no eigenvalue with Re > 0",
               dims=("point",))
    write_mask(g, "feasible", b.feasible, _FLAG01, dims=("point",),
               long_name="V_e and T inside the configured limits")
    write_mask(g, "step_status", b.branch.step_status, STEP_STATUS_MEANING, dims=("point",),
               long_name="outcome of the step to this point")
    ev = b.branch.eigenvalues
    for part in ("real", "imag"):
        write_array(g, f"eig_{part}", getattr(ev, part), units="1/t_hat", dims=("point", "mode"),
                    long_name=f"{part} part of the complete-model eigenvalues (t_hat = t 2V_e/c)")
        write_array(g, f"eig_per_s_{part}", getattr(b.eigenvalues_per_s, part), units="1/s",
                    dims=("point", "mode"), long_name=f"{part} part of the eigenvalues in 1/s")
    write_table(g, "special_points", _special_columns(b))
    set_attrs(g, {"eqscan_kind": "branch", "label": b.label, "seed_index": b.seed_index,
                  "parameter": b.parameter, "parameter_units": b.parameter_units,
                  "lam_definition": b.lam_definition, "hold": b.hold, "start": b.start,
                  "n_points": n,
                  "end_status": b.branch.end_status,
                  "end_status_meaning": END_STATUS_MEANING[b.branch.end_status],
                  "end_reason": b.end_reason, "reference_speed_mps": b.reference_speed_mps,
                  "T_max_N": b.T_max_N})
    return g


def write_branches(root: h5py.Group, branches: Sequence[EquilibriumBranch],
                   settings=None) -> h5py.Group:
    """Write every branch under ``root/continuation/branches`` (created if absent).

    ``settings`` (an :class:`EquilibriumContinuationSettings`) is stored as the JSON
    attribute ``settings_json`` of ``/continuation``.
    """
    parent = root.require_group(GROUP)
    if settings is not None:
        write_json_attr(parent.parent, "settings_json", settings_to_dict(settings))
    for b in branches:
        write_branch(parent, b)
    return parent


def save_branches(path: str | os.PathLike, branches: Sequence[EquilibriumBranch], *,
                  settings=None, table_hash: str | None = None, overwrite: bool = False) -> None:
    """A self-contained file: branches, provenance and (optionally) the settings used."""
    with atomic_h5(path, overwrite=overwrite) as h5:
        write_provenance(h5, provenance(table_hash))
        write_branches(h5, branches, settings)


def read_branch_attrs(path) -> dict[str, dict]:
    """``{label: attrs}`` of the file's branches (none: {}), without reading their arrays."""
    with h5py.File(path, "r") as f:
        g = f.get(GROUP)
        return {} if g is None else {label: read_attrs(g[label]) for label in g}


def read_branches(path_or_group, labels=None) -> dict[str, dict]:
    """``{label: branch}`` with ``branch = {"attrs", "columns", "eigenvalues",
    "eigenvalues_per_s", "special"}``.

    ``columns`` maps each point column to its array (flags as uint8), ``eigenvalues`` is
    complex (point, mode) in 1/t̂, ``eigenvalues_per_s`` in 1/s (None in older files), ``special`` maps each special-point column to its array (strings
    as ``str``). Labels come sorted by name (HDF5 order); ``labels`` (default: all) reads
    only those branches.
    """
    groups = ({label: read_group(path_or_group, f"{GROUP}/{label}", array_attrs=False)
               for label in labels}
              if labels is not None else read_group(path_or_group, GROUP,
                                                    array_attrs=False)["groups"])
    out = {}
    for label, g in groups.items():
        cols = dict(g["arrays"])
        ev = cols.pop("eig_real") + 1j * cols.pop("eig_imag")
        per_s = (cols.pop("eig_per_s_real") + 1j * cols.pop("eig_per_s_imag")
                 if "eig_per_s_real" in cols else None)
        special = {k: v for k, v in g["groups"]["special_points"]["arrays"].items() if k != "row"}
        out[label] = {"attrs": g["attrs"], "columns": cols, "eigenvalues": ev,
                      "eigenvalues_per_s": per_s, "special": special}
    return out
