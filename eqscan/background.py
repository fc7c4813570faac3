"""A stage computed in a second host thread while this thread computes the others.

The multistart needs nothing from the scan or the continuation until its cross-check,
and the two use the machine differently: the multistart's lane pools keep every core
busy in compiled code, while the scan's refinement and the continuation are mostly one
thread of host work, small kernels and (cold) XLA compilation, which is single-threaded
per kernel. Run side by side they fill the cores that each leaves idle. The results are
the same bits either way: every unit's arithmetic depends on its own inputs only.

:class:`Background` runs ``fn(stop)`` in a daemon thread, in a copy of the caller's
:mod:`contextvars` context (its timing phases are attributed to it,
:mod:`eqscan.timings`). :meth:`~Background.result` waits and raises what ``fn`` raised;
:meth:`~Background.cancel` sets ``stop`` (which :func:`eqscan.io.checkpoint.run_chunks`
checks between units) and waits, so the unit being computed is finished and saved and
nothing already computed is lost.
"""

from __future__ import annotations

import contextvars
import threading
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class Background(Generic[T]):
    """``fn(stop)`` running in a daemon thread named ``name`` (module docstring)."""

    def __init__(self, fn: Callable[[threading.Event], T], name: str) -> None:
        self.stop = threading.Event()
        self._done = threading.Event()
        self._value: T | None = None
        self._error: BaseException | None = None
        context = contextvars.copy_context()
        self._thread = threading.Thread(target=context.run, args=(self._run, fn), name=name,
                                        daemon=True)
        self._thread.start()

    def _run(self, fn: Callable[[threading.Event], T]) -> None:
        try:
            self._value = fn(self.stop)
        except BaseException as exc:        # re-raised in the waiting thread
            self._error = exc
        finally:
            self._done.set()

    def result(self) -> T:
        """``fn``'s value, once it has returned; what it raised, re-raised here."""
        self._done.wait()
        if self._error is not None:
            raise self._error
        return self._value

    def running(self) -> bool:
        """Whether ``fn`` has not returned yet."""
        return not self._done.is_set()

    def cancel(self) -> None:
        """Ask ``fn`` to stop at its next unit and wait until it has (its error, if any,
        is dropped: the caller is already handling one of its own)."""
        self.stop.set()
        self._done.wait()
