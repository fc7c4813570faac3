"""Throttled progress lines for long runs: ``scan: 12/40 chunks  3.1 chunk/s  ETA 9 s``.

On a terminal (the stream is a TTY) the line is redrawn in place (``\\r``) and ends with
one newline, unless two stages report at once (the multistart beside the scan,
:mod:`eqscan.background`): then, as in a log file or pipe, each update is its own line; in a Jupyter notebook
with tqdm installed a ``tqdm.auto`` bar is shown instead. Lives outside the numerical
core; other modules take a plain ``progress(done, total)`` callback, which
:meth:`Progress.as_callback` provides.
"""

from __future__ import annotations

import sys
import threading
import time
import weakref
from collections.abc import Callable
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``9 s``, ``3 min 20 s``, ``2 h 05 min``."""
    s = int(round(max(seconds, 0.0)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def singular(unit: str) -> str:
    """English singular of a plural unit: chunks → chunk, branches → branch, starts → start."""
    if unit.endswith(("ches", "shes", "sses", "xes")):
        return unit[:-2]
    return unit[:-1] if unit.endswith("s") and len(unit) > 1 else unit


def in_notebook() -> bool:
    """True inside a Jupyter kernel (IPython's ZMQ shell)."""
    shell = sys.modules.get("IPython")
    try:
        return type(shell.get_ipython()).__name__ == "ZMQInteractiveShell"
    except AttributeError:
        return False


def _notebook_bar(total: int, label: str, unit: str):
    """A ``tqdm.auto`` bar when running in a notebook and tqdm is installed, else None."""
    if not in_notebook():
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=label, unit=singular(unit))


def format_rate(per_second: float, unit: str) -> str:
    """``3.1 chunk/s``, or ``20.0 s/chunk`` when slower than one per second."""
    one = singular(unit)
    if per_second >= 1.0:
        return f"{per_second:.1f} {one}/s"
    return f"{1.0 / per_second:.1f} s/{one}"


_LIVE: weakref.WeakSet = weakref.WeakSet()       # reporting and not yet closed
_LOCK = threading.Lock()
_REDRAWN: list = [None]     # the Progress whose redrawn terminal line waits for its newline


class Progress:
    """Progress of ``total`` items, printed at most once per ``min_interval_s`` (and always last).

    Use as a context manager, calling :meth:`update` per item, or pass
    :meth:`as_callback` to code that reports ``(done, total)``. Items marked with
    :meth:`resumed` (loaded from a checkpoint) count towards the position, not the rate.
    """

    def __init__(self, total: int, label: str, *, quiet: bool = False,
                 stream: TextIO | None = None, unit: str = "chunks",
                 min_interval_s: float = 0.25, clock: Callable[[], float] = time.monotonic):
        self.total, self.label, self.unit, self.quiet = int(total), label, unit, quiet
        self.stream = sys.stderr if stream is None else stream
        self.n = 0
        self._clock, self._min_interval = clock, min_interval_s
        self._t0 = clock()
        self._n0 = 0            # position at which rate measurement starts
        self._last_print: float | None = None
        self._printed_n: int | None = None
        isatty = getattr(self.stream, "isatty", None)
        self._tty = bool(isatty and isatty())
        self._bar = None if quiet else _notebook_bar(self.total, label, unit)
        if not quiet:
            _LIVE.add(self)

    # -- reporting
    def update(self, n: int = 1) -> None:
        """``n`` more items are done."""
        self._set(self.n + n)

    def resumed(self, n: int) -> None:
        """``n`` items were already done before this run (excluded from the rate)."""
        self.n = self._n0 = self.n + n
        self._t0 = self._clock()
        self._maybe_print()

    def as_callback(self) -> Callable[[int, int], None]:
        """A ``progress(done, total)`` callback feeding this object."""
        def callback(done: int, total: int) -> None:
            self.total = int(total)
            self._set(int(done))
        return callback

    def _set(self, n: int) -> None:
        self.n = n
        self._maybe_print()

    # -- formatting
    def line(self) -> str:
        """The current progress line (without newline)."""
        parts = [f"{self.label}: {self.n}/{self.total} {self.unit}"]
        elapsed = self._clock() - self._t0
        counted = self.n - self._n0
        if counted > 0 and elapsed > 0:
            rate = counted / elapsed
            parts.append(format_rate(rate, self.unit))
            if self.n >= self.total:
                parts.append(f"done in {format_duration(elapsed)}")
            else:
                parts.append(f"ETA {format_duration((self.total - self.n) / rate)}")
        return "  ".join(parts)

    def _maybe_print(self, force: bool = False) -> None:
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.update(self.n - self._bar.n)
            return
        now = self._clock()
        last = self.n >= self.total
        due = self._last_print is None or now - self._last_print >= self._min_interval
        if (force or last or due) and self._printed_n != self.n:
            self._write(self.line(), last)
            self._last_print, self._printed_n = now, self.n

    def _write(self, line: str, last: bool) -> None:
        """A new line per update, or on a TTY the current line redrawn (\\r, clear to end)
        while no other progress reports."""
        with _LOCK:
            if self._tty and len(_LIVE) <= 1:
                self.stream.write("\r" + line + "\x1b[K" + ("\n" if last else ""))
                _REDRAWN[0] = None if last else self
            else:
                _end_redrawn_line()
                self.stream.write(line + "\n")
            self.stream.flush()

    def close(self) -> None:
        """Print the final state if it has not been printed yet (and end a redrawn line)."""
        self._maybe_print(force=True)
        if self._bar is not None:
            self._bar.close()
        with _LOCK:
            if _REDRAWN[0] is self:
                _end_redrawn_line()
            _LIVE.discard(self)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _end_redrawn_line() -> None:
    """End the open redrawn line, if any (its last state stays on the terminal)."""
    p = _REDRAWN[0]
    if p is not None:
        p.stream.write("\n")
        p.stream.flush()
    _REDRAWN[0] = None
