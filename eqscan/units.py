"""The checkpoint units of a study as picklable callables, computable in another process.

``ScanUnits(...)(i)`` is α-block ``i`` of one case's scan (its candidates and fields,
flattened to one dict), ``MultistartUnits(...)(i)`` chunk ``i`` of one control vector's
multistart. In the driver they wrap the job :mod:`eqscan.study` built; pickled (for a Ray
task, :mod:`eqscan.io.executor`) they carry only the case's configuration, the table
directory and the table hash, and the worker rebuilds the job once per process (the
process-wide cache of :mod:`eqscan._cache`). A worker whose tables hash differently from
the driver's refuses the unit, so no mixed result can be saved.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

from eqscan._cache import cached
from eqscan._devices import local_devices
from eqscan._settings import ConfigError
from eqscan.config.loader import config_to_toml
from eqscan.config.schema import StudyConfig
from eqscan.multistart.run import multistart_job
from eqscan.scan.driver import ScanJob


def flatten_block(out: dict) -> dict:
    """A scan block's ``{"candidates", "fields"}`` as one flat dict (``cand_*``, ``field_*``)."""
    return {**{f"cand_{k}": v for k, v in out["candidates"].items()},
            **{f"field_{k}": v for k, v in out["fields"].items()}}


def _worker_aero(config: StudyConfig, tables_dir: str, table_hash: str):
    """The fitted model of ``config`` from the tables at ``tables_dir`` (checked by hash)."""
    from eqscan.cli import enable_compilation_cache
    from eqscan.study import load_aero
    enable_compilation_cache()
    tables, aero = load_aero(dataclasses.replace(config.aero, data_dir=tables_dir))
    if tables.sha256 != table_hash:
        raise ConfigError(f"{tables_dir}: the tables on this worker hash to "
                          f"{tables.sha256[:12]}, the driver's to {table_hash[:12]}; give "
                          f"every host the same tables (aero.data_dir or $EQSCAN_AERODATA)")
    return aero


@dataclasses.dataclass(frozen=True)
class ScanUnits:
    """The α-blocks of one case's scan; ``job`` is the driver's (not pickled)."""

    config: StudyConfig
    tables_dir: str
    table_hash: str
    job: Any = dataclasses.field(default=None, compare=False, repr=False)
    thread_safe: ClassVar[bool] = True         # blocks share no state: one thread per device

    def __reduce__(self):
        return type(self), (self.config, self.tables_dir, self.table_hash)

    def _job(self) -> ScanJob:
        if self.job is not None:
            return self.job
        return cached("units.scan", (self.table_hash, config_to_toml(self.config)),
                      lambda: ScanJob(_worker_aero(self.config, self.tables_dir, self.table_hash),
                                      self.config.aircraft, self.config.controls.vectors(),
                                      self.config.scan))

    def __call__(self, i: int) -> dict:
        return flatten_block(self._job().compute_block(i))


@dataclasses.dataclass(frozen=True)
class MultistartUnits:
    """The chunks of the multistart at control vector ``k`` of one case; ``job`` is the
    driver's (not pickled). A worker solves each chunk on its local devices."""

    config: StudyConfig
    k: int
    tables_dir: str
    table_hash: str
    job: Any = dataclasses.field(default=None, compare=False, repr=False)
    thread_safe: ClassVar[bool] = False        # the job reads its starts in one pass

    def __reduce__(self):
        return type(self), (self.config, self.k, self.tables_dir, self.table_hash)

    def _job(self):
        if self.job is not None:
            return self.job
        return cached("units.multistart", (self.table_hash, config_to_toml(self.config), self.k),
                      lambda: multistart_job(
                          _worker_aero(self.config, self.tables_dir, self.table_hash),
                          self.config.aircraft, self.config.controls.vectors()[self.k],
                          self.config.multistart,
                          devices=local_devices(self.config.execution.devices)))

    def __call__(self, i: int) -> dict:
        return self._job().compute_block(i)
