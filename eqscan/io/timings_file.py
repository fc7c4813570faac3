"""The ``/timings`` group of a result file: the wall time of every phase of the run.

One row per phase (``row`` dimension) with the columns of :data:`eqscan.timings.COLUMNS`
(``phase`` name, ``wall_s``, ``start_s``, ``trace_s``, ``lower_s``, ``compile_s`` in s;
``cache_hits``, ``cache_misses``) and the attribute ``total_wall_s`` (the end of the
phase that ended last: phases that overlap or nest count once), an
:func:`~eqscan.io.hdf5.write_table` table, so
``xarray.open_dataset(path, group="timings", engine="h5netcdf")`` opens it. The study
writes the phases up to the file itself; ``eqscan run`` draws the figures from the written
file and then stores the complete table again with :func:`replace_timings` (an atomic
rewrite: the file is never seen half-updated).
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path

import h5py
import numpy as np

from eqscan.io.hdf5 import atomic_write_bytes, read_group, write_table

GROUP = "timings"


def write_timings(root: h5py.Group, columns: Mapping[str, Sequence],
                  described: Sequence[tuple[str, str, str]]) -> h5py.Group:
    """``/timings`` from ``columns`` (``{"phase": names, column: values}``); ``described``
    gives (column, units, long name) for each numeric column."""
    if GROUP in root:
        del root[GROUP]
    table = {"phase": (np.asarray(columns["phase"], dtype=str), "1", "phase of the run")}
    for name, units, long_name in described:
        table[name] = (np.asarray(columns[name]), units, long_name)
    ends = np.add(columns["start_s"], columns["wall_s"], dtype=float)
    return write_table(root, GROUP, table,
                       attrs={"total_wall_s": float(ends.max(initial=0.0))})


def read_timings(path_or_group) -> dict[str, np.ndarray]:
    """The ``/timings`` columns (phase names decoded)."""
    arrays = read_group(path_or_group, GROUP)["arrays"]
    out = {k: np.asarray(v) for k, v in arrays.items() if k != "row"}
    out["phase"] = np.array([str(s) for s in out["phase"]])
    return out


def replace_timings(path: str | Path, columns: Mapping[str, Sequence],
                    described: Sequence[tuple[str, str, str]]) -> None:
    """Replace ``/timings`` of the finished file ``path``, atomically: the file is read into
    memory, updated there and written back through a temporary file and a rename."""
    path = Path(path)
    image = io.BytesIO(path.read_bytes())
    with h5py.File(image, "r+") as f:
        write_timings(f, columns, described)
    atomic_write_bytes(path, image.getbuffer(), overwrite=True)
