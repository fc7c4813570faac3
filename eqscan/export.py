"""A result file's tables as plain data: ``eqscan info --json`` and ``eqscan export --csv``.

Four tables are read from the HDF5 file (h5py only, no model):

- ``equilibria``: ``/scan/equilibria``, one row per zero-gravity equilibrium;
- ``branches``: every point of every ``/continuation/branches/<label>``, with ``branch``;
- ``special_points``: every branch's ``special_points`` table, with ``branch``;
- ``clusters``: every multistart's cluster table, with ``group`` (``/`` or ``/cases/caseNNNN``).

A table is ``{column: (values, units)}`` of 1-D columns; 2-D columns (eigenvalues) are
left out of the CSV files (they stay in the HDF5 file). CSV headers are ``name [units]``
and floats are written with ``repr``, so :func:`read_csv` gives back the same numbers.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from eqscan.io.hdf5 import check_schema

Table = dict[str, tuple[np.ndarray, str]]
TABLES = ("equilibria", "branches", "special_points", "clusters")
_INDEX_DIMS = ("row", "point", "equilibrium", "mode")


def _columns(group: h5py.Group) -> Table:
    """The 1-D datasets of ``group`` that are not its index dimension, with their units, in
    the table's ``columns`` order when it has one, else with ``label`` first."""
    order = [c.decode() if isinstance(c, bytes) else c for c in group.attrs.get("columns", [])]
    names = order + sorted(set(group) - set(order), key=lambda n: (n != "label", n))
    out: Table = {}
    for name in names:
        ds = group[name]
        if not isinstance(ds, h5py.Dataset) or ds.ndim != 1 or name in _INDEX_DIMS:
            continue
        values = ds.asstr()[()] if h5py.check_string_dtype(ds.dtype) else ds[()]
        units = ds.attrs.get("units", "1")
        out[name] = (np.asarray(values), units.decode() if isinstance(units, bytes) else units)
    return out


def _stack(parts: list[tuple[str, str, Table]]) -> Table:
    """Rows of several tables one after the other, with a leading ``key`` column."""
    if not parts:
        return {}
    key = parts[0][0]
    names = [n for n in parts[0][2] if all(n in t for _, _, t in parts)]
    out: Table = {key: (np.concatenate([np.full(len(next(iter(t.values()))[0]), v, dtype=object)
                                        for _, v, t in parts]).astype(str), "1")}
    for n in names:
        out[n] = (np.concatenate([t[n][0] for _, _, t in parts]), parts[0][2][n][1])
    return out


def tables(h5_path: str | os.PathLike) -> dict[str, Table]:
    """The four tables of the module docstring (absent stages give no table)."""
    from eqscan.plot.all import multistart_groups
    out: dict[str, Table] = {}
    with h5py.File(h5_path, "r") as f:
        check_schema(f)
        if "scan/equilibria" in f:
            out["equilibria"] = _columns(f["scan/equilibria"])
        if "continuation/branches" in f:
            br = f["continuation/branches"]
            out["branches"] = _stack([("branch", k, _columns(br[k])) for k in br])
            out["special_points"] = _stack([("branch", k, _columns(br[k]["special_points"]))
                                            for k in br if "special_points" in br[k]])
        parts = [("group", p, _columns(f[p]["multistart/clusters"]))
                 for p in multistart_groups(f)]
        if parts:
            out["clusters"] = _stack(parts)
    return {k: v for k, v in out.items() if v}


def _plain(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def info_dict(h5_path: str | os.PathLike) -> dict:
    """Everything ``eqscan info`` prints, as JSON-ready data: the root attributes
    (provenance, Conventions, schema version; the config as ``config``) and the tables."""
    with h5py.File(h5_path, "r") as f:
        check_schema(f)
        attrs = {k: _plain(v) for k, v in f.attrs.items() if k not in ("config_toml",)}
    if "config_json" in attrs:
        attrs["config"] = json.loads(attrs.pop("config_json"))
    data = {name: {col: {"units": units, "values": _plain(values)}
                   for col, (values, units) in table.items()}
            for name, table in tables(h5_path).items()}
    return {"file": str(h5_path), "attributes": attrs, "tables": data}


def write_csv(path: str | os.PathLike, table: Table) -> Path:
    """One table as CSV: header ``name [units]``, floats as ``repr`` (exact round trip)."""
    path = Path(path)
    names = list(table)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([f"{n} [{table[n][1]}]" for n in names])
        for row in zip(*(table[n][0].tolist() for n in names)):
            w.writerow([repr(v) if isinstance(v, float) else v for v in row])
    return path


def read_csv(path: str | os.PathLike) -> Table:
    """Inverse of :func:`write_csv`: numbers come back as int or float arrays, text as str."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    out: Table = {}
    for j, head in enumerate(header):
        name, units = head.rsplit(" [", 1)
        out[name] = (_parse_column([r[j] for r in body]), units[:-1])
    return out


def _parse_column(cells: list[str]) -> np.ndarray:
    for kind in (int, float):
        try:
            return np.array([kind(c) for c in cells], dtype=kind)
        except ValueError:
            continue
    return np.array(cells, dtype=str)


def export_csv(h5_path: str | os.PathLike, out_dir: str | os.PathLike) -> list[Path]:
    """Write ``<out_dir>/<table>.csv`` for each table the file has; return the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return [write_csv(out_dir / f"{name}.csv", table) for name, table in tables(h5_path).items()]
