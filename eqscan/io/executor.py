"""Where the checkpoint units of a run are computed: this process, its devices, or Ray.

:func:`eqscan.io.checkpoint.run_chunks` hands the units still to do to an executor's
``map(compute, todo, stage, fingerprint)``, which yields ``(i, arrays)`` as units finish
(in any order); the driver saves each at once, so an interrupted run resumes.

* :class:`LocalExecutor`: this process. A ``compute`` whose job spans several local
  devices (the scan's α-blocks, ``compute.width`` > 1) computes ``width`` units in each
  call, one per device, each by the one-device programs (:mod:`eqscan._devices`), so it
  gives the same bits; a multistart chunk is split over the devices inside its unit.
* :class:`RayExecutor`: each unit one Ray task (declared ``num_cpus``/``num_gpus``,
  retried ``max_retries`` times when its worker dies; its lane pools use ``num_cpus``
  host threads, :mod:`eqscan.solve.batched`). ``compute`` is pickled once into
  the object store and rebuilds its job on the worker (:mod:`eqscan.units`, cached per
  worker process). The worker returns the unit's arrays with their SHA-256
  (:func:`~eqscan.io.checkpoint.chunk_checksum`); the driver recomputes it before saving
  and resubmits a unit whose bytes changed on the way. At most ``max_in_flight`` tasks are
  pending (default: twice the cluster's CPUs over ``num_cpus``), so the driver holds a
  bounded number of results.

:class:`Share` is the static ``--shard I/N`` split of a run's units, and
:class:`Execution` bundles executor and share for :mod:`eqscan.study`.
"""

from __future__ import annotations

import dataclasses
import os
import re
import sys
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from eqscan._settings import ConfigError
from eqscan.io.checkpoint import CheckpointError, _to_numpy, chunk_checksum
from eqscan.solve.batched import THREADS_ENV

RAY_MIN_VERSION = "2.61"           # the Ray this executor is tested with (pyproject: ray extra)
_SHARE_RE = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


class LocalExecutor:
    """Units in this process, one after another, or ``compute.width`` at a time when
    ``compute`` can compute a group of units in one call (``compute.group(ids)``)."""

    def map(self, compute: Callable, todo: Sequence[int], stage: str = "",
            fingerprint: str = "") -> Iterator[tuple[int, Any]]:
        width = getattr(compute, "width", 1)
        todo = list(todo)
        for k in range(0, len(todo), width):
            ids = todo[k:k + width]
            yield from zip(ids, compute.group(ids) if width > 1 else [compute(ids[0])])


def _ray_unit(compute, i: int, stage: str, fingerprint: str, threads: int):
    """On a Ray worker: unit ``i`` as numpy arrays, and their checksum for the driver.
    The worker's lane pools use ``threads`` host threads (its declared CPUs), unless its
    environment sets ``$EQSCAN_SOLVE_THREADS`` itself."""
    os.environ.setdefault(THREADS_ENV, str(threads))
    data = _to_numpy(compute(i))
    return data, chunk_checksum(stage, i, fingerprint, data)


def import_ray():
    """The ``ray`` module, or a :class:`ConfigError` that says how to install it."""
    try:
        import ray
    except ImportError:
        raise ConfigError("--executor ray needs Ray: pip install \"eqscan[ray]\" "
                          f"(ray >= {RAY_MIN_VERSION})") from None
    return ray


class RayExecutor:
    """Units as Ray tasks (module docstring). ``address``: an existing cluster
    (``ray start --head``; "auto" finds the local one); None starts a private one."""

    def __init__(self, address: str | None = None, num_cpus: float = 1.0, num_gpus: float = 0.0,
                 max_retries: int = 3, max_in_flight: int | None = None):
        if num_cpus < 0 or num_gpus < 0 or max_retries < 0:
            raise ValueError(f"RayExecutor: num_cpus = {num_cpus}, num_gpus = {num_gpus}, "
                             f"max_retries = {max_retries}: expected values >= 0")
        self.address, self.num_cpus, self.num_gpus = address, num_cpus, num_gpus
        self.max_retries, self.max_in_flight = max_retries, max_in_flight
        self._started = False

    def connect(self):
        if self.address is None and "ray" not in sys.modules:
            # a private one-node cluster: every Ray server on 127.0.0.1 (read at import)
            os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        ray = import_ray()
        if not ray.is_initialized():
            ray.init(address=self.address, include_dashboard=False, log_to_driver=False,
                     configure_logging=False)
            self._started = True
        return ray

    def shutdown(self) -> None:
        """Disconnect (and stop the cluster this executor started)."""
        if self._started:
            import_ray().shutdown()
            self._started = False

    def _limit(self, ray) -> int:
        if self.max_in_flight:
            return self.max_in_flight
        cpus = ray.cluster_resources().get("CPU", 1.0)
        return max(1, int(2 * cpus / max(self.num_cpus, 1e-3)))

    def map(self, compute: Callable, todo: Sequence[int], stage: str = "",
            fingerprint: str = "") -> Iterator[tuple[int, Any]]:
        ray = self.connect()
        task = ray.remote(_ray_unit).options(
            num_cpus=self.num_cpus, num_gpus=self.num_gpus, max_retries=self.max_retries,
            name=f"eqscan-{stage}")
        ref, queue, pending, resent = ray.put(compute), list(todo), {}, set()
        threads = max(1, int(self.num_cpus))
        limit = self._limit(ray)
        while queue or pending:
            while queue and len(pending) < limit:
                i = queue.pop(0)
                pending[task.remote(ref, i, stage, fingerprint, threads)] = i
            ready, _ = ray.wait(list(pending), num_returns=1)
            i = pending.pop(ready[0])
            data, sha = self._get(ray, ready[0], stage, i)
            if chunk_checksum(stage, i, fingerprint, data) != sha:
                if i in resent:
                    raise CheckpointError(f"stage {stage!r} unit {i}: its arrays arrived "
                                          f"changed twice (checksum mismatch)")
                resent.add(i)
                queue.append(i)
                continue
            yield i, data


    def _get(self, ray, ref, stage: str, i: int):
        """The unit's result; an error raised by the unit itself passes as it is, a worker
        lost more often than ``max_retries`` becomes one :class:`CheckpointError`."""
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError:
            raise
        except ray.exceptions.RayError as exc:
            raise CheckpointError(f"stage {stage!r} unit {i}: {type(exc).__name__} (tried "
                                  f"{self.max_retries + 1} times); the finished units are "
                                  f"kept, rerun with --resume") from None


@dataclasses.dataclass(frozen=True)
class Share:
    """Share ``index`` of ``count`` (0-based, ``--shard I/N``): of all units of a run,
    numbered in the order the stages enumerate them, those with number ≡ index (mod count)."""

    index: int
    count: int

    def __post_init__(self):
        if not 0 <= self.index < self.count:
            raise ValueError(f"--shard {self.index}/{self.count}: expected I/N with "
                             f"0 <= I < N")

    @classmethod
    def parse(cls, text: str) -> "Share":
        m = _SHARE_RE.match(text)
        if m is None:
            raise ValueError(f"--shard {text!r}: expected I/N, e.g. 0/4")
        return cls(int(m.group(1)), int(m.group(2)))

    @property
    def name(self) -> str:
        return f"{self.index}/{self.count}"

    def owns(self, offset: int, n_units: int) -> list[int]:
        """Indices of a stage's ``n_units`` units (run-wide numbers from ``offset``) in this share."""
        return [i for i in range(n_units) if (offset + i) % self.count == self.index]


@dataclasses.dataclass
class Execution:
    """How a run's units are computed (:mod:`eqscan.study`): the executor, and, for a
    ``--shard`` run, its share. ``take(stage, n)`` returns the units of the next stage this
    run computes (all of them without a share) and records them in ``units``."""

    executor: Any = dataclasses.field(default_factory=LocalExecutor)
    share: Share | None = None
    units: dict[str, dict] = dataclasses.field(default_factory=dict)
    _offset: int = 0

    def take(self, stage: str, n_units: int) -> list[int] | None:
        mine = None if self.share is None else self.share.owns(self._offset, n_units)
        self._offset += n_units
        self.units[stage] = {"n_chunks": n_units, "mine": mine}
        return mine

