"""HDF5 layout of generic bifurcation results: one-parameter diagrams and two-parameter curves.

Model-independent: the names, units and long names of the state and parameter columns come
in a :class:`Variables`. Eigenvalues are stored in the problem's time unit and, when
``seconds_per_time_unit`` is given (a number or one per point), also in 1/s.

::

    <diagram>/                          attrs: eqscan_kind = "bifurcation_diagram", parameter,
                                        parameter_units, state_names, n_branches
      branches/<k>/                     attrs: eqscan_kind = "branch", parent, site, level,
                                        end_status (+ meaning), end_reason, n_points
        point, mode                     dimension scales
        <parameter>, <state names>      columns (point)
        ds, residual, newton_iters, n_unstable (point); stable, step_status (point) uint8 flags
        eig_real, eig_imag (point, mode)            1/<time unit>
        eig_real_per_s, eig_imag_per_s (point, mode) 1/s (with seconds_per_time_unit)
        special_points/                 table (row): label, type, kind, index, <parameter>,
                                        <state names>, status, residual, detail (JSON)
      sites/                            table (row): <parameter>, <state names>, n_hits
    <curve>/                            attrs: eqscan_kind = "curve", curve_kind (fold|hopf),
                                        parameters, end_status, end_reason, n_points
      point, mode; <p1>, <p2>, <state names>, omega, l1, n_unstable, stable, eig_*; special_points/

Labels are AUTO-style running labels (``LAB``) and types (``TY``: EP, LP, HB, BP, UZ, CP, BT,
ZH, GH; :mod:`eqscan.continuation.labels`). The readers need only h5py and numpy.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import h5py
import numpy as np

from eqscan.continuation.branch import END_STATUS_MEANING, STEP_STATUS_MEANING, Branch
from eqscan.continuation.curves import Curve
from eqscan.continuation.diagram import Diagram
from eqscan.continuation.labels import running_labels
from eqscan.io.hdf5 import (make_dimension, read_group, set_attrs, write_array, write_mask,
                            write_table)

_FLAG01 = {0: "false", 1: "true"}


@dataclass(frozen=True)
class Variables:
    """Names of a problem's columns: ``(name, units, long_name)`` per state and per parameter.

    ``time_unit`` names the unit of time of ``x' = f``; eigenvalues are in ``1/time_unit``.
    """

    state: tuple[tuple[str, str, str], ...]
    parameters: tuple[tuple[str, str, str], ...]
    time_unit: str = "1"

    def __post_init__(self) -> None:
        names = [v[0] for v in (*self.state, *self.parameters)]
        bad = [n for n in names if not n or "/" in n]
        if bad or len(set(names)) != len(names):
            raise ValueError(f"Variables: names {names!r} must be distinct, non-empty, without '/'")


def _check_sizes(variables: Variables, n_state: int, n_param: int, what: str) -> None:
    if len(variables.state) != n_state or len(variables.parameters) != n_param:
        raise ValueError(f"{what}: {n_state} states and {n_param} parameter(s), but Variables "
                         f"names {len(variables.state)} states and {len(variables.parameters)}")


def _write_eigenvalues(g: h5py.Group, ev: np.ndarray, variables: Variables, seconds) -> None:
    make_dimension(g, "mode", np.arange(ev.shape[1], dtype=np.int64), "1", "eigenvalue index")
    unit = f"1/{variables.time_unit}" if variables.time_unit != "1" else "1"
    for part in ("real", "imag"):
        write_array(g, f"eig_{part}", getattr(ev, part), units=unit, dims=("point", "mode"),
                    long_name=f"{part} part of the eigenvalues of df/dx (time unit {variables.time_unit})")
        if seconds is not None:
            per_s = getattr(ev, part) / np.broadcast_to(np.asarray(seconds, float), ev.shape[:1])[:, None]
            write_array(g, f"eig_{part}_per_s", per_s, units="1/s", dims=("point", "mode"),
                        long_name=f"{part} part of the eigenvalues of df/dx in 1/s")


def _special_table(g: h5py.Group, special, labels, param_cols, variables: Variables) -> None:
    """``special_points`` table; ``param_cols`` maps column name to a function of a point."""
    cols = {"label": (np.array([lab for lab, _ in labels], dtype=np.int64), "1", "running label (LAB)"),
            "type": (np.array([ty for _, ty in labels], dtype=object), "1", "AUTO-style type (TY)"),
            "kind": (np.array([p.kind for p in special], dtype=object), "1", "eqscan kind"),
            "index": (np.array([p.index for p in special], dtype=np.int64), "1",
                      "point index (interval kinds: between index and index + 1)")}
    for (name, units, long_name), value in param_cols:
        cols[name] = (np.array([value(p) for p in special], dtype=float), units, long_name)
    for j, (name, units, long_name) in enumerate(variables.state):
        cols[name] = (np.array([p.x[j] for p in special], dtype=float), units, long_name)
    cols["status"] = (np.array([p.status for p in special], dtype=object), "1", "located or not")
    cols["residual"] = (np.array([p.residual for p in special], dtype=float), "1", "max |f| there")
    cols["detail"] = (np.array([json.dumps(p.detail, sort_keys=True) for p in special],
                               dtype=object), "1", "kind-specific values (JSON)")
    write_table(g, "special_points", cols)


def _write_states(g: h5py.Group, x: np.ndarray, variables: Variables) -> None:
    for j, (name, units, long_name) in enumerate(variables.state):
        write_array(g, name, x[:, j], units=units, long_name=long_name, dims=("point",))


def _write_stability(g: h5py.Group, n_unstable, stable) -> None:
    write_array(g, "n_unstable", n_unstable, units="1", dims=("point",),
                long_name="eigenvalues with Re > unstable_tol")
    write_mask(g, "stable", stable, _FLAG01, long_name="no eigenvalue with Re > unstable_tol",
               dims=("point",))


def write_branch(parent: h5py.Group, name: str, b: Branch, variables: Variables, labels, *,
                 seconds_per_time_unit=None, attrs=None) -> h5py.Group:
    """One branch of a one-parameter problem as ``parent/name`` (layout in the module docstring)."""
    _check_sizes(variables, b.x.shape[1], 1, f"branch {name!r}")
    g = parent.create_group(name)
    make_dimension(g, "point", np.arange(len(b), dtype=np.int64), "1", "point index along the branch")
    pname, punits, plong = variables.parameters[0]
    write_array(g, pname, b.lam, units=punits, long_name=plong, dims=("point",))
    _write_states(g, b.x, variables)
    for col, long_name in (("ds", "arclength of the step to this point (scaled space)"),
                           ("residual", "max |f| at the point"),
                           ("newton_iters", "Newton iterations of that step")):
        write_array(g, col, getattr(b, col), units="1", long_name=long_name, dims=("point",))
    _write_stability(g, b.n_unstable, b.stable)
    write_mask(g, "step_status", b.step_status, STEP_STATUS_MEANING, dims=("point",),
               long_name="outcome of the step to this point")
    _write_eigenvalues(g, b.eigenvalues, variables, seconds_per_time_unit)
    _special_table(g, b.special, labels, [(variables.parameters[0], lambda p: p.lam)], variables)
    set_attrs(g, {"eqscan_kind": "branch", "n_points": len(b), "end_status": b.end_status,
                  "end_status_meaning": END_STATUS_MEANING[b.end_status],
                  "end_reason": b.end_reason, **(attrs or {})})
    return g


def write_diagram(parent: h5py.Group, name: str, d: Diagram, variables: Variables, *,
                  seconds_per_time_unit=None) -> h5py.Group:
    """A :class:`Diagram` as ``parent/name``: every branch, its connectivity and the sites.

    ``seconds_per_time_unit``: a number (eigenvalues also in 1/s), or None.
    """
    g = parent.create_group(name)
    branches = g.create_group("branches")
    labels = iter(running_labels(p.kind for b in d.branches for p in b.special))
    for k, b in enumerate(d.branches):
        write_branch(branches, str(k), b, variables, [next(labels) for _ in b.special],
                     seconds_per_time_unit=seconds_per_time_unit,
                     attrs={"parent": d.parent[k], "site": d.site[k], "level": d.level[k]})
    (pname, punits, plong), = variables.parameters
    cols = {pname: (np.array([lam for lam, _, _ in d.sites], dtype=float), punits, plong)}
    for j, (sname, units, long_name) in enumerate(variables.state):
        cols[sname] = (np.array([x[j] for _, x, _ in d.sites], dtype=float), units, long_name)
    cols["n_hits"] = (np.array([len(h) for *_, h in d.sites], dtype=np.int64), "1",
                      "branches through the branch point")
    write_table(g, "sites", cols)
    set_attrs(g, {"eqscan_kind": "bifurcation_diagram", "parameter": pname,
                  "parameter_units": punits, "state_names": [v[0] for v in variables.state],
                  "n_branches": len(d.branches),
                  "not_switched": json.dumps([list(item) for item in d.not_switched])})
    return g


def write_curve(parent: h5py.Group, name: str, c: Curve, variables: Variables, *,
                seconds_per_time_unit=None, first_label: int = 1) -> h5py.Group:
    """A fold or Hopf :class:`Curve` as ``parent/name`` (layout in the module docstring)."""
    _check_sizes(variables, c.x.shape[1], 2, f"curve {name!r}")
    g = parent.create_group(name)
    make_dimension(g, "point", np.arange(len(c), dtype=np.int64), "1", "point index along the curve")
    for j, (pname, units, long_name) in enumerate(variables.parameters):
        write_array(g, pname, c.p[:, j], units=units, long_name=long_name, dims=("point",))
    _write_states(g, c.x, variables)
    unit = f"rad/{variables.time_unit}" if variables.time_unit != "1" else "rad"
    write_array(g, "omega", c.omega, units=unit, dims=("point",),
                long_name="Hopf angular frequency (NaN on fold curves and neutral saddles)")
    write_array(g, "l1", c.l1, units="1", dims=("point",),
                long_name="first Lyapunov coefficient (Kuznetsov normalisation; < 0 supercritical)")
    _write_stability(g, c.n_unstable, c.n_unstable == 0)
    _write_eigenvalues(g, c.eigenvalues, variables, seconds_per_time_unit)
    params = [(variables.parameters[j], lambda p, j=j: p.detail[f"p{j + 1}"]) for j in range(2)]
    _special_table(g, c.special, running_labels((p.kind for p in c.special), first_label),
                   params, variables)
    b = c.branch
    set_attrs(g, {"eqscan_kind": "curve", "curve_kind": c.kind, "n_points": len(c),
                  "parameters": [v[0] for v in variables.parameters],
                  "state_names": [v[0] for v in variables.state], "end_status": b.end_status,
                  "end_status_meaning": END_STATUS_MEANING[b.end_status],
                  "end_reason": b.end_reason})
    return g


def _columns(tree: dict) -> dict:
    cols = dict(tree["arrays"])
    ev = cols.pop("eig_real") + 1j * cols.pop("eig_imag")
    ev_s = (cols.pop("eig_real_per_s") + 1j * cols.pop("eig_imag_per_s")
            if "eig_real_per_s" in cols else None)
    special = {k: v for k, v in tree["groups"]["special_points"]["arrays"].items() if k != "row"}
    return {"attrs": tree["attrs"], "columns": cols, "eigenvalues": ev,
            "eigenvalues_per_s": ev_s, "special": special,
            "units": {k: a.get("units") for k, a in tree["array_attrs"].items()}}


def read_curve(path_or_group, name: str) -> dict:
    """``{"attrs", "columns", "eigenvalues", "eigenvalues_per_s", "special", "units"}`` of a curve."""
    tree = read_group(path_or_group, name)
    if tree["attrs"].get("eqscan_kind") != "curve":
        raise ValueError(f"{name!r}: not a curve group (eqscan_kind = {tree['attrs'].get('eqscan_kind')!r})")
    return _columns(tree)


def read_diagram(path_or_group, name: str) -> dict:
    """``{"attrs", "branches": {k: <as read_curve>}, "sites": {column: array}}``; k as int."""
    tree = read_group(path_or_group, name)
    if tree["attrs"].get("eqscan_kind") != "bifurcation_diagram":
        raise ValueError(f"{name!r}: not a bifurcation diagram group "
                         f"(eqscan_kind = {tree['attrs'].get('eqscan_kind')!r})")
    branches = {int(k): _columns(g) for k, g in tree["groups"]["branches"]["groups"].items()}
    sites = {k: v for k, v in tree["groups"]["sites"]["arrays"].items() if k != "row"}
    return {"attrs": tree["attrs"], "branches": dict(sorted(branches.items())), "sites": sites}
