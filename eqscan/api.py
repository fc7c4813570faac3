"""The public Python API: the model, the three stages, the study, the result file.

Everything here is re-exported by :mod:`eqscan` (``eqscan.scan_equilibria(...)``); see
docs/api.md. (The stage functions are not called ``scan`` etc.: those are eqscan's
subpackages.)
Each stage returns a frozen result of :mod:`eqscan.results` named, labelled and in the
units of the HDF5 file that ``eqscan run`` writes, and the labels are the CLI's
(:mod:`eqscan.scan.labels`). The stages run in memory; :func:`run_study` checkpoints and
writes the file, as the CLI does.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from eqscan._settings import settings_to_dict
from eqscan.config.loader import config_to_toml
from eqscan.config.loader import load_config as _load_config
from eqscan.config.schema import StudyConfig
from eqscan.continuation.equilibrium import EquilibriumContinuationSettings, continue_seeds
from eqscan.io.branches import read_branches
from eqscan.io.hdf5 import atomic_h5, read_config, write_config
from eqscan.io.provenance import provenance, write_provenance
from eqscan.io.multistart_file import read_multistart
from eqscan.io.scan_file import read_equilibria
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft
from eqscan.model.tables import TableSet
from eqscan.multistart.augment import augment, note_continuation
from eqscan.multistart.run import MultistartSettings, multistart_job
from eqscan.results import Atlas, Branches, Multistart, ScanEquilibria, _open_xarray
from eqscan.scan.driver import ScanSettings
from eqscan.scan.driver import scan as _scan
from eqscan.scan.labels import equilibrium_labels
from eqscan.study import cached_problem, crosscheck_case, load_aero
from eqscan.atlas.settings import AtlasSettings
from eqscan.io.atlas_file import read_atlas


@dataclasses.dataclass(frozen=True)
class Model:
    """What every stage needs: the TP-1538 ``tables``, their fit ``aero``, the
    ``aircraft`` (mass, inertia, c.g., density, T_max), and the ``config`` they came from
    (its stage settings are the defaults of :func:`scan_equilibria`,
    :func:`continue_branches`, :func:`multistart_equilibria`)."""

    tables: TableSet
    aero: AeroModel
    aircraft: Aircraft
    config: StudyConfig


def load_config(path: str | os.PathLike | None = None, overrides=()) -> StudyConfig:
    """The study configuration of the TOML file ``path`` (None: the defaults), with
    ``overrides`` as on the command line (``["aircraft.x_cg=0.3"]``). Bad input raises one
    :class:`~eqscan.ConfigError` naming the file, key, value and what is allowed."""
    return _load_config(path, StudyConfig, list(overrides))


def load_model(config: StudyConfig | str | os.PathLike | None = None, *,
               aerodata: str | os.PathLike | None = None) -> Model:
    """Load and fit the tables and set up the aircraft of ``config`` (a
    :class:`StudyConfig`, a TOML path, or None for the defaults); ``aerodata`` overrides
    the table directory. The fit is cached per process by table hash and fit settings."""
    if not isinstance(config, StudyConfig):
        config = load_config(config)
    if aerodata is not None:
        config = dataclasses.replace(
            config, aero=dataclasses.replace(config.aero, data_dir=str(aerodata)))
    tables, aero = load_aero(config.aero)
    return Model(tables, aero, config.aircraft, config)


def scan_equilibria(model: Model, controls_deg=None, settings: ScanSettings | None = None
         ) -> ScanEquilibria:
    """The zero-gravity α–β scan (Eqs. 10–22) at every control vector ``controls_deg``
    (K, 3) (δa, δe, δr) deg (default: the config's), with ``settings`` (default: the
    config's ``[scan]``)."""
    controls = model.config.controls.vectors() if controls_deg is None else controls_deg
    settings = model.config.scan if settings is None else settings
    r = _scan(model.aero, model.aircraft, controls, settings)
    eq = dict(r.equilibria)
    eq["label"] = equilibrium_labels(eq)
    return ScanEquilibria(r.alpha_deg, r.beta_deg, r.controls, r.fields, eq,
                          settings.grid.step_deg, int(eq["n_candidates"]))


def continue_branches(model: Model, seeds: ScanEquilibria,
                 settings: EquilibriumContinuationSettings | None = None) -> Branches:
    """C_W branches from every zero-gravity equilibrium of ``seeds``, both attitudes
    (``A``, ``A'``, …: the scan's labels, as in the CLI's files), with ``settings``
    (default: the config's ``[continuation]``)."""
    settings = model.config.continuation if settings is None else settings
    eq = seeds.equilibria
    several = seeds.controls_deg.shape[0] > 1
    branches = continue_seeds(cached_problem(model.aero, model.aircraft), eq["y"], seeds.controls_deg[eq["control_index"]],
                              settings, labels=eq["label"],
                              cases=eq["control_index"] if several else None)
    return Branches(tuple(branches), settings)


def multistart_equilibria(model: Model, controls_deg=None, settings: MultistartSettings | None = None,
               branches: Branches | None = None) -> Multistart:
    """The 6-D multistart of the complete model at one control vector (default: the
    config's first) and T = thrust_fraction · T_max, with ``settings`` (default: the
    config's ``[multistart]``, deflation included when enabled); cross-checked against
    ``branches`` when given; ``result["completeness"]`` is the completeness report."""
    settings = model.config.multistart if settings is None else settings
    u = model.config.controls.vectors()[0] if controls_deg is None else controls_deg
    u = np.asarray(u, dtype=float).reshape(3)
    job = multistart_job(model.aero, model.aircraft, u, settings)
    result = augment(job, job.run())          # deflation when enabled, completeness
    config = dataclasses.replace(model.config, multistart=settings)
    check = crosscheck_case(result, None if branches is None else list(branches), 0, False,
                            model.aero, config, u)
    return Multistart(note_continuation(result, check, job.system, settings.cluster_tol), check)


def atlas_equilibria(model: Model, settings: AtlasSettings | None = None, *,
                     quiet: bool = True) -> Atlas:
    """Every equilibrium over the case grid of ``settings`` (default: the config's
    ``[atlas]``; docs/atlas.md), in memory: the ``/atlas`` group of ``eqscan atlas``."""
    from eqscan.atlas_study import compute_atlas, dimensions
    config = model.config if settings is None else dataclasses.replace(model.config,
                                                                       atlas=settings)
    config = dataclasses.replace(config, aircraft=model.aircraft)
    result = compute_atlas(config, None, "model.config", quiet=quiet)
    return Atlas(result, tuple(dimensions(config)), settings_to_dict(config.atlas))


def save_results(path: str | os.PathLike, model: Model, *results, overwrite: bool = False
                 ) -> Path:
    """Write ``results`` (of the stage functions) with provenance and ``model.config`` to
    one HDF5 file, atomically, in the layout of ``eqscan run`` (so ``eqscan plot`` and
    ``eqscan info`` read it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_h5(path, overwrite=overwrite) as f:
        write_provenance(f, provenance(model.tables.sha256))
        write_config(f, config_to_toml(model.config), settings_to_dict(model.config))
        f.attrs["stages"] = ",".join(_STAGE_OF[type(r)] for r in results)
        for r in results:
            r.write(f)
    return path


_STAGE_OF = {ScanEquilibria: "scan", Branches: "continuation", Multistart: "multistart",
             Atlas: "atlas"}


@dataclasses.dataclass(frozen=True)
class ResultFile:
    """An eqscan HDF5 file, read back: its groups, provenance and configuration, each
    stage's tables, and any group as an xarray Dataset."""

    path: Path

    def groups(self) -> list[str]:
        """Every group path in the file (``scan``, ``continuation/branches/A``, …)."""
        names: list[str] = []
        with h5py.File(self.path, "r") as f:
            f.visit(lambda n: names.append(n) if isinstance(f[n], h5py.Group) else None)
        return names

    @property
    def attrs(self) -> dict[str, Any]:
        """Root attributes: provenance, ``stages``, ``config_toml``, …."""
        with h5py.File(self.path, "r") as f:
            return {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}

    def config(self) -> dict:
        return read_config(self.path)

    def equilibria(self) -> dict[str, np.ndarray]:
        return read_equilibria(self.path)

    def branches(self) -> dict[str, dict]:
        return read_branches(self.path)

    def multistart(self, group: str = "/") -> dict:
        with h5py.File(self.path, "r") as f:
            return read_multistart(f[group])

    def atlas(self) -> dict:
        """``/atlas`` as :func:`eqscan.io.atlas_file.read_atlas` gives it."""
        with h5py.File(self.path, "r") as f:
            return read_atlas(f)

    def to_xarray(self, group: str):
        return _open_xarray(self.path, group)


def read_result(path: str | os.PathLike) -> ResultFile:
    """Open a result file of ``eqscan run`` / :func:`run_study` (it must exist)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such result file")
    return ResultFile(path)
