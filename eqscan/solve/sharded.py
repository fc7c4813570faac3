""":func:`solve_batch` over several local devices: one lane pool per device.

The starts are cut into ``len(devices)`` contiguous shares; each device solves its share
with its own pool (:func:`eqscan.solve.batched.solve_batch`, compiled once per device),
and the per-start results are put back in start order. Each lane's arithmetic depends on
its own start only and the pool's results are bitwise independent of pool size and
chunking, so the result is bitwise that of one device.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from eqscan._devices import on_devices
from eqscan.solve.batched import BatchResult, BatchSettings, solve_batch


def share_bounds(n_starts: int, n_shares: int) -> list[tuple[int, int]]:
    """Contiguous ``(lo, hi)`` ranges covering ``0..n_starts`` in ``n_shares`` near-equal
    parts (the first ``n_starts % n_shares`` one longer); empty parts are dropped."""
    edges = np.linspace(0, n_starts, n_shares + 1).round().astype(int)
    return [(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]


def solve_batch_on_devices(f: Callable, x0, args=(), *, devices: Sequence,
                           settings: BatchSettings = BatchSettings(),
                           in_range: Callable | None = None, x_scale=None,
                           case_args=(), case=None) -> BatchResult:
    """:func:`solve_batch` of the (N, n) starts ``x0`` (per-start ``case`` indices into
    ``case_args``, when given), share j on ``devices[j]``."""
    x0 = np.asarray(x0, dtype=float)
    bounds = share_bounds(x0.shape[0], max(len(devices), 1))
    case = None if case is None else np.asarray(case)

    def solve(lo_hi):
        lo, hi = lo_hi
        return solve_batch(f, x0[lo:hi], args, settings=settings, in_range=in_range,
                           x_scale=x_scale, case_args=case_args,
                           case=None if case is None else case[lo:hi])

    if len(bounds) <= 1:
        return solve((0, x0.shape[0]))
    results = on_devices(solve, bounds, devices)
    return BatchResult(*(np.concatenate([getattr(r, name) for r in results])
                         for name in ("x", "status", "iterations", "residual_norm")))
