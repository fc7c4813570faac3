"""Figures drawn in parallel worker processes.

Matplotlib draws one figure on one core, and a study writes a dozen or more (each
branch's eigenvalues, the scan, the branches, the multistart): ``eqscan run`` spends as
long drawing them as the scan, continuation and refinement together. Each figure is
drawn from the file alone, so they are independent jobs. The workers are forked from a
``forkserver`` started by :func:`start_workers` (``eqscan run`` calls it before the
stages, so the server imports matplotlib, eqscan.plot and the console script's module,
and draws one throw-away figure (:mod:`eqscan.plot._preload`), while the stages compute);
the server is a fresh single-threaded interpreter, never a fork of the JAX process (a
fork of a multithreaded process may deadlock). With one CPU, or ``workers <= 1``, the
jobs run in this process, and so they do, with a warning, when a worker cannot start or
dies (the pool is then broken; it never waits for a replacement).
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from eqscan._devices import usable_cpus

log = logging.getLogger(__name__)

_PRELOAD = ["eqscan.plot._preload"]


def default_workers() -> int:
    """Workers for the figures: the CPUs this process may use, at most 4."""
    return min(4, usable_cpus())


def _main_entry_module() -> list[str]:
    """The module the workers would import by running the parent's main module again, as
    a list: for ``python -m NAME``, NAME; for a script run by path, the module its
    ``main`` comes from (the ``eqscan`` console script: ``eqscan.cli``); else [].

    Each worker runs the parent's main module again (multiprocessing's spawn preparation;
    CPython 3.11's forkserver drops a "__main__" preload: it asks for the key "main_path",
    which the preparation data calls "init_main_from_path"). For the console script that
    is ``from eqscan.cli import entry``, which imported JAX and every stage in each worker:
    0.5-0.7 s of CPU before its first figure. Imported once by the server, it is a lookup
    (the first figure starts 25 ms after the pool, was 0.5-0.6 s; measured)."""
    script = sys.modules.get("__main__")
    spec = getattr(script, "__spec__", None)
    if spec is not None:                # python -m NAME (a package's __main__ is not re-run)
        return [] if spec.name == "__main__" or spec.name.endswith(".__main__") else [spec.name]
    if not getattr(script, "__file__", None):
        return []                       # an interactive session: nothing is re-run
    for name in ("main", "entry"):      # what a console script imports (eqscan's: entry)
        module = getattr(getattr(script, name, None), "__module__", None)
        if isinstance(module, str) and module not in ("__main__", ""):
            return [module]
    return []


def _context(early: bool = False):
    """The forkserver context; a server started ``early`` (by :func:`start_workers`, its
    imports overlapping the stages) also imports :func:`_main_entry_module`. One started
    by :func:`run_jobs` itself does not: the workers import it side by side instead of
    waiting for the server to."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(_PRELOAD + (_main_entry_module() if early else []))
    return ctx


def start_workers() -> None:
    """Start the forkserver now (it imports :data:`_PRELOAD` and the module of
    :func:`_main_entry_module` in the background), so that
    the pool of :func:`run_jobs` later starts without importing anything; and import the
    figure modules into this process in a thread (matplotlib: ≈ 0.4 s that listing the jobs
    would otherwise wait for after the stages)."""
    if default_workers() > 1:
        from multiprocessing import forkserver
        _context(early=True)
        forkserver.ensure_running()
        threading.Thread(target=importlib.import_module, args=("eqscan.plot.all",),
                         name="eqscan-import-figures", daemon=True).start()


def _ignore_sigint() -> None:
    """Workers leave SIGINT to the parent, which stops the pool (no traceback per worker)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _call(job: tuple[Callable, tuple], cwd: str | None = None) -> Path:
    if cwd is not None:         # the caller's directory: relative paths mean the same
        os.chdir(cwd)
    fn, args = job
    return fn(*args)


def run_jobs(jobs: Sequence[tuple[Callable, tuple]], workers: int | None = None,
             first: Sequence[int] = ()) -> list[Path]:
    """``[fn(*args) for fn, args in jobs]``, in order, over ``workers`` processes
    (default :func:`default_workers`); in this process when there is one worker or job.
    The workers start on the jobs ``first`` (indices: the long ones, so that no worker
    draws a long figure at the end while the others wait), then on the rest in order."""
    workers = default_workers() if workers is None else workers
    workers = min(workers, len(jobs))
    if workers <= 1:
        return [_call(job) for job in jobs]
    cwd = os.getcwd()
    try:
        with ProcessPoolExecutor(workers, mp_context=_context(),
                                 initializer=_ignore_sigint) as pool:
            order = list(dict.fromkeys([*first, *range(len(jobs))]))
            futures = {i: pool.submit(_call, jobs[i], cwd) for i in order}
            return [futures[i].result() for i in range(len(jobs))]
    except BrokenProcessPool as exc:     # a worker could not start or died: draw them here
        log.warning("figure workers failed (%s); drawing the figures in this process", exc)
        return [_call(job) for job in jobs]
