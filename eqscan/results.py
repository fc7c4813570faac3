"""Typed results of the three stages, frozen, named and labelled as in the HDF5 file.

One type per stage, as :func:`eqscan.scan_equilibria`, :func:`eqscan.continue_branches`
and :func:`eqscan.multistart_equilibria` return them:

=====================  ==================================  ===============================
type                   HDF5 group                          writer
=====================  ==================================  ===============================
:class:`ScanEquilibria`  ``/scan`` (``/scan/equilibria``)    :mod:`eqscan.io.scan_file`
:class:`Branches`        ``/continuation/branches/<label>``  :mod:`eqscan.io.branches`
:class:`Multistart`      ``/multistart`` (``…/clusters``)    :mod:`eqscan.io.multistart_file`
:class:`Atlas`           ``/atlas``                          :mod:`eqscan.io.atlas_file`
=====================  ==================================  ===============================

Each has ``write(root)`` (the very writer the CLI uses, so a file written from the API and
one written by ``eqscan run`` hold the same groups) and ``to_xarray(group)``, which writes
the result into an in-memory HDF5 file and opens ``group`` with xarray's h5netcdf engine:
the same Dataset as ``xarray.open_dataset(file, group=…, engine="h5netcdf")`` on the file,
with the file's names, labels, units (``attrs["units"]``) and long names. xarray and
h5netcdf are optional (``pip install eqscan[test]``).
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Mapping
from typing import Any

import h5py
import numpy as np

from eqscan.io.atlas_file import Dimension, read_atlas, write_atlas
from eqscan.io.branches import read_branches, write_branches
from eqscan.io.multistart_file import read_multistart, write_multistart
from eqscan.io.scan_file import read_equilibria, write_scan


def _open_xarray(source: Any, group: str):
    """``xarray.open_dataset(source, group=group, engine="h5netcdf")``, loaded into memory."""
    try:
        import xarray as xr
    except ImportError as err:                       # optional dependency
        raise ImportError("to_xarray needs xarray and h5netcdf: pip install 'eqscan[test]'"
                          ) from err
    with xr.open_dataset(source, group=group, engine="h5netcdf") as ds:
        return ds.load()


class _Result:
    """Shared by the result types: ``write(root)`` is defined by each."""

    def write(self, root: h5py.Group) -> None:        # pragma: no cover - abstract
        raise NotImplementedError

    def _in_memory(self) -> io.BytesIO:
        buf = io.BytesIO()
        with h5py.File(buf, "w") as f:
            self.write(f)
        buf.seek(0)
        return buf

    def to_xarray(self, group: str | None = None):
        """The group ``group`` (default: this stage's) as an ``xarray.Dataset``."""
        return _open_xarray(self._in_memory(), group or self.default_group)


@dataclasses.dataclass(frozen=True)
class ScanEquilibria(_Result):
    """The zero-gravity α–β scan: grid fields and the verified equilibria.

    ``controls_deg`` (K, 3) rows (δa, δe, δr); ``fields`` σ_q, σ_r, p̂, q̂, r̂, Δ, flags on
    (K, 2 roots, Na, Nb) (empty without ``store_fields``); ``equilibria`` the refinement's
    columns (``y`` (N, 7) in rad / 1 / deg, ``control_index``, ``root``, ``C_T``,
    ``eigenvalues``, …) with ``label`` (A, B, … per control vector by α, see
    :mod:`eqscan.scan.labels`). :meth:`table` gives them as the file's
    ``/scan/equilibria`` (α, β in deg).
    """

    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    controls_deg: np.ndarray
    fields: Mapping[str, np.ndarray]
    equilibria: Mapping[str, np.ndarray]
    step_deg: float
    n_candidates: int
    sweep: Mapping[str, np.ndarray] = dataclasses.field(default_factory=dict)
    sweep_axes: Mapping[str, tuple] = dataclasses.field(default_factory=dict)
    sweep_units: Mapping[str, str] = dataclasses.field(default_factory=dict)
    default_group = "scan"

    @property
    def labels(self) -> list[str]:
        return [str(s) for s in self.equilibria["label"]]

    def write(self, root: h5py.Group) -> h5py.Group:
        return write_scan(root, self.alpha_deg, self.beta_deg, self.controls_deg,
                          dict(self.sweep), dict(self.fields), dict(self.equilibria),
                          {"step_deg": self.step_deg, "n_candidates": int(self.n_candidates)},
                          sweep_axes=dict(self.sweep_axes), sweep_units=dict(self.sweep_units))

    def table(self) -> dict[str, np.ndarray]:
        """The equilibria as the file's ``/scan/equilibria`` columns (names and units)."""
        with h5py.File(self._in_memory(), "r") as f:
            return read_equilibria(f)


@dataclasses.dataclass(frozen=True)
class Branches(_Result):
    """The C_W continuation: one :class:`~eqscan.continuation.equilibrium.EquilibriumBranch`
    per seed and attitude, in the order and with the labels of the file (``A``, ``A'``, …)."""

    branches: tuple
    settings: Any
    default_group = "continuation/branches"

    @property
    def labels(self) -> list[str]:
        return [b.label for b in self.branches]

    def __getitem__(self, label: str):
        for b in self.branches:
            if b.label == label:
                return b
        raise KeyError(f"no branch {label!r}; labels: {self.labels}")

    def __iter__(self):
        return iter(self.branches)

    def __len__(self) -> int:
        return len(self.branches)

    def write(self, root: h5py.Group) -> h5py.Group:
        return write_branches(root, list(self.branches), self.settings)

    def to_xarray(self, group: str | None = None):
        """Branch ``group`` (a label such as ``"A'"``, or a path under the root such as
        ``"continuation/branches/A/special_points"``) as an ``xarray.Dataset``."""
        if group is None:
            raise ValueError(f"Branches.to_xarray: name a branch, one of {self.labels}")
        path = group if "/" in group else f"{self.default_group}/{group}"
        return _open_xarray(self._in_memory(), path)

    def columns(self) -> dict[str, dict]:
        """``{label: {"columns", "special_points", "attrs", …}}`` as read back from the file."""
        with h5py.File(self._in_memory(), "r") as f:
            return read_branches(f)


@dataclasses.dataclass(frozen=True)
class Multistart(_Result):
    """The 6-D multistart at one control vector: per-start results, the unique equilibria
    (``clusters``, ordered by basin size) and, when branches were given, the cross-check."""

    result: Mapping[str, Any]
    crosscheck: Mapping[str, Any] | None = None
    default_group = "multistart"

    @property
    def clusters(self) -> Mapping[str, np.ndarray]:
        return self.result["clusters"]

    @property
    def per_start(self) -> Mapping[str, np.ndarray]:
        return self.result["per_start"]

    @property
    def thrust_N(self) -> float:
        return float(self.result["thrust_N"])

    @property
    def n_equilibria(self) -> int:
        return len(self.clusters["count"])

    def write(self, root: h5py.Group) -> h5py.Group:
        return write_multistart(root, dict(self.result),
                                None if self.crosscheck is None else dict(self.crosscheck))

    def read_back(self) -> dict:
        """:func:`eqscan.io.multistart_file.read_multistart` of the written group."""
        with h5py.File(self._in_memory(), "r") as f:
            return read_multistart(f)


@dataclasses.dataclass(frozen=True)
class Atlas(_Result):
    """The equilibrium atlas over a grid of cases (:mod:`eqscan.atlas`): ``result`` as
    :func:`eqscan.atlas.core.finish` gives it (per case the padded equilibria with
    ``present``, ``found_by``, ``sheet``, the columns, the counts; the tracks and folds),
    ``dimensions`` the named case dimensions with their values, units and keys."""

    result: Mapping[str, Any]
    dimensions: tuple[Dimension, ...]
    settings: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    default_group = "atlas"

    @property
    def counts(self) -> Mapping[str, np.ndarray]:
        """``n_equilibria``, ``n_stable``, ``n_spin``, ``n_multistart``, ``n_continuation``
        on the case grid."""
        return self.result["counts"]

    @property
    def folds(self) -> Mapping[str, np.ndarray]:
        return self.result["folds"]

    def equilibria(self, *index: int) -> Mapping[str, np.ndarray]:
        """The equilibria of the case at grid ``index``: ``x`` and every column."""
        present = self.result["present"][index]
        out = {"x": self.result["x"][index][present]}
        out.update({k: v[index][present] for k, v in self.result["columns"].items()})
        return out

    def write(self, root: h5py.Group) -> h5py.Group:
        return write_atlas(root, dict(self.result), list(self.dimensions), dict(self.settings))

    def read_back(self) -> dict:
        """:func:`eqscan.io.atlas_file.read_atlas` of the written group."""
        with h5py.File(self._in_memory(), "r") as f:
            return read_atlas(f)
