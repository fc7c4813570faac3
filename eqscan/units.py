"""The checkpoint units of a study as picklable callables, computable in another process.

``ScanUnits(...)(i)`` is α-block ``i`` of one case's scan (its candidates and fields,
flattened to one dict), ``MultistartUnits(...)(i)`` chunk ``i`` of one multistart job (its
cases in one lane pool). In the driver they wrap the job :mod:`eqscan.study` built; pickled (for a Ray
task, :mod:`eqscan.io.executor`) they carry only the case's configuration, the table
directory and the table hash, and the worker rebuilds the job once per process (the
process-wide cache of :mod:`eqscan._cache`). A worker whose tables hash differently from
the driver's refuses the unit, so no mixed result can be saved.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from eqscan._cache import cached
from eqscan._devices import local_devices
from eqscan._settings import ConfigError
from eqscan.config.loader import config_to_toml
from eqscan.config.schema import StudyConfig
from eqscan.multistart_stage import group_job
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

    def __reduce__(self):
        return type(self), (self.config, self.tables_dir, self.table_hash)

    @property
    def width(self) -> int:
        """Blocks :meth:`group` computes at once (the driver job's devices; a worker: 1)."""
        return self._job().width

    def _job(self) -> ScanJob:
        if self.job is not None:
            return self.job
        return cached("units.scan", (self.table_hash, config_to_toml(self.config)),
                      lambda: ScanJob(_worker_aero(self.config, self.tables_dir, self.table_hash),
                                      self.config.aircraft, self.config.controls.vectors(),
                                      self.config.scan))

    def __call__(self, i: int) -> dict:
        return flatten_block(self._job().compute_block(i))

    def group(self, ids: list[int]) -> list[dict]:
        """Blocks ``ids`` (at most :attr:`width`) in one call, one per device."""
        return [flatten_block(b) for b in self._job().compute_blocks(ids)]


@dataclasses.dataclass(frozen=True)
class MultistartUnits:
    """The chunks of one multistart job: the cases ``members`` (``(config, k)``: control
    vector k of a sweep point, :func:`eqscan.multistart_stage.group_job`) in one lane pool;
    ``job`` is the driver's (not pickled). A worker solves each chunk on its local devices."""

    members: tuple
    tables_dir: str
    table_hash: str
    job: Any = dataclasses.field(default=None, compare=False, repr=False)

    def __reduce__(self):
        return type(self), (self.members, self.tables_dir, self.table_hash)

    def _job(self):
        if self.job is not None:
            return self.job
        first = self.members[0][0]
        key = (self.table_hash, tuple((config_to_toml(c), k) for c, k in self.members))
        return cached("units.multistart", key, lambda: group_job(
            list(self.members), _worker_aero(first, self.tables_dir, self.table_hash),
            local_devices(first.execution.devices)))

    def __call__(self, i: int) -> dict:
        return self._job().compute_block(i)
