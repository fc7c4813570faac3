"""Wall time of every phase of a study, with the JAX compilation inside each phase.

A :class:`Timings` records named phases in order (``with timings.phase("scan"): ...``).
While a phase runs, JAX's monitoring events are attributed to it: the time spent tracing
Python into jaxprs, lowering them to StableHLO, and compiling with XLA (or loading the
executable from the persistent compilation cache), and the number of persistent-cache
hits and misses. So ``compile_s`` of a phase is the compilation the user waited for in it,
and ``wall_s - trace_s - lower_s - compile_s`` its computation and host work.

``eqscan run --timings`` prints :meth:`Timings.table`; every study stores the table in its
result file as ``/timings`` (:func:`eqscan.io.timings_file.write_timings`, one row per
phase), readable with ``xarray.open_dataset(path, group="timings", engine="h5netcdf")``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import time
from collections.abc import Iterator

# JAX's monitoring event names (jax._src.dispatch, jax._src.compiler, jax 0.10)
_DURATION_FIELD = {"/jax/core/compile/jaxpr_trace_duration": "trace_s",
                   "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower_s",
                   "/jax/core/compile/backend_compile_duration": "compile_s"}
_COUNT_FIELD = {"/jax/compilation_cache/cache_hits": "cache_hits",
                "/jax/compilation_cache/cache_misses": "cache_misses"}


@dataclasses.dataclass
class Phase:
    """One phase: wall time and the JAX compilation work inside it (seconds, counts)."""

    name: str
    wall_s: float = 0.0
    trace_s: float = 0.0
    lower_s: float = 0.0
    compile_s: float = 0.0
    cache_hits: int = 0
    cache_misses: int = 0
    started: float | None = dataclasses.field(default=None, repr=False)  # perf_counter, open

    def elapsed_s(self) -> float:
        """The wall time so far: final once the phase has ended."""
        extra = 0.0 if self.started is None else time.perf_counter() - self.started
        return self.wall_s + extra


COLUMNS = (("wall_s", "s", "wall-clock time of the phase"),
           ("trace_s", "s", "JAX tracing (Python to jaxpr) inside the phase"),
           ("lower_s", "s", "lowering jaxprs to StableHLO inside the phase"),
           ("compile_s", "s", "XLA compilation or persistent-cache loads inside the phase"),
           ("cache_hits", "1", "persistent compilation cache hits"),
           ("cache_misses", "1", "persistent compilation cache misses (compiled and stored)"))


class Timings:
    """Ordered phases of one run; :meth:`phase` times one and attributes JAX events to it.

    Phases may nest (``figures`` inside nothing, ``scan`` inside ``stages``…): JAX events go
    to the innermost open phase only, so the compile columns never count twice.
    """

    def __init__(self) -> None:
        self.phases: list[Phase] = []
        self._open: list[Phase] = []

    def add(self, name: str, wall_s: float) -> Phase:
        """A phase measured elsewhere (e.g. the imports, before this object existed)."""
        p = Phase(name, wall_s)
        self.phases.append(p)
        return p

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[Phase]:
        p = self.add(name, 0.0)
        self._open.append(p)
        listening = len(self._open) == 1
        if listening:
            _listen(self)
        p.started = time.perf_counter()
        try:
            yield p
        finally:
            p.wall_s, p.started = p.elapsed_s(), None
            self._open.pop()
            if listening:
                _unlisten(self)

    def _on_duration(self, event: str, seconds: float, **_) -> None:
        field = _DURATION_FIELD.get(event)
        if field and self._open:
            setattr(self._open[-1], field, getattr(self._open[-1], field) + seconds)

    def _on_event(self, event: str, **_) -> None:
        field = _COUNT_FIELD.get(event)
        if field and self._open:
            setattr(self._open[-1], field, getattr(self._open[-1], field) + 1)

    def columns(self) -> dict[str, list]:
        """``{"phase": names, "wall_s": [...], ...}`` in phase order (an open phase with its
        time so far)."""
        out: dict[str, list] = {"phase": [p.name for p in self.phases]}
        for name, _, _ in COLUMNS:
            out[name] = [getattr(p, name) for p in self.phases]
        out["wall_s"] = [p.elapsed_s() for p in self.phases]
        return out

    def table(self) -> str:
        """The phases as a text table (seconds), compile columns beside the wall time."""
        width = max([len(p.name) for p in self.phases] + [5])
        lines = [f"{'phase':<{width}}  {'wall s':>7}  {'trace s':>7}  {'lower s':>7}  "
                 f"{'compile s':>9}  {'cache hit/miss':>14}"]
        for p in self.phases:
            lines.append(f"{p.name:<{width}}  {p.elapsed_s():7.2f}  {p.trace_s:7.2f}  "
                         f"{p.lower_s:7.2f}  {p.compile_s:9.2f}  "
                         f"{f'{p.cache_hits}/{p.cache_misses}':>14}")
        return "\n".join(lines)


def process_age_s() -> float:
    """Seconds since this process started (Linux ``/proc``; 0.0 where unavailable): the
    interpreter's start-up and the imports before the first phase."""
    try:
        ticks = int(open("/proc/self/stat").read().rsplit(")", 1)[1].split()[19])
        uptime_s = float(open("/proc/uptime").read().split()[0])
        return max(0.0, uptime_s - ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return 0.0


def _listen(t: Timings) -> None:
    from jax import monitoring
    monitoring.register_event_duration_secs_listener(t._on_duration)
    monitoring.register_event_listener(t._on_event)


def _unlisten(t: Timings) -> None:
    from jax import monitoring
    monitoring.unregister_event_duration_listener(t._on_duration)
    monitoring.unregister_event_listener(t._on_event)
