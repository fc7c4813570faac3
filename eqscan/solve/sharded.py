""":func:`solve_batch` over several local devices: one lane pool per device, one program.

The starts are cut into ``len(devices)`` contiguous shares (:func:`share_bounds`); share j
is solved by its own pool on device j. The pools' host loops
(:func:`eqscan.solve.batched.pool_rounds`) advance in lockstep: each round their pool
states and queues are concatenated along axis 0 and one jitted ``jax.shard_map`` of the
pool step (:func:`eqscan._devices.on_mesh`) advances all of them, each device on its
own pool with the shapes of a one-device pool; a pool that has finished idles (an empty
queue: no iteration). The per-start results are put back in start order. Each lane's
arithmetic depends on its own start only and the pool's results are bitwise independent
of pool size and chunking, so the result is bitwise that of one device as long as XLA
compiles the per-device step as it compiles the one-device step (tests/test_devices.py).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

import jax
import numpy as np

from eqscan._compile import jit
from eqscan._devices import SAME_PROGRAM, assemble, device_mesh, on_mesh, pieces, replicate
from eqscan.solve.batched import (POOL_ARGS, BatchResult, BatchSettings, _advance_impl,
                                  pool_rounds, share_bounds, solve_batch)


def solve_batch_on_devices(f: Callable, x0, args=(), *, devices: Sequence,
                           settings: BatchSettings = BatchSettings(),
                           in_range: Callable | None = None, x_scale=None,
                           case_args=(), case=None, range_args=()) -> BatchResult:
    """:func:`solve_batch` of the (N, n) starts ``x0`` (per-start ``case`` indices into
    ``case_args``, when given), share j on ``devices[j]``."""
    x0 = np.asarray(x0, dtype=float)
    bounds = share_bounds(x0.shape[0], max(len(devices), 1))
    case = None if case is None else np.asarray(case)
    options = dict(settings=settings, in_range=in_range, x_scale=x_scale, case_args=case_args,
                   range_args=range_args)
    if len(bounds) <= 1:
        return solve_batch(f, x0, args, **options, case=case)
    rounds = [pool_rounds(f, x0[lo:hi], args, **options,
                          case=None if case is None else case[lo:hi]) for lo, hi in bounds]
    results = _lockstep(rounds, device_mesh(devices[:len(bounds)]))
    return BatchResult(*(np.concatenate([getattr(r, name) for r in results])
                         for name in ("x", "status", "iterations", "residual_norm")))


@functools.partial(jit, static_argnames=("st", "mesh"), donate_argnums=(0, 1),
                   compiler_options=SAME_PROGRAM)
def _advance_on(lanes, owner, queue_z, queue_idx, queue_case, n_queue, more, n_iter, scale,
                args, case_args, range_args, tl, *, st, mesh):
    """The pool step :func:`~eqscan.solve.batched._advance_impl` on every device of
    ``mesh``: pool j's arrays are piece j of each of the first
    :data:`~eqscan.solve.batched.POOL_ARGS` arguments (``n_queue``, ``more``: one element
    each); ``taken``, ``n_out`` come back one element per device."""
    def step(lanes, owner, queue_z, queue_idx, queue_case, n_queue, more, *shared):
        p = _advance_impl(lanes, owner, queue_z, queue_idx, queue_case, n_queue[0], more[0],
                          *shared, st)
        return p._replace(taken=p.taken[None], n_out=p.n_out[None])
    return on_mesh(step, mesh, range(POOL_ARGS))(
        lanes, owner, queue_z, queue_idx, queue_case, n_queue, more, n_iter, scale, args,
        case_args, range_args, tl)


def _lockstep(rounds: list, mesh) -> list[BatchResult]:
    """Drive the pool loops ``rounds`` (one per device of ``mesh``) to their results."""
    calls = [next(r) for r in rounds]
    *shared, st = calls[0][POOL_ARGS:]
    shared = replicate(mesh, tuple(shared))
    results: list[BatchResult | None] = [None] * len(rounds)
    idle = None
    while any(r is None for r in results):
        own = [_one_element(c[:POOL_ARGS]) for c in calls]
        p = _advance_on(*assemble(mesh, own), *shared, st=st, mesh=mesh)
        states = pieces((p.lanes, p.owner), len(rounds))
        records = jax.device_get(p._replace(lanes=None, owner=None))
        for j, r in enumerate(rounds):
            mine = _piece(records, j, len(rounds))._replace(lanes=states[j][0],
                                                            owner=states[j][1])
            if results[j] is None:
                try:
                    calls[j] = r.send(mine)
                    continue
                except StopIteration as finished:
                    results[j] = finished.value
                    idle = idle or _idle_queue(calls[j])
            calls[j] = (mine.lanes, mine.owner, *idle)
    return results


def _one_element(own: tuple) -> tuple:
    """A pool's own arguments with its two scalars as one-element arrays."""
    return (*own[:5], np.atleast_1d(own[5]), np.atleast_1d(own[6]))


def _idle_queue(call: tuple) -> tuple:
    """An empty queue shaped as in ``call`` (a finished pool idles on it)."""
    _, _, queue_z, queue_idx, queue_case, _, _ = call[:POOL_ARGS]
    return (np.zeros_like(queue_z), np.full_like(queue_idx, -1), np.zeros_like(queue_case),
            np.int32(0), np.bool_(False))


def _piece(records, j: int, n: int):
    """Pool j's host records: its one element of ``taken``/``n_out``, its rows of the rest."""
    rows = lambda a: a.reshape((n, -1) + a.shape[1:])[j]
    return records._replace(taken=records.taken[j], n_out=records.n_out[j],
                            out_idx=rows(records.out_idx), out_z=rows(records.out_z),
                            out_status=rows(records.out_status), out_it=rows(records.out_it),
                            out_res=rows(records.out_res))
