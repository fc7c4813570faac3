"""Many starts of one square system ``f(x) = 0``, solved by a refilled pool of lanes.

A vmapped ``while_loop`` runs until its slowest element stops, so a batch where most
starts converge in 8 iterations and a few take 100 spends most of its time on finished
starts. Here a pool of ``pool_size`` lanes (compiled once) runs inside one jitted
``while_loop``; after every iteration the lanes that stopped write their result to an
output buffer and take the next start from a device-side queue (``16 * pool_size``
starts), so lanes stay busy. The host refills the queue and collects the records between
calls (at most ``iters_per_call`` iterations each). Each lane's arithmetic depends on its
own start only: the solver's small linear algebra and sums are unrolled, and ``f`` is
evaluated in blocks of ``eval_block`` lanes (:func:`eval_block`: 128 on the CPU, the
whole pool on an accelerator) so that XLA compiles it for the same shapes. The busy
lanes are packed into the first blocks and only those are evaluated, so the pool's tail
(its queue empty, lanes falling idle) costs what its busy lanes need. Results are
then bitwise the same whatever the pool size (for one block size), ``iters_per_call`` or
the chunking of the starts (tested; it rests on XLA compiling identical code for
identical shapes).

On the CPU one pool keeps about one core busy (XLA:CPU runs the pool's small kernels one
after another), so an (N, n) array of starts is cut into ``threads`` contiguous shares,
each solved by its own pool from its own host thread (the compiled step is shared; JAX
releases the interpreter while it runs); by the property above the results are bitwise
those of one pool. For a module-level residual (the F-16 problems) the step is kept
traced across processes (:func:`eqscan._traced.persistent_jit`). A process that shares
its cores (a pytest-xdist worker, a Ray task of ``num_cpus`` cores) sets
``$EQSCAN_SOLVE_THREADS`` to its share, so that the threads do not outnumber the cores.

One *iteration* is one evaluation of ``f`` and its Jacobian at a trial point; rejected
trials count. Methods:

* ``"lm"`` (default): Levenberg-Marquardt in ``z``, solving
  ``(J^T J + lambda d I) h = -J^T f`` by Cholesky (``d`` = max diag(J^T J) at the start),
  accepting a step whose gain ratio exceeds 1e-4, with Nielsen's update of ``lambda``.
  It regularises singular Jacobians, so it never returns SINGULAR.
* ``"newton"``: Newton direction ``J h = -f`` by LU with partial pivoting, backtracking on
  ``|f|^2`` (one trial per iteration); SINGULAR when the LU pivot ratio is below ``sing_tol``.
"""

from __future__ import annotations

import contextvars
import dataclasses
import functools
import os
import threading
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from eqscan._compile import jit
from eqscan._devices import usable_cpus
from eqscan._settings import ConfigError, check_settings, setting
from eqscan._traced import kept_value, persistent_jit, qualified_name
from eqscan.solve.newton import (armijo_accepts, backtrack, check_square, cho_solve_small,
                                 lu_solve_small, normal_equations, residual_and_jacobian,
                                 row_dot, stationary)
from eqscan.solve.status import FRESH, IDLE, RUNNING, Status

_GAIN_MIN = 1e-4        # LM: accept a step whose gain ratio exceeds this
_LAMBDA_MIN = 1e-12     # LM: damping floor, in units of d
_LAMBDA_MAX = 1e16      # LM: stalled beyond this damping
_ALPHA_MIN = 1e-12      # Newton: stalled below this step fraction
_EVAL_BLOCK = 32        # lanes per evaluation of f at least; pool_size is a multiple
_CPU_BLOCK = 128        # eval_block = 0 on the CPU, where pool_size is a multiple
_QUEUE = 16              # starts queued on the device per call, in units of pool_size
_MIN_CASES = 16         # case_args rows compiled at least (padded): small families share
_MAX_THREADS = 4        # threads = 0 uses at most this many host threads
_THREADS_HI = 64        # the most host threads solve.threads or $EQSCAN_SOLVE_THREADS sets
THREADS_ENV = "EQSCAN_SOLVE_THREADS"   # threads = 0: this process's count, if set


@dataclasses.dataclass(frozen=True)
class BatchSettings:
    """Settings of :func:`solve_batch` (TOML table ``[solve]``)."""

    method: str = setting("lm", choices=("lm", "newton"), doc="globalisation, see module doc")
    tol: float = setting(1e-10, lo=0.0, hi=1.0, doc="CONVERGED when max_i |f_i(x)| <= tol")
    gtol: float = setting(3e-3, lo=0.0, hi=1.0,
                          doc="LOCAL_MIN when |J^T f|_inf <= gtol |f|_2^2 (scaled x)")
    max_iter: int = setting(100, lo=1, hi=1_000_000,
                            doc="residual+Jacobian evaluations per start")
    max_bad_trials: int = setting(8, lo=0, hi=1_000_000,
                                  doc="trial points out of range or non-finite allowed per start")
    x_max: float = setting(1e8, lo=1.0, doc="DIVERGED when max_i |x_i / x_scale_i| > x_max")
    sing_tol: float = setting(1e-14, lo=0.0, hi=1.0,
                              doc="newton: SINGULAR when the LU pivot ratio is below this")
    lambda0: float = setting(1e-3, lo=1e-12, hi=1e12, doc="lm: initial damping, in units of d")
    stall_window: int = setting(0, lo=0, hi=1_000_000,
                                doc="every this many iterations, a start whose max |f| has not "
                                    "fallen below stall_factor times its value one window "
                                    "earlier stops as stalled (0: never)")
    stall_factor: float = setting(0.5, lo=0.0, hi=1.0,
                                  doc="decrease of max |f| required per stall_window")
    pool_size: int = setting(256, lo=2 * _EVAL_BLOCK, hi=1 << 20,
                             doc=f"lanes advanced together, a multiple of {_EVAL_BLOCK}")
    eval_block: int = setting(0, lo=0, hi=1 << 20,
                              doc="lanes per evaluation of f and its Jacobian, a multiple of "
                                  f"{_EVAL_BLOCK} dividing pool_size; 0: {_CPU_BLOCK} on the "
                                  f"CPU where pool_size is a multiple of it (else "
                                  f"{_EVAL_BLOCK}), the whole pool on an accelerator; the "
                                  "results are the same bits for every pool size with the "
                                  "same block")
    iters_per_call: int = setting(64, lo=1, hi=1_000_000,
                                  doc="most iterations per jitted call (host round trip)")
    threads: int = setting(0, lo=0, hi=_THREADS_HI,
                           doc="host threads, each driving a pool on its share of an (N, n) "
                               "array of starts (at least 2 pool_size starts a share); 0: "
                               f"1 on an accelerator, else ${THREADS_ENV} if set, else one "
                               f"per core (at most {_MAX_THREADS}); "
                               "the results are the same bits")

    def __post_init__(self):
        check_settings(self, "solve.")
        if self.pool_size % _EVAL_BLOCK:
            raise ConfigError(f"solve.pool_size = {self.pool_size}: expected a multiple of "
                              f"{_EVAL_BLOCK}")
        if self.eval_block and (self.eval_block % _EVAL_BLOCK
                                or self.pool_size % self.eval_block):
            raise ConfigError(f"solve.eval_block = {self.eval_block}: expected 0 or a multiple "
                              f"of {_EVAL_BLOCK} dividing solve.pool_size = {self.pool_size}")


@dataclasses.dataclass(frozen=True)
class BatchResult:
    """Per-start results on the host, in the order of the starts."""

    x: np.ndarray               # (N, n) last iterate
    status: np.ndarray          # (N,) int8 :class:`Status` codes
    iterations: np.ndarray      # (N,) int32 iterations (f+J evaluations after the start)
    residual_norm: np.ndarray   # (N,) max_i |f_i(x)|


# --------------------------------------------------------------------------- lane state
class _LM(NamedTuple):
    a: jax.Array        # (C, n, n) J^T J at the current point
    d: jax.Array        # (C,) damping unit: max diag(J^T J) at the start
    lam: jax.Array      # (C,) damping, in units of d
    nu: jax.Array       # (C,) growth factor of lam after a rejection


class _Newton(NamedTuple):
    dz: jax.Array       # (C, n) Newton direction at the current point
    alpha: jax.Array    # (C,) step fraction of the next trial
    ratio: jax.Array    # (C,) LU pivot ratio at the current point


class _Lanes(NamedTuple):
    z: jax.Array        # (C, n) current point, scaled
    cost: jax.Array     # (C,) 0.5 |f|^2
    res: jax.Array      # (C,) max |f|
    g: jax.Array        # (C, n) J^T f
    it: jax.Array       # (C,) int32
    bad: jax.Array      # (C,) int32 out-of-range / non-finite trials so far
    status: jax.Array   # (C,) int32: Status, RUNNING, FRESH or IDLE
    res_mark: jax.Array  # (C,) max |f| at the last stall_window mark
    case: jax.Array     # (C,) int32 row of ``case_args`` this lane's start reads
    method: _LM | _Newton


def _empty_lanes(c: int, n: int, method: str) -> _Lanes:
    """Idle lanes, as host arrays (no eager XLA operations to compile for new shapes)."""
    zf = lambda *s: np.zeros(s)
    m = (_LM(zf(c, n, n), zf(c), zf(c), zf(c)) if method == "lm"
         else _Newton(zf(c, n), zf(c), zf(c)))
    zi = lambda: np.zeros(c, np.int32)        # distinct buffers: the pool is donated
    return _Lanes(zf(c, n), zf(c), zf(c), zf(c, n), zi(), zi(), np.full(c, IDLE, np.int32),
                  zf(c), zi(), m)


class _Static(NamedTuple):
    """Hashable static part of the compiled pool."""

    f: Callable
    in_range: Callable | None
    method: str
    block: int          # lanes per evaluation of f (:func:`eval_block`)


class _Tols(NamedTuple):
    """Numerical settings, traced (changing them does not recompile)."""

    tol: jax.Array
    gtol: jax.Array
    max_iter: jax.Array
    max_bad: jax.Array
    x_max: jax.Array
    sing_tol: jax.Array
    lambda0: jax.Array
    stall_window: jax.Array
    stall_factor: jax.Array

    @classmethod
    def of(cls, s: BatchSettings) -> _Tols:
        return cls(*(jnp.asarray(v) for v in (s.tol, s.gtol, s.max_iter, s.max_bad_trials,
                                               s.x_max, s.sing_tol, s.lambda0, s.stall_window,
                                               s.stall_factor)))


# --------------------------------------------------------------------------- one iteration
def _propose(lanes: _Lanes):
    """Step ``h`` (C, n) and, for LM, the predicted decrease of 0.5 |f|^2."""
    m = lanes.method
    if isinstance(m, _LM):
        mu = m.lam * m.d
        h = cho_solve_small(m.a + mu[:, None, None] * jnp.eye(m.a.shape[1]), -lanes.g)
        pred = 0.5 * row_dot(h, mu[:, None] * h - lanes.g)
        return h, pred
    return m.alpha[:, None] * m.dz, jnp.zeros_like(lanes.cost)


def _update_lm(m: _LM, fresh, good, cost, cost_t, pred, a_t, lambda0):
    rho = (cost - cost_t) / pred
    accept = good & (cost_t < cost) & (rho > _GAIN_MIN)
    diag_t = jnp.diagonal(a_t, axis1=1, axis2=2)
    lam = jnp.where(accept, m.lam * jnp.maximum(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3),
                    m.lam * m.nu)
    nu = jnp.where(accept, 2.0, 2.0 * m.nu)
    # Identity damping in z, sized by max diag(J^T J) at the start (Moré's scaling by the
    # running max of diag(J^T J) was measured to creep towards local minima far slower).
    d = jnp.where(fresh, jnp.max(diag_t, axis=1) + 1e-300, m.d)
    lam = jnp.where(fresh, lambda0, jnp.maximum(lam, _LAMBDA_MIN))
    accept = accept | fresh
    new = _LM(jnp.where(accept[:, None, None], a_t, m.a), d, lam, jnp.where(fresh, 2.0, nu))
    return accept, new, lam > _LAMBDA_MAX


def _update_newton(m: _Newton, fresh, good, cost, cost_t, jac_t, f_t):
    alpha = m.alpha
    accept = good & armijo_accepts(cost, cost_t, alpha) | fresh
    dz_t, ratio_t = lu_solve_small(jac_t, -f_t)
    alpha = jnp.where(accept, 1.0, backtrack(cost, cost_t, alpha, good))
    new = _Newton(jnp.where(accept[:, None], dz_t, m.dz), alpha,
                  jnp.where(accept, ratio_t, m.ratio))
    return accept, new, alpha < _ALPHA_MIN


def _iterate(lanes: _Lanes, scale, args, case_args, range_args, st: _Static,
             tl: _Tols) -> _Lanes:
    """One trial per active lane: evaluate, accept or reject, update the status.

    Each lane evaluates ``f(z * scale, *args, *case_args[case])``: its own row of every
    leaf of ``case_args`` (gathered per lane, so a case is data, never a new program),
    and tests ``in_range(z * scale, *range_args)``."""
    fresh = lanes.status == FRESH
    active = fresh | (lanes.status == RUNNING)
    h, pred = _propose(lanes)
    h = jnp.where(fresh[:, None] | ~jnp.isfinite(h), 0.0, h)
    z_t = lanes.z + h
    inside_at = ((lambda z: jnp.bool_(True)) if st.in_range is None
                 else (lambda z: jnp.asarray(st.in_range(z * scale, *range_args), bool)))

    def lane(z, case):
        mine = jax.tree.map(lambda a: a[case], case_args)
        fz = lambda z: st.f(z * scale, *args, *mine)
        return (*residual_and_jacobian(fz)(z), inside_at(z))

    # f in blocks of st.block lanes, looped: XLA then compiles f for the same shapes
    # whatever the pool size, so a matmul or a sum inside f rounds the same way. The active
    # lanes are packed to the front and only their blocks are evaluated, so a pool whose
    # queue ran dry (its tail) costs what its busy lanes need.
    # The results go back by a gather with the inverse permutation (each lane's place in
    # the packed order, by counting): XLA:CPU runs a scatter (``.at[order].set``) as a
    # loop of one row a trip, a few kernel launches each.
    order = jnp.argsort(~active, stable=True)
    n_active = jnp.sum(active)
    back = jnp.where(active, jnp.cumsum(active) - 1, n_active + jnp.cumsum(~active) - 1)
    n_blocks = (n_active + st.block - 1) // st.block
    packed = _in_blocks(lane, (z_t[order], lanes.case[order]), n_blocks, st.block)
    jac_t, f_t, inside = jax.tree.map(lambda a: a[back], packed)
    finite = jnp.all(jnp.isfinite(f_t), axis=1) & jnp.all(jnp.isfinite(jac_t), axis=(1, 2))
    good = inside & finite
    cost_t = 0.5 * row_dot(f_t, f_t)
    a_t, g_t = normal_equations(jac_t, f_t)

    if st.method == "lm":
        accept, m, stalled = _update_lm(lanes.method, fresh, good, lanes.cost, cost_t, pred,
                                        a_t, tl.lambda0)
        singular = jnp.zeros_like(fresh)
    else:
        accept, m, stalled = _update_newton(lanes.method, fresh, good, lanes.cost, cost_t,
                                            jac_t, f_t)
        singular = (m.ratio < tl.sing_tol) | ~jnp.all(jnp.isfinite(m.dz), axis=1)

    pick = lambda new, old: jnp.where(accept.reshape(accept.shape + (1,) * (new.ndim - 1)),
                                      new, old)
    z, g = pick(z_t, lanes.z), pick(g_t, lanes.g)
    cost, res = pick(cost_t, lanes.cost), pick(jnp.max(jnp.abs(f_t), axis=1), lanes.res)
    it = lanes.it + (active & ~fresh)
    bad = lanes.bad + (active & ~fresh & ~good)
    g_inf = jnp.max(jnp.abs(g), axis=1)
    mark = (active & ~fresh & (tl.stall_window > 0)
            & (it % jnp.maximum(tl.stall_window, 1) == 0))
    stalled = stalled | (mark & (res > tl.stall_factor * lanes.res_mark))
    res_mark = jnp.where(mark | fresh, res, lanes.res_mark)

    s = jnp.full_like(lanes.status, RUNNING)
    s = jnp.where(it >= tl.max_iter, Status.MAX_ITER, s)
    s = jnp.where(stalled, jnp.where(stationary(g_inf, cost, jnp.sqrt(tl.gtol)),
                                     Status.LOCAL_MIN, Status.MAX_ITER), s)
    s = jnp.where(singular, Status.SINGULAR, s)
    s = jnp.where(stationary(g_inf, cost, tl.gtol), Status.LOCAL_MIN, s)
    s = jnp.where(jnp.max(jnp.abs(z), axis=1) > tl.x_max, Status.DIVERGED, s)
    s = jnp.where(bad > tl.max_bad, jnp.where(inside, Status.DIVERGED, Status.OUT_OF_RANGE), s)
    s = jnp.where(res <= tl.tol, Status.CONVERGED, s)
    s = jnp.where(fresh & ~finite, Status.DIVERGED, s)
    s = jnp.where(fresh & ~inside, Status.OUT_OF_RANGE, s)

    new = _Lanes(z, cost, res, g, it, bad, s, res_mark, lanes.case, m)
    keep = lambda a, b: jnp.where(active.reshape(active.shape + (1,) * (a.ndim - 1)), a, b)
    return jax.tree.map(keep, new, lanes)


def _in_blocks(fn: Callable, xs: tuple, n_blocks, b: int) -> tuple:
    """``vmap(fn)`` over the first ``n_blocks`` blocks of ``b`` rows of ``xs``, one block
    a loop trip (the rows after them come back as zeros, False)."""
    shapes = jax.eval_shape(jax.vmap(fn), *(x[:b] for x in xs))
    # zeros_like: under shard_map the buffers then vary over the devices as the rows do
    out = jax.tree.map(lambda s: jnp.zeros_like(xs[0], s.dtype, xs[0].shape[:1] + s.shape[1:]),
                       shapes)

    def block(i, out):
        got = jax.vmap(fn)(*(lax.dynamic_slice_in_dim(x, i * b, b) for x in xs))
        return jax.tree.map(lambda o, g: lax.dynamic_update_slice_in_dim(o, g, i * b, 0),
                            out, got)
    return lax.fori_loop(0, n_blocks, block, out)


class _Pool(NamedTuple):
    """Device side of the pool: lanes, who owns them, and the records of finished starts."""

    lanes: _Lanes
    owner: jax.Array        # (C,) int64 start index held by each lane, -1 if idle
    taken: jax.Array        # () int32 queue entries loaded so far in this call
    n_out: jax.Array        # () int32 records written so far in this call
    out_idx: jax.Array      # (Q + C,) start index of each record
    out_z: jax.Array        # (Q + C, n)
    out_status: jax.Array   # (Q + C,) int32
    out_it: jax.Array       # (Q + C,) int32
    out_res: jax.Array      # (Q + C,)


def _retire_and_refill(p: _Pool, queue_z, queue_idx, queue_case, n_queue) -> _Pool:
    """Record the lanes that stopped and load the next queued starts into free lanes."""
    l = p.lanes
    done = (p.owner >= 0) & (l.status >= 0)
    slot = jnp.where(done, p.n_out + jnp.cumsum(done) - 1, p.out_idx.shape[0])  # past end: drop
    put = lambda buf, v: buf.at[slot].set(v, mode="drop")
    free = done | (p.owner < 0)
    q = p.taken + jnp.cumsum(free) - 1
    take = free & (q < n_queue)
    q = jnp.clip(q, 0, queue_idx.shape[0] - 1)
    zero = jnp.zeros_like(l.it)
    status = jnp.where(take, FRESH, jnp.where(free, IDLE, l.status))
    lanes = l._replace(z=jnp.where(take[:, None], queue_z[q], l.z), status=status,
                       it=jnp.where(take, zero, l.it), bad=jnp.where(take, zero, l.bad),
                       case=jnp.where(take, queue_case[q], l.case))
    return _Pool(lanes, jnp.where(take, queue_idx[q], jnp.where(free, -1, p.owner)),
                 p.taken + jnp.sum(take, dtype=jnp.int32),
                 p.n_out + jnp.sum(done, dtype=jnp.int32), put(p.out_idx, p.owner),
                 put(p.out_z, l.z), put(p.out_status, l.status), put(p.out_it, l.it),
                 put(p.out_res, l.res))


def _advance_impl(lanes, owner, queue_z, queue_idx, queue_case, n_queue, more, n_iter, scale,
                  args, case_args, range_args, tl: _Tols, st: _Static) -> _Pool:
    """Iterate, retiring and refilling lanes after every iteration, until ``n_iter``
    iterations, no lane busy, or the queue is empty while the host holds ``more`` starts."""
    q, c = queue_idx.shape[0], owner.shape[0]
    z0 = lambda *s, dt=float: jnp.zeros((q + c,) + s, dt)
    p = _Pool(lanes, owner, jnp.int32(0), jnp.int32(0), jnp.full(q + c, -1, owner.dtype),
              z0(lanes.z.shape[1]), z0(dt=jnp.int32), z0(dt=jnp.int32), z0())
    p = _retire_and_refill(p, queue_z, queue_idx, queue_case, n_queue)

    def busy(carry):
        k, p = carry
        starved = more & (p.taken >= n_queue) & jnp.any(p.owner < 0)
        return (k < n_iter) & jnp.any(p.owner >= 0) & ~starved

    def step(carry):
        k, p = carry
        p = p._replace(lanes=_iterate(p.lanes, scale, args, case_args, range_args, st, tl))
        return k + 1, _retire_and_refill(p, queue_z, queue_idx, queue_case, n_queue)

    return lax.while_loop(busy, step, (jnp.int32(0), p))[1]


_advance = jit(_advance_impl, static_argnames="st", donate_argnums=(0, 1))


@functools.lru_cache(maxsize=64)
def _pool_step(st: _Static) -> Callable:
    """The compiled pool step for ``st``: for a module-level residual and range test
    (the F-16 problems) kept traced across processes (:func:`eqscan._traced.persistent_jit`,
    keyed by their names and the method: everything else is argument data), so a warm run
    does not trace the model again; else :data:`_advance` (lanes donated)."""
    names = tuple(qualified_name(fn) for fn in (st.f, st.in_range) if fn is not None)
    if None in names:
        return functools.partial(_advance, st=st)
    return persistent_jit(functools.partial(_advance_impl, st=st), "solve_pool",
                          (*names, st.method, st.block))


# --------------------------------------------------------------------------- host driver
def solve_batch(f: Callable, x0, args=(), *, settings: BatchSettings = BatchSettings(),
                in_range: Callable | None = None, x_scale=None,
                progress: Callable[[int, int], None] | None = None,
                case_args: tuple = (), case=None, range_args: tuple = ()) -> BatchResult:
    """Solve ``f(x, *args) = 0`` from every start in ``x0``; never raises for a bad start.

    With ``case_args`` (a tuple of PyTrees whose leaves all have a leading *case* axis of
    length M) and ``case`` ((N,) ints in [0, M), default 0), start i solves
    ``f(x, *args, *case_args[case[i]])``: many problems of one shape share the pool, and
    lanes of different cases mix in it. The case axis is padded to a power of two (at
    least 16), so other values, or any M up to the same power, reuse the compiled pool.

    ``f`` maps ``x`` (n,) to (n,) and must be a pure JAX function; pass the same function
    object on each call to reuse the compiled pool (``args`` are traced, so they may change).
    ``x0`` is an (N, n) array or an iterable of (m_i, n) chunks, read lazily (an object
    with an ``n_total`` attribute, such as :class:`eqscan.multistart.starts.StartChunks`,
    tells ``progress`` the total). ``in_range(x, *range_args) -> bool`` marks the valid
    domain (``range_args`` traced, like ``args``); trial points outside it are rejected
    (see ``max_bad_trials``). ``x_scale`` (n,) makes
    ``z = x / x_scale`` of order one; the tests on ``gtol`` and ``x_max`` and the damping
    act on ``z``. ``progress(done, total)`` is called from the host after each call
    (``total`` counts the starts read so far when the input does not say).

    Memory: the pool holds ``pool_size`` lanes of O(n^2) each; results take O(N n).
    An (N, n) array is solved by ``settings.threads`` pools at once (module docstring).
    """
    options = dict(settings=settings, in_range=in_range, x_scale=x_scale,
                   case_args=case_args, range_args=range_args)
    bounds = thread_shares(x0, settings)
    if len(bounds) <= 1:
        return _drive(pool_rounds(f, x0, args, **options, progress=progress, case=case))
    x0, case = np.asarray(x0, dtype=float), None if case is None else np.asarray(case)
    progress = _summed_progress(progress, len(bounds), x0.shape[0])

    def share(j: int, lo: int, hi: int) -> BatchResult:
        return _drive(pool_rounds(f, x0[lo:hi], args, **options, progress=progress(j),
                                  case=None if case is None else case[lo:hi]))

    contexts = [contextvars.copy_context() for _ in bounds]   # the caller's timing phase
    with ThreadPoolExecutor(len(bounds), thread_name_prefix="eqscan-pool") as ex:
        results = list(ex.map(lambda ctx, *a: ctx.run(share, *a), contexts,
                              range(len(bounds)), *zip(*bounds)))
    return BatchResult(*(np.concatenate([getattr(r, name) for r in results])
                         for name in ("x", "status", "iterations", "residual_norm")))


def prepare_batch(f: Callable, x0, args=(), **options) -> None:
    """Compile (or load) the pool step that :func:`solve_batch` would run for these
    arguments (the same keywords), without solving: e.g. in another thread, ahead of the
    call. The step depends on the shapes, not on the number of starts."""
    options.pop("progress", None)
    rounds = pool_rounds(f, x0, args, **options)
    call = next(rounds)
    rounds.close()
    step = _pool_step(call[-1])
    if hasattr(step, "prepare"):
        step.prepare(*call[:-1])
    else:
        _advance.lower(*call[:-1], st=call[-1]).compile()


def share_bounds(n_starts: int, n_shares: int) -> list[tuple[int, int]]:
    """Contiguous ``(lo, hi)`` ranges covering ``0..n_starts`` in ``n_shares`` near-equal
    parts (the first ``n_starts % n_shares`` one longer); empty parts are dropped."""
    edges = np.linspace(0, n_starts, n_shares + 1).round().astype(int)
    return [(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]


def env_threads() -> int | None:
    """``$EQSCAN_SOLVE_THREADS`` as a count in [1, :data:`_THREADS_HI`], None if unset; a
    :class:`ConfigError` naming it for any other value."""
    env = os.environ.get(THREADS_ENV, "")
    if not env:
        return None
    if not env.isdigit() or not 1 <= int(env) <= _THREADS_HI:
        raise ConfigError(f"${THREADS_ENV} = {env!r}: expected an integer in [1, {_THREADS_HI}]")
    return int(env)


def host_threads(settings: BatchSettings) -> int:
    """``settings.threads``, with 0 resolved: 1 on an accelerator (its pool fills the
    device); on the CPU backend :func:`env_threads` if set (a process that shares the
    cores with others: a test worker, a Ray task), else the usable cores (at most
    :data:`_MAX_THREADS`)."""
    if settings.threads:
        return settings.threads
    if jax.default_backend() != "cpu":
        return 1
    return env_threads() or min(usable_cpus(), _MAX_THREADS)


def eval_block(settings: BatchSettings) -> int:
    """``settings.eval_block``, with 0 resolved: the whole pool on an accelerator (one
    evaluation fills it); on the CPU :data:`_CPU_BLOCK` lanes where ``pool_size`` is a
    multiple of it, else :data:`_EVAL_BLOCK` (a block of 128 lanes amortises XLA:CPU's
    per-kernel launches over 4x the lanes of 32: the multistart ~10 % faster, the same
    bits on the F-16 problem, docs/performance.md)."""
    if settings.eval_block:
        return settings.eval_block
    if jax.default_backend() != "cpu":
        return settings.pool_size
    return _CPU_BLOCK if settings.pool_size % _CPU_BLOCK == 0 else _EVAL_BLOCK


def thread_shares(x0, settings: BatchSettings) -> list[tuple[int, int]]:
    """The shares of an (N, n) array for :func:`host_threads` pools, each of at least two
    pools' worth of starts; one share for fewer starts or lazily read chunks."""
    if not isinstance(x0, (np.ndarray, jax.Array)) or np.ndim(x0) != 2:
        return [(0, -1)]
    return share_bounds(np.shape(x0)[0], n_shares(np.shape(x0)[0], settings))


def n_shares(n_starts: int, settings: BatchSettings) -> int:
    """How many shares :func:`thread_shares` cuts ``n_starts`` starts into: one per
    :func:`host_threads` pool, each at least two pools' worth (at least one share)."""
    return max(min(host_threads(settings), n_starts // (2 * settings.pool_size)), 1)


def _summed_progress(progress, n_shares: int, total: int):
    """Per share j, a ``progress(done, total)`` callback reporting the sum over shares to
    ``progress`` (serialised: the shares call it from their threads); None if none."""
    if progress is None:
        return lambda j: None
    done, lock = [0] * n_shares, threading.Lock()

    def of(j: int):
        def report(d: int, _total: int) -> None:
            with lock:
                done[j] = d
                progress(sum(done), total)
        return report
    return of


def _drive(rounds: Generator[tuple, _Pool, BatchResult]) -> BatchResult:
    """Run a :func:`pool_rounds` loop on the default device."""
    call = next(rounds)
    while True:
        try:
            call = rounds.send(_pool_step(call[-1])(*call[:-1]))
        except StopIteration as finished:
            return finished.value


POOL_ARGS = 7   # the first 7 arguments of _advance_impl are one pool's; the rest are shared


def pool_rounds(f: Callable, x0, args=(), *, settings: BatchSettings = BatchSettings(),
                in_range: Callable | None = None, x_scale=None,
                progress: Callable[[int, int], None] | None = None,
                case_args: tuple = (), case=None, range_args: tuple = ()
                ) -> Generator[tuple, _Pool, BatchResult]:
    """:func:`solve_batch`'s host loop as a generator: it yields the arguments of each call
    of the pool step :func:`_advance_impl` (the first :data:`POOL_ARGS` belong to this
    pool, the others are the same for every pool of one problem), is sent the
    :class:`_Pool` that call returned, and returns the :class:`BatchResult`. One loop is
    driven by :func:`solve_batch`; :mod:`eqscan.solve.sharded` drives one per device.
    """
    feed = _Feed(x0)
    n, s = feed.n, settings
    scale = np.ones(n) if x_scale is None else np.broadcast_to(
        np.asarray(x_scale, dtype=float), (n,)).copy()
    case_args, case_of = _case_table(case_args, case, feed.total)
    row0 = jax.tree.map(lambda a: a[0], case_args)
    check_square(_output_shape(f, n, *_abstract((args, row0))), n, "solve_batch")
    st, tl = _Static(f, in_range, s.method, eval_block(s)), _Tols.of(s)
    c = s.pool_size
    lanes, owner = _empty_lanes(c, n, s.method), np.full(c, -1, np.int64)
    out, busy, done = _Results(n, feed.total), 0, 0
    while True:
        idx, starts = feed.peek(_QUEUE * c)
        if idx.size == 0 and busy == 0:
            break
        queue_z, queue_idx = np.zeros((_QUEUE * c, n)), np.full(_QUEUE * c, -1, np.int64)
        queue_z[:idx.size], queue_idx[:idx.size] = starts / scale, idx
        queue_case = np.zeros(_QUEUE * c, np.int32)
        queue_case[:idx.size] = case_of(idx)
        p = yield (lanes, owner, queue_z, queue_idx, queue_case, np.int32(idx.size),
                   np.bool_(feed.has_more(idx.size)), np.int32(s.iters_per_call), scale,
                   args, case_args, range_args, tl, st)
        lanes, owner = p.lanes, p.owner
        taken, n_out, *rec = jax.device_get((p.taken, p.n_out, p.out_idx, p.out_z,
                                             p.out_status, p.out_it, p.out_res))
        rec = [r[:n_out] for r in rec]      # slice on the host: no new shapes to compile
        out.put(rec[0], rec[1] * scale, *rec[2:])
        feed.consume(taken)
        busy += taken - n_out
        done += n_out
        if progress is not None and n_out:
            progress(done, feed.total if feed.total is not None else feed.read)
    return out.result(feed.read)


def _abstract(tree) -> tuple:
    """(treedef, leaf shapes and dtypes) of ``tree``: what tracing ``f`` depends on."""
    leaves, treedef = jax.tree.flatten(tree)
    return treedef, tuple(jax.ShapeDtypeStruct(np.shape(a), jnp.result_type(a)) for a in leaves)


@functools.lru_cache(maxsize=64)
def _output_shape(f: Callable, n: int, treedef, leaves: tuple) -> tuple:
    """Shape of ``f(x, *args, *row)`` for x (n,) and the abstract ``(args, row)``: traced
    once per residual and argument structure, and for a module-level residual of eqscan
    kept across processes (:func:`eqscan._traced.kept_value`: a trace of the F-16 model
    takes 0.3-0.6 s, in a warm run that traces nothing else)."""
    def trace() -> tuple:
        args, row = jax.tree.unflatten(treedef, leaves)
        return tuple(jax.eval_shape(lambda x, a, r: f(x, *a, *r),
                                    jax.ShapeDtypeStruct((n,), float), args, row).shape)
    name = qualified_name(f)
    if name is None:
        return trace()
    return kept_value("output_shape", (name, n, str(treedef), repr(leaves)), trace)


def _case_table(case_args: tuple, case, total: int | None):
    """``case_args`` with the case axis padded to a power of two >= ``_MIN_CASES`` (last
    row repeated), and a map from start indices to their case; checks shapes and indices."""
    leaves = jax.tree.leaves(case_args)
    sizes = {np.shape(a)[0] if np.ndim(a) else None for a in leaves}
    if len(sizes) > 1 or None in sizes:
        raise ValueError(f"solve_batch: every leaf of case_args needs the same leading case "
                         f"axis, got shapes {sorted({np.shape(a) for a in leaves})}")
    m = sizes.pop() if sizes else 1
    pad = max(1 << (m - 1).bit_length(), _MIN_CASES) - m
    padded = jax.tree.map(lambda a: np.concatenate([np.asarray(a), np.repeat(
        np.asarray(a)[-1:], pad, axis=0)]), case_args)
    if case is None:
        return padded, lambda idx: np.zeros(idx.size, np.int32)
    case = np.asarray(case)
    if case.ndim != 1 or (total is not None and case.size != total):
        raise ValueError(f"solve_batch: case must have shape ({total},), got {case.shape}")
    if case.size and (not np.issubdtype(case.dtype, np.integer) or case.min() < 0
                      or case.max() >= m):
        raise ValueError(f"solve_batch: case indices must be integers in [0, {m}), got "
                         f"{case.min()}..{case.max()}")
    case = case.astype(np.int32)
    return padded, lambda idx: case[idx]


class _Feed:
    """Starts from an array or an iterable of chunks, handed out in order, read lazily."""

    def __init__(self, x0):
        if isinstance(x0, (np.ndarray, jax.Array)):
            arr = np.asarray(x0, dtype=float)
            if arr.ndim != 2:
                raise ValueError(f"solve_batch: x0 must have shape (N, n), got {arr.shape}")
            self.total, chunks = arr.shape[0], iter([arr])
        else:
            self.total, chunks = getattr(x0, "n_total", None), iter(x0)
        self._chunks: Iterator[np.ndarray] = chunks
        self._buf = np.zeros((0, 0))
        self.read = 0          # starts consumed so far
        if not self._fill(1):
            raise ValueError("solve_batch: x0 holds no starts")
        self.n = self._buf.shape[1]

    def _fill(self, m: int) -> bool:
        """Read chunks until at least ``m`` starts are buffered; False if there are fewer."""
        parts = [self._buf] if self._buf.size else []
        have = self._buf.shape[0]
        while have < m:
            chunk = next(self._chunks, None)
            if chunk is None:
                break
            chunk = np.asarray(chunk, dtype=float)
            if chunk.ndim != 2 or (parts and chunk.shape[1] != parts[0].shape[1]):
                raise ValueError(f"solve_batch: chunk of shape {chunk.shape} does not match")
            parts.append(chunk)
            have += chunk.shape[0]
        if parts:
            self._buf = np.concatenate(parts) if len(parts) > 1 else parts[0]
        return have >= m

    def peek(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """Indices and values of up to ``m`` next starts, not yet consumed."""
        self._fill(m)
        starts = self._buf[:m]
        return np.arange(self.read, self.read + starts.shape[0]), starts

    def has_more(self, m: int) -> bool:
        """Whether more than ``m`` starts remain."""
        return self._fill(m + 1)

    def consume(self, m: int) -> None:
        self._buf = self._buf[m:]
        self.read += m


class _Results:
    """Host arrays of the results, grown by doubling when the total is not known."""

    def __init__(self, n: int, total: int | None):
        self._cap = total if total is not None else 1 << 12
        self.x = np.full((self._cap, n), np.nan)
        self.status = np.full(self._cap, -1, np.int8)
        self.it = np.zeros(self._cap, np.int32)
        self.res = np.full(self._cap, np.nan)

    def put(self, idx, x, status, it, res):
        if idx.size and idx.max() >= self._cap:
            self._grow(int(idx.max()) + 1)
        self.x[idx], self.status[idx], self.it[idx], self.res[idx] = x, status, it, res

    def _grow(self, need: int):
        cap = max(need, 2 * self._cap)
        for name in ("x", "status", "it", "res"):
            old = getattr(self, name)
            new = np.empty((cap,) + old.shape[1:], old.dtype)
            new[:old.shape[0]] = old
            setattr(self, name, new)
        self._cap = cap

    def result(self, count: int) -> BatchResult:
        return BatchResult(self.x[:count], self.status[:count], self.it[:count],
                           self.res[:count])
