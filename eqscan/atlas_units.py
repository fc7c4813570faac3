"""The atlas's chunks as picklable units, computable in another process (a Ray task).

Every stage of :func:`eqscan.atlas.core.atlas_plan` says what its chunks are as data
(``Stage.work``: the cases of a multistart pass, or the :class:`~eqscan.atlas.core.Target`
snapshots of a tracking round), so a chunk needs only the atlas's family to be computed.
``AtlasUnits(...)(i)`` is chunk i: in the driver it calls the stage's own ``compute``;
pickled (:mod:`eqscan.io.executor`) it carries the configuration, the table directory and
hash and the stage's work, and the worker rebuilds the cases, the fitted model and the
family once per process (the cache of :mod:`eqscan._cache`), then
:func:`~eqscan.atlas.core.compute_chunk`. The same compiled programs run on the same
inputs, so the driver saves the same arrays as a single-process run (tested).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from eqscan._cache import cached
from eqscan.atlas.core import Stage, compute_chunk
from eqscan.config.loader import config_to_toml
from eqscan.config.schema import StudyConfig
from eqscan.units import _worker_aero


@dataclasses.dataclass(frozen=True)
class AtlasUnits:
    """The chunks of one atlas stage; ``compute`` is the driver's (not pickled)."""

    config: StudyConfig
    base_tree: dict | None
    origin: str
    tables_dir: str
    table_hash: str
    work: tuple
    compute: Any = dataclasses.field(default=None, compare=False, repr=False)

    @classmethod
    def of(cls, stage: Stage, config: StudyConfig, base_tree: dict | None, origin: str,
           tables_dir: str, table_hash: str) -> "AtlasUnits":
        return cls(config, base_tree, origin, tables_dir, table_hash, stage.work,
                   stage.compute)

    def __reduce__(self):
        return type(self), (self.config, self.base_tree, self.origin, self.tables_dir,
                            self.table_hash, self.work)

    def _family(self):
        from eqscan.atlas.f16 import f16_family
        from eqscan.atlas_study import atlas_cases

        def build():
            aero = _worker_aero(self.config, self.tables_dir, self.table_hash)
            cases = atlas_cases(self.config, self.base_tree, self.origin)
            return f16_family(aero, cases, self.config.atlas)
        return cached("units.atlas", (self.table_hash, config_to_toml(self.config)), build)

    def __call__(self, i: int) -> dict:
        if self.compute is not None:
            return self.compute(i)
        return compute_chunk(self._family(), self.config.atlas, self.work, i)
