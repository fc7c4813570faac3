"""Newton's method for one square system ``f(x) = 0``, with a backtracking line search.

Pure and jittable: ``jax.vmap(lambda x0: newton(f, x0))`` solves many starts, though a
vmapped loop runs until its slowest start stops (use :func:`eqscan.solve.solve_batch`
for large batches). Used to refine zero crossings and to verify equilibria.

The small dense linear algebra (``n <= 10``) is chosen by measurement: Cholesky and the
normal equations are written out element by element (faster than ``jnp.linalg`` on batches
of small matrices on CPU, and the same floating-point operations whatever the batch size);
LU uses LAPACK, which matched or beat an unrolled elimination with pivoting.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from eqscan.solve.status import FRESH, RUNNING, Status

_ARMIJO = 1e-4          # sufficient decrease of |f|^2 along the step
_MAX_HALVINGS = 40      # line-search trials per Newton step
SING_TOL = 1e-14        # SINGULAR when min |u_kk| / max |u_kk| of the LU of J is below this


class Solution(NamedTuple):
    """Result of :func:`newton` (a PyTree, so it vmaps)."""

    x: jax.Array                  # (n,) last iterate
    status: jax.Array             # () int8, a :class:`Status` code
    iterations: jax.Array         # () int32, Newton steps taken
    residual_norm: jax.Array      # () max_i |f_i(x)|


# --------------------------------------------------------------------------- linear algebra
def lu_solve_small(a: jax.Array, b: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Solve ``a x = b`` by LU with partial pivoting (LAPACK ``getrf``, one matrix at a time).

    ``a`` (..., n, n), ``b`` (..., n). Returns ``x`` and the pivot ratio
    ``min_k |u_kk| / max_k |u_kk|`` (0 for an exactly singular ``a``; ``x`` is then non-finite).
    For n = 8 this measured as fast as an unrolled elimination and beat it for larger batches.
    """
    lu, piv = jax.scipy.linalg.lu_factor(a)
    x = jax.scipy.linalg.lu_solve((lu, piv), b[..., None])[..., 0]
    d = jnp.abs(jnp.diagonal(lu, axis1=-2, axis2=-1))
    ratio = jnp.min(d, axis=-1) / jnp.max(d, axis=-1)
    return x, jnp.where(jnp.isfinite(ratio), ratio, 0.0)


def cho_solve_small(m: jax.Array, b: jax.Array) -> jax.Array:
    """Solve ``m x = b`` for symmetric positive definite ``m`` (..., n, n) by unrolled Cholesky.

    Measured 2-8x faster than ``jnp.linalg.solve`` or ``cho_factor``/``cho_solve`` on
    batches of 1024-16384 matrices with n = 8 (2-core CPU, JAX 0.10.2).
    """
    n = m.shape[-1]
    low = [[None] * n for _ in range(n)]
    for j in range(n):
        d = jnp.sqrt(m[..., j, j] - sum(low[j][k] * low[j][k] for k in range(j)))
        low[j][j] = d
        inv = 1.0 / d
        for i in range(j + 1, n):
            low[i][j] = (m[..., i, j] - sum(low[i][k] * low[j][k] for k in range(j))) * inv
    y = [None] * n
    for i in range(n):
        y[i] = (b[..., i] - sum(low[i][k] * y[k] for k in range(i))) / low[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(low[k][i] * x[k] for k in range(i + 1, n))) / low[i][i]
    return jnp.stack(x, axis=-1)


def normal_equations(jac: jax.Array, f: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``(J^T J, J^T f)`` for ``jac`` (..., n, n), ``f`` (..., n), summed in a fixed order."""
    n = jac.shape[-1]
    col = [[jac[..., k, i] for k in range(n)] for i in range(n)]     # col[i][k] = J_ki
    a = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i, n):
            a[i][j] = a[j][i] = sum(col[i][k] * col[j][k] for k in range(n))
    g = [sum(col[i][k] * f[..., k] for k in range(n)) for i in range(n)]
    return jnp.stack([jnp.stack(r, -1) for r in a], -2), jnp.stack(g, -1)


# --------------------------------------------------------------------------- helpers
def row_dot(a: jax.Array, b: jax.Array) -> jax.Array:
    """``sum_k a[..., k] b[..., k]`` added left to right: XLA may reorder ``jnp.sum`` by
    shape (it did above ~500 rows), which would make a lane's result depend on the batch."""
    out = a[..., 0] * b[..., 0]
    for k in range(1, a.shape[-1]):
        out = out + a[..., k] * b[..., k]
    return out


def residual_and_jacobian(fz: Callable[[jax.Array], jax.Array]):
    """``z -> (J(z), f(z))`` by forward-mode autodiff, sharing the primal evaluation (``f``
    is traced once: its value is both the differentiated output and the aux)."""
    def twice(z):
        r = fz(z)
        return r, r
    return jax.jacfwd(twice, has_aux=True)


def scaled_problem(f, args, x_scale, n: int):
    """The residual in scaled variables ``z = x / x_scale`` and the scale as an (n,) array."""
    scale = jnp.ones(n) if x_scale is None else jnp.broadcast_to(
        jnp.asarray(x_scale, dtype=float), (n,))
    return (lambda z: f(z * scale, *args)), scale


def check_square(f_shape, n: int, who: str) -> None:
    if tuple(f_shape) != (n,):
        raise ValueError(f"{who}: f(x) must return shape ({n},) for x of shape ({n},), "
                         f"got {tuple(f_shape)}")


def stationary(g_inf, cost, gtol):
    """``|J^T f|_inf <= gtol |f|_2^2``: no first-order decrease over a unit scaled step."""
    return g_inf <= gtol * 2.0 * cost


# --------------------------------------------------------------------------- Newton
class _State(NamedTuple):
    z: jax.Array        # (n,) current point, scaled
    f: jax.Array        # (n,) f there
    jac: jax.Array      # (n, n) J there
    it: jax.Array       # () int32 Newton steps taken
    status: jax.Array   # () int32: FRESH (x0 not yet evaluated), RUNNING or a Status


def newton(f: Callable, x0, args=(), *, tol: float = 1e-12, max_iter: int = 50,
           gtol: float = 1e-8, x_max: float = 1e8, x_scale=None,
           in_range: Callable | None = None) -> Solution:
    """Solve ``f(x, *args) = 0`` (``n`` equations, ``n`` unknowns) from ``x0`` (n,).

    Each step solves ``J(x) dx = -f(x)`` (``J`` by ``jax.jacfwd``) and backtracks along
    ``dx`` (quadratic interpolation, factors 0.1-0.5) until ``|f|^2`` decreases by the
    Armijo fraction; a trial where ``f`` is non-finite or ``in_range(x)`` is false is
    shortened too. Stops with a :class:`Status`: CONVERGED when ``max|f| <= tol``;
    LOCAL_MIN when ``|J^T f|_inf <= gtol |f|_2^2`` in ``z = x / x_scale``; SINGULAR when
    the LU pivot ratio of ``J`` is below ``SING_TOL``; DIVERGED when ``max|z| > x_max``
    or every trial is non-finite; OUT_OF_RANGE when ``x0`` or every trial is out of range;
    MAX_ITER after ``max_iter`` steps or when the line search fails elsewhere (LOCAL_MIN
    if there ``|J^T f|_inf <= sqrt(gtol) |f|_2^2``).

    The program holds one copy of ``f`` and ``J`` (the first iteration of the loop
    evaluates them at ``x0``) and one of ``f`` (the line search's trials, the full step
    first, in one loop): a separate start and first trial held two of each, which took
    2.2× as long to compile for the F-16 model under ``vmap``.
    """
    x0 = jnp.asarray(x0, dtype=float)
    if x0.ndim != 1:
        raise ValueError(f"newton: x0 must have shape (n,), got {x0.shape}")
    n = x0.shape[0]
    fz, scale = scaled_problem(f, args, x_scale, n)
    check_square(jax.eval_shape(fz, x0).shape, n, "newton")
    fjac, ok_at = residual_and_jacobian(fz), _range_check(in_range, scale)
    z0 = x0 / scale
    state = _State(z0, _zeros_like_batch(z0, (n,), float),
                   _zeros_like_batch(z0, (n, n), float), _zeros_like_batch(z0, (), jnp.int32),
                   _zeros_like_batch(z0, (), jnp.int32) + FRESH)

    def step(s: _State) -> _State:
        fresh = s.status == FRESH
        dz, ratio = lu_solve_small(s.jac, -s.f)
        singular = ~fresh & ((ratio < SING_TOL) | ~jnp.all(jnp.isfinite(dz)))
        z_t, ls_status = _line_search(fz, ok_at, s.z, s.f, jnp.where(singular, 0.0, dz),
                                      ~singular & ~fresh)
        z_t = jnp.where(fresh, s.z, z_t)
        jac_t, f_t = fjac(z_t)
        it = s.it + (~fresh).astype(jnp.int32)
        usable = jnp.all(jnp.isfinite(f_t)) & jnp.all(jnp.isfinite(jac_t))
        start = jnp.where(ok_at(z_t), jnp.where(usable, RUNNING, Status.DIVERGED),
                          Status.OUT_OF_RANGE)
        st = _classify(jnp.where(fresh, start, RUNNING), f_t, jac_t, it, z_t, tol, gtol,
                       max_iter, x_max)
        near_stationary = stationary(jnp.max(jnp.abs(normal_equations(s.jac, s.f)[1])),
                                     0.5 * row_dot(s.f, s.f), jnp.sqrt(gtol))
        stalled = jnp.where(near_stationary, Status.LOCAL_MIN, Status.MAX_ITER)
        st = jnp.where(fresh | (ls_status == RUNNING), st,
                       jnp.where(ls_status == Status.MAX_ITER, stalled, ls_status))
        new = _State(z_t, f_t, jac_t, it, st.astype(jnp.int32))
        stop_singular = s._replace(status=jnp.int32(Status.SINGULAR))
        return jax.tree.map(lambda a, b: jnp.where(singular, a, b), stop_singular, new)

    s = lax.while_loop(lambda s: (s.status == RUNNING) | (s.status == FRESH), step, state)
    return Solution(s.z * scale, s.status.astype(jnp.int8), s.it, jnp.max(jnp.abs(s.f)))


def _zeros_like_batch(x, shape, dtype):
    """Zeros of ``shape`` that depend on ``x`` (whatever its values), so that under ``vmap``
    they are batched as ``x`` is. The loop's carry is then batched from the start: vmap's
    rule for a while loop otherwise batches the body again until the carry's batching
    settles, which doubled :func:`newton`'s trace time for the F-16 model."""
    return jnp.zeros(shape, dtype) + jnp.where(jnp.isnan(x[0]), 0, 0).astype(dtype)


def _range_check(in_range, scale):
    if in_range is None:
        return lambda z: jnp.bool_(True)
    return lambda z: jnp.asarray(in_range(z * scale), dtype=bool)


def _classify(st, f, jac, it, z, tol, gtol, max_iter, x_max):
    """Status after an accepted step (``st`` carries a status decided earlier)."""
    cost = 0.5 * row_dot(f, f)
    _, g = normal_equations(jac, f)
    st = jnp.where((st == RUNNING) & (it >= max_iter), Status.MAX_ITER, st)
    st = jnp.where((st == RUNNING) & stationary(jnp.max(jnp.abs(g)), cost, gtol),
                   Status.LOCAL_MIN, st)
    st = jnp.where((st == RUNNING) & (jnp.max(jnp.abs(z)) > x_max), Status.DIVERGED, st)
    return jnp.where(jnp.max(jnp.abs(f)) <= tol, Status.CONVERGED, st)


def armijo_accepts(cost, cost_t, alpha):
    """Sufficient decrease of cost = |f|²/2 along a Newton step of length ``alpha``:
    cost(α) ≤ cost(0) (1 − 2 c α), c = 1e-4 (the Newton direction has cost'(0) = −2 cost)."""
    return cost_t <= cost * (1.0 - 2.0 * _ARMIJO * alpha)


def backtrack(cost, cost_t, alpha, usable):
    """The next step length after a rejected trial at ``alpha``: the minimiser of the
    quadratic through cost(0), cost'(0) = −2 cost and cost(alpha), kept in
    [0.1, 0.5] · alpha (0.5 · alpha when the trial is unusable). The one line search of
    :func:`newton` and of the batched Newton (:mod:`eqscan.solve.batched`)."""
    quad = cost * alpha**2 / (cost_t - cost + 2.0 * cost * alpha)
    quad = jnp.where(usable & (quad > 0), quad, 0.5 * alpha)
    return jnp.clip(quad, 0.1 * alpha, 0.5 * alpha)


def _line_search(fz, ok_at, z, f, dz, active):
    """Backtrack from ``z + dz``; returns the trial point and RUNNING, or ``z`` and a status
    (MAX_ITER standing for "no sufficient decrease"). The trials, the full step first,
    are one loop with one evaluation of ``f`` (``k`` = −1 before the first)."""
    cost = 0.5 * row_dot(f, f)

    def accepted(c):
        alpha, z_t, cost_t, inside, finite, k = c
        return (k >= 0) & inside & finite & armijo_accepts(cost, cost_t, alpha)

    def cond(c):
        return active & ~accepted(c) & (c[5] < _MAX_HALVINGS)

    def body(c):
        alpha, z_t, cost_t, inside, finite, k = c
        alpha = jnp.where(k < 0, 1.0, backtrack(cost, cost_t, alpha, inside & finite))
        z_t = z + alpha * dz
        f_t = fz(z_t)
        cost_t = 0.5 * row_dot(f_t, f_t)
        return alpha, z_t, cost_t, ok_at(z_t), jnp.isfinite(cost_t), k + 1

    c = lax.while_loop(cond, body, (jnp.float64(1.0), z, cost, jnp.bool_(True),
                                    jnp.bool_(True), jnp.int32(-1)))
    _, z_t, _, inside, finite, _ = c
    fail = jnp.where(~inside, Status.OUT_OF_RANGE,
                     jnp.where(~finite, Status.DIVERGED, Status.MAX_ITER))
    ok = accepted(c)
    return jnp.where(ok, z_t, z), jnp.where(ok, RUNNING, fail).astype(jnp.int32)
