"""Timing helpers: the first call (compile + run) apart from warm repeats, min and median."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def repeat(fn: Callable[[], object], repeats: int, budget_s: float | None = None) -> dict:
    """Run ``fn`` up to ``repeats`` times (stopping early past ``budget_s``, at least once);
    ``fn`` must block until its result is ready. Returns seconds: min, median, all, and the
    process CPU time of each run."""
    times: list[float] = []
    cpu: list[float] = []
    t_start = time.perf_counter()
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        if budget_s is not None and time.perf_counter() - t_start > budget_s:
            break
    return {"min_s": min(times), "median_s": statistics.median(times), "repeats": len(times),
            "times_s": times, "cpu_times_s": cpu}


def first_then_repeat(fn: Callable[[], object], repeats: int, budget_s: float | None = None) -> dict:
    """``repeat`` after one first call; ``compile_s`` = first call − warm median (≥ 0)."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    out = repeat(fn, repeats, budget_s)
    out["first_call_s"] = first
    out["compile_s"] = max(first - out["median_s"], 0.0)
    return out


def rate(work: float, timing: dict) -> dict:
    """Throughput from the best and the median repeat."""
    return {"per_s_best": work / timing["min_s"], "per_s_median": work / timing["median_s"]}
