"""SIGINT and SIGTERM as exceptions, and held back while a result file is written.

A signal that arrives inside HDF5's C library can be lost (the run went on and exited 0);
:func:`deferred_interrupts` records it instead and raises it at a point the caller
chooses (before the rename of the finished file: nothing half-written is kept) or, at the
latest, when the block ends.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled like SIGINT (finished chunks kept) but exiting with 143."""


_RECEIVED: list[int] = []


def _exception_for(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def raise_terminated(signum, frame) -> None:
    """SIGINT/SIGTERM handler: raise KeyboardInterrupt or :class:`Terminated` in the main
    thread, and remember the signal. Python ignores an exception raised while it runs a
    callback (a garbage-collection hook of XLA, a weakref finaliser): the run would go on
    and exit 0, so :func:`raise_if_signalled` raises it again at the next safe point."""
    _RECEIVED.append(signum)
    raise _exception_for(signum)


def raise_if_signalled() -> None:
    """Raise a signal received by :func:`raise_terminated` whose exception was swallowed
    (called between checkpoint units)."""
    if _RECEIVED:
        raise _exception_for(_RECEIVED[-1])


def clear_signals() -> None:
    """Forget received signals (at the start of a command run in this process)."""
    _RECEIVED.clear()


class _Pending:
    def __init__(self):
        self.signum: int | None = None

    def __call__(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum

    def raise_if_any(self) -> None:
        """Raise the held-back signal (KeyboardInterrupt or :class:`Terminated`), if any."""
        if self.signum is not None:
            signum, self.signum = self.signum, None
            raise _exception_for(signum)


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[_Pending]:
    """Hold SIGINT/SIGTERM back inside the block; ``pending.raise_if_any()`` raises one
    that arrived; one still pending is raised when the block ends. Outside the main
    thread (where handlers cannot be set) this does nothing."""
    pending = _Pending()
    if threading.current_thread() is not threading.main_thread():
        yield pending
        return
    old = {s: signal.signal(s, pending) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield pending
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    pending.raise_if_any()
