"""HDF5 layout of the equilibrium atlas (group ``/atlas``), written and read back.

::

    /atlas                       attrs: eqscan_kind = "atlas", dimensions, keys, n_cases,
                                 rounds, left_pending, settings_json
      <dim> (<dim>)              one dimension scale per case dimension (units; the
                                 configuration key in ``key``), e.g. de_deg, dr_deg
      equilibrium (equilibrium)  index of an equilibrium within its case (padded)
      unknown (unknown)          string dimension scale: v, alpha_rad, beta_rad, …
      x (dims…, equilibrium, unknown)   the states X (NaN where not present)
      present (dims…, equilibrium)      uint8 mask: this slot holds an equilibrium
      found_by (dims…, equilibrium)     uint8 flags: multistart / newton / arclength / none
      source_case (dims…, equilibrium)  case (C order) it was tracked from (−1: multistart)
      sheet (dims…, equilibrium)        connected set over the grid (largest first; −1)
      stable, spin (dims…, equilibrium) uint8 masks; alpha_deg, beta_deg, V_mps,
                                 omega_radps, … (dims…, equilibrium) per equilibrium
      n_equilibria, n_stable, n_spin, n_multistart, n_continuation (dims…)
      multistarted (dims…)       uint8 mask: a multistart ran at this case
      ms_<name> (dims…)          the multistart's completeness report per case (n_converged,
                                 f1, good_turing_missing, chao1_unseen, …; NaN: no multistart)
      tracks/                    table (row): src_case, src_eq, dst_case, dst_eq, outcome
                                 (flags: present_newton, present_arclength, ends_at_fold,
                                 unresolved, present_reverse,
                                 leaves_model_range)
      folds/                     table (row): src_case, src_eq, dst_case, dimension (index),
                                 value (the parameter at the fold), s, residual, the unknowns

xarray (h5netcdf) opens ``/atlas`` with the case dimensions as named coordinates:
``xr.open_dataset(f, group="atlas", engine="h5netcdf").n_equilibria.sel(de_deg=0)``.
"""

from __future__ import annotations

from typing import NamedTuple

import h5py
import numpy as np

from eqscan.atlas.core import FOUND_MEANING, OUTCOME_MEANING
from eqscan.atlas.f16 import COLUMNS
from eqscan.io.hdf5 import (make_dimension, read_group, set_attrs, write_array,
                            write_json_attr, write_mask, write_table)

GROUP = "atlas"
_NONE = 255
_COUNTS = {"n_equilibria": "equilibria at the case", "n_stable": "stable equilibria",
           "n_spin": "spin equilibria (docs/atlas.md)",
           "n_multistart": "equilibria found by the multistart",
           "n_continuation": "equilibria found by continuation only"}
_TRACKS = {"src_case": "case tracked from (C order)", "src_eq": "equilibrium there",
           "dst_case": "neighbour tracked to", "dst_eq": "equilibrium reached there (-1)"}


class Dimension(NamedTuple):
    """One case dimension of the file."""

    name: str
    values: tuple
    units: str
    key: str


def write_atlas(root: h5py.Group, atlas: dict, dims: list[Dimension],
                settings: dict | None = None, column_meta=COLUMNS) -> h5py.Group:
    """Write :func:`eqscan.atlas.core.finish`'s dict under ``root/atlas`` (module docstring)."""
    g = root.create_group(GROUP)
    names = tuple(d.name for d in dims)
    for d in dims:
        make_dimension(g, d.name, np.asarray(d.values, float), d.units, d.key).attrs["key"] = d.key
    K = atlas["x"].shape[-2]
    make_dimension(g, "equilibrium", np.arange(K, dtype=np.int64), "1", "index within the case")
    make_dimension(g, "unknown", np.asarray(atlas["unknown_names"], dtype=object), "1",
                   "name of the unknown")
    per_eq, per_case = names + ("equilibrium",), names
    write_array(g, "x", atlas["x"], units="1", long_name="state X (see unknown)",
                dims=per_eq + ("unknown",))
    write_mask(g, "present", atlas["present"], {0: "empty", 1: "present"}, dims=per_eq)
    found = np.where(atlas["found_by"] < 0, _NONE, atlas["found_by"]).astype(np.uint8)
    write_mask(g, "found_by", found, {**{int(k): v for k, v in FOUND_MEANING.items()},
                                      _NONE: "none"}, long_name="how it was found", dims=per_eq)
    write_array(g, "source_case", atlas["source_case"], units="1",
                long_name="case tracked from (-1: multistart)", dims=per_eq)
    write_array(g, "sheet", atlas["sheet"], units="1",
                long_name="connected set of equilibria over the grid", dims=per_eq)
    meta = {name: (units, long) for name, units, long in column_meta}
    for name, col in atlas["columns"].items():
        if col.dtype.kind == "b":
            write_mask(g, name, col, {0: "false", 1: "true"}, dims=per_eq)
        else:
            units, long = meta.get(name, ("1", name))
            write_array(g, name, col, units=units, long_name=long, dims=per_eq)
    for name, long in _COUNTS.items():
        write_array(g, name, atlas["counts"][name], units="1", long_name=long, dims=per_case)
    write_mask(g, "multistarted", atlas["multistarted"], {0: "false", 1: "true"},
               long_name="a multistart ran at this case", dims=per_case)
    for name, v in atlas.get("completeness", {}).items():
        write_array(g, f"ms_{name}", v, units="1", dims=per_case,
                    long_name=f"multistart completeness report: {name} (NaN: no multistart)")
    _write_tracks(g, atlas["tracks"])
    _write_folds(g, atlas["folds"], atlas["unknown_names"])
    set_attrs(g, {"eqscan_kind": "atlas", "dimensions": list(names),
                  "keys": [d.key for d in dims], "n_cases": int(np.prod(atlas["shape"] or (1,))),
                  "rounds": int(atlas["rounds"]), "left_pending": int(atlas["left_pending"])})
    write_json_attr(g, "settings_json", settings or {})
    return g


def _write_tracks(g: h5py.Group, tracks: dict) -> None:
    t = write_table(g, "tracks", {k: (tracks[k], "1", long) for k, long in _TRACKS.items()})
    ds = write_mask(t, "outcome", tracks["outcome"], {int(k): v for k, v in
                                                       OUTCOME_MEANING.items()},
                    long_name="what became of the equilibrium at the neighbour", dims=("row",))
    t.attrs["columns"] = list(_TRACKS) + [ds.name.rsplit("/", 1)[1]]


def _write_folds(g: h5py.Group, folds: dict, unknown_names) -> None:
    cols = {"src_case": (folds["src_case"], "1", "case on one side"),
            "src_eq": (folds["src_eq"], "1", "equilibrium there"),
            "dst_case": (folds["dst_case"], "1", "case on the other side"),
            "dimension": (folds["dimension"], "1", "index of the changing dimension"),
            "value": (folds["value"], "1", "the changing parameter at the fold (its units)"),
            "s": (folds["s"], "1", "position on the segment, 0 at src_case"),
            "residual": (folds["residual"], "1", "max |f| at the located fold")}
    for k, name in enumerate(unknown_names):
        cols[str(name)] = (folds["x"][:, k], "1", f"{name} at the fold")
    write_table(g, "folds", cols)


def read_atlas(root: h5py.Group | str) -> dict:
    """``/atlas`` as :func:`eqscan.io.hdf5.read_group` gives it (masks stay uint8)."""
    return read_group(root, GROUP)
