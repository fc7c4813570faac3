"""Wall time of every phase of a study, with the JAX compilation inside each phase.

A :class:`Timings` records named phases in order (``with timings.phase("scan"): ...``).
While a phase runs, JAX's monitoring events are attributed to it: the time spent tracing
Python into jaxprs, lowering them to StableHLO, and compiling with XLA (or loading the
executable from the persistent compilation cache), and the number of persistent-cache
hits and misses. So ``compile_s`` of a phase is the compilation the user waited for in it,
and ``wall_s - trace_s - lower_s - compile_s`` its computation and host work.

Phases may run at the same time in different host threads (the multistart beside the
scan and continuation, :mod:`eqscan.background`): the open phase is a
:class:`contextvars.ContextVar`, so each thread's JAX events go to its own innermost phase
(threads that compute for a phase run in a copy of its context), and ``start_s`` (from
the start of the process) shows which phases overlapped: their walls then add up to more
than the run took (:meth:`Timings.total_s`).

``eqscan run --timings`` prints :meth:`Timings.table`; every study stores the table in its
result file as ``/timings`` (:func:`eqscan.io.timings_file.write_timings`, one row per
phase), readable with ``xarray.open_dataset(path, group="timings", engine="h5netcdf")``.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import os
import threading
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
    start_s: float = 0.0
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
           ("start_s", "s", "start of the phase, from the start of the run"),
           ("trace_s", "s", "JAX tracing (Python to jaxpr) inside the phase"),
           ("lower_s", "s", "lowering jaxprs to StableHLO inside the phase"),
           ("compile_s", "s", "XLA compilation or persistent-cache loads inside the phase"),
           ("cache_hits", "1", "persistent compilation cache hits"),
           ("cache_misses", "1", "persistent compilation cache misses (compiled and stored)"))


# the innermost open phase of this context: (timings, phase)
_OPEN: contextvars.ContextVar[tuple[Timings, Phase] | None] = contextvars.ContextVar(
    "eqscan_timings_open_phase", default=None)


class Timings:
    """Ordered phases of one run; :meth:`phase` times one and attributes JAX events to it.

    Phases may nest (``figures`` inside nothing, ``scan`` inside ``stages``…): JAX events go
    to the innermost open phase of the thread's context only, so the compile columns never
    count twice. ``origin`` (a :func:`time.perf_counter` value, default now) is where
    ``start_s`` counts from.
    """

    def __init__(self, origin: float | None = None) -> None:
        self.phases: list[Phase] = []
        self.origin = time.perf_counter() if origin is None else origin
        self._n_open = 0
        self._lock = threading.Lock()

    def add(self, name: str, wall_s: float, start_s: float | None = None) -> Phase:
        """A phase measured elsewhere (e.g. the imports, before this object existed),
        started ``start_s`` after the origin (default: now less ``wall_s``)."""
        if start_s is None:
            start_s = time.perf_counter() - self.origin - wall_s
        p = Phase(name, wall_s, max(0.0, start_s))
        self.phases.append(p)
        return p

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[Phase]:
        p = self.add(name, 0.0)
        with self._lock:
            self._n_open += 1
            if self._n_open == 1:
                _listen(self)
        token = _OPEN.set((self, p))
        p.started = time.perf_counter()
        try:
            yield p
        finally:
            p.wall_s, p.started = p.elapsed_s(), None
            _OPEN.reset(token)
            with self._lock:
                self._n_open -= 1
                if self._n_open == 0:
                    _unlisten(self)

    def _current(self) -> Phase | None:
        open_ = _OPEN.get()
        return open_[1] if open_ is not None and open_[0] is self else None

    def _on_duration(self, event: str, seconds: float, **_) -> None:
        field, p = _DURATION_FIELD.get(event), self._current()
        if field and p is not None:
            setattr(p, field, getattr(p, field) + seconds)

    def _on_event(self, event: str, **_) -> None:
        field, p = _COUNT_FIELD.get(event), self._current()
        if field and p is not None:
            setattr(p, field, getattr(p, field) + 1)

    def total_s(self) -> float:
        """The run's wall time so far: the end of the phase that ended last (phases that
        overlap or nest count once)."""
        return max((p.start_s + p.elapsed_s() for p in self.phases), default=0.0)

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
        total = "total (end of the last phase)"
        width = max([len(p.name) for p in self.phases] + [len(total)])
        lines = [f"{'phase':<{width}}  {'start s':>7}  {'wall s':>7}  {'trace s':>7}  "
                 f"{'lower s':>7}  {'compile s':>9}  {'cache hit/miss':>14}"]
        for p in self.phases:
            lines.append(f"{p.name:<{width}}  {p.start_s:7.2f}  {p.elapsed_s():7.2f}  "
                         f"{p.trace_s:7.2f}  {p.lower_s:7.2f}  {p.compile_s:9.2f}  "
                         f"{f'{p.cache_hits}/{p.cache_misses}':>14}")
        lines.append(f"{total:<{width}}  {'':>7}  "
                     f"{self.total_s():7.2f}")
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
