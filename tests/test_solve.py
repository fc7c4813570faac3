"""Generic solvers on manufactured problems with known roots (eqscan.solve)."""

import itertools
import os

import eqscan  # noqa: F401  (float64)
from eqscan._compile import jit
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._settings import ConfigError
from eqscan.solve import (FLAG_MEANINGS, FLAG_VALUES, STATUS_MEANINGS, BatchSettings, Status,
                          newton, solve_batch)
from eqscan.solve.batched import (THREADS_ENV, eval_block, host_threads, share_bounds,
                                   thread_shares)
from eqscan.solve.newton import cho_solve_small, lu_solve_small, normal_equations

N_DIM = 8
ROOTS_1D = np.array([-1.0, 0.5, 1.0])
MIX = np.eye(N_DIM) + 0.5 * np.random.default_rng(7).normal(size=(N_DIM, N_DIM)) / np.sqrt(N_DIM)


def separable(x, mix):
    """``mix @ g(x)``, g_i = (x_i^2 - 1)(x_i - 0.5): roots are {-1, 0.5, 1}^8 (6561)."""
    return mix @ ((x**2 - 1.0) * (x - 0.5))


def nearest_root(x):
    return ROOTS_1D[np.argmin(np.abs(x[..., None] - ROOTS_1D), axis=-1)]


def cubic_with_local_min(x):
    """Root x0 = -2.1038 (outside x0 >= -2), local minimum of |f| at x0 = 1 (|f| = 1)."""
    return jnp.stack([x[0] ** 3 - 3.0 * x[0] + 3.0, x[1]])


def x0_at_least_minus_2(x):
    return x[0] >= -2.0


def inconsistent_linear(x):
    """Jacobian [[1, 1], [2, 2]] everywhere and no root."""
    s = x[0] + x[1]
    return jnp.stack([s - 1.0, 2.0 * s + 1.0])


def same_result(a, b):
    return all(np.array_equal(getattr(a, k), getattr(b, k))
               for k in ("x", "status", "iterations", "residual_norm"))


@pytest.fixture(scope="module")
def separable_starts():
    rng = np.random.default_rng(3)
    roots = np.array(list(itertools.product(ROOTS_1D, repeat=N_DIM)))
    near = roots + rng.uniform(-0.1, 0.1, roots.shape)
    far = rng.uniform(-2.0, 2.0, (3000, N_DIM))
    return roots, np.concatenate([near, far])


@pytest.fixture(scope="module")
def separable_result(separable_starts):
    return solve_batch(separable, separable_starts[1], (jnp.asarray(MIX),),
                       settings=BatchSettings(tol=1e-12, pool_size=64))


# --------------------------------------------------------------------------- solve_batch
def test_batch_finds_every_root_and_nothing_else(separable_starts, separable_result):
    roots, starts = separable_starts
    r = separable_result
    assert r.x.shape == starts.shape and r.status.dtype == np.int8
    ok = r.status == Status.CONVERGED
    assert ok[:len(roots)].all()
    err = np.abs(r.x[ok] - nearest_root(r.x[ok])).max(axis=1)
    assert err.max() <= 1e-10                      # no spurious "root"
    assert r.residual_norm[ok].max() <= 1e-12
    found = {tuple(v) for v in nearest_root(r.x[ok])}
    assert found == {tuple(v) for v in roots}      # all 6561


def test_batch_same_results_for_any_chunking_and_pool(separable_starts, separable_result):
    starts = separable_starts[1][::3]
    args = (jnp.asarray(MIX),)
    one = solve_batch(separable, starts, args, settings=BatchSettings(tol=1e-12, pool_size=64))
    chunks = (c for c in np.array_split(starts, 7))   # generator: total not known up front
    seven = solve_batch(separable, chunks, args,
                        settings=BatchSettings(tol=1e-12, pool_size=96, iters_per_call=5))
    again = solve_batch(separable, starts, args, settings=BatchSettings(tol=1e-12, pool_size=64))
    assert same_result(one, seven) and same_result(one, again)
    full = separable_result          # the same starts inside a larger batch
    assert np.array_equal(full.x[::3], one.x) and np.array_equal(full.status[::3], one.status)


def test_batch_same_bits_for_any_evaluation_block(separable_starts):
    """f is evaluated in blocks of eval_block lanes; each lane's arithmetic is its own, so
    blocks of 32, 64, 128 and the whole pool of 256 give the same bits (the CPU default is
    128, an accelerator's the whole pool)."""
    starts = separable_starts[1][::2]
    args = (jnp.asarray(MIX),)
    solve = lambda block: solve_batch(separable, starts, args, settings=BatchSettings(
        tol=1e-12, pool_size=256, eval_block=block, threads=1))
    ref = solve(32)
    assert (ref.status == Status.CONVERGED).sum() > 3000
    for block in (64, 128, 256, 0):
        assert same_result(ref, solve(block)), block


def test_eval_block_resolution_and_checks(monkeypatch):
    """eval_block = 0: 128 on the CPU where the pool is a multiple of it, else 32; the
    whole pool on an accelerator; an explicit block is kept; a block that is not a
    multiple of 32 dividing the pool is refused, naming the key."""
    assert eval_block(BatchSettings()) == 128
    assert eval_block(BatchSettings(pool_size=512)) == 128
    assert eval_block(BatchSettings(pool_size=64)) == 32
    assert eval_block(BatchSettings(pool_size=384)) == 128
    assert eval_block(BatchSettings(pool_size=96)) == 32
    assert eval_block(BatchSettings(pool_size=256, eval_block=64)) == 64
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert eval_block(BatchSettings(pool_size=65536)) == 65536
    assert eval_block(BatchSettings(pool_size=65536, eval_block=1024)) == 1024
    for bad in (48, 96, 512):
        with pytest.raises(ConfigError, match=f"solve.eval_block = {bad}"):
            BatchSettings(pool_size=256, eval_block=bad)


def test_batch_threads_give_the_same_bits_with_cases_and_progress(separable_starts):
    """Pools driven from several host threads, each on a contiguous share: the same bits as
    one pool, per-start case indices kept with their starts, progress summed over shares."""
    starts = separable_starts[1][:1500]
    mixes = (jnp.stack([jnp.asarray(MIX), jnp.asarray(MIX.T)]),)
    case = np.arange(len(starts)) % 2
    solve = lambda threads, **kw: solve_batch(
        separable, starts, case_args=mixes, case=case,
        settings=BatchSettings(tol=1e-12, pool_size=64, threads=threads), **kw)
    calls = []
    one, three = solve(1), solve(3, progress=lambda done, total: calls.append((done, total)))
    assert same_result(one, three)
    assert (one.status == Status.CONVERGED).sum() > 300
    assert calls[-1] == (1500, 1500) and all(a[0] <= b[0] for a, b in zip(calls, calls[1:]))
    odd = solve_batch(separable, starts[1::2], (jnp.asarray(MIX.T),),
                      settings=BatchSettings(tol=1e-12, pool_size=64, threads=1))
    assert np.array_equal(odd.x, three.x[1::2])        # case 1 is the transposed mix
    # shares hold at least two pools' worth of starts; fewer starts run in one pool
    assert len(thread_shares(starts, BatchSettings(pool_size=64, threads=3))) == 3
    assert len(thread_shares(starts[:255], BatchSettings(pool_size=64, threads=3))) == 1
    assert share_bounds(10, 3) == [(0, 3), (3, 7), (7, 10)]


def test_threads_zero_takes_the_environment_else_the_cores(monkeypatch):
    """threads = 0 resolves to $EQSCAN_SOLVE_THREADS when set (a process sharing its
    cores), else to the usable cores, at most 4; an explicit count wins over both."""
    monkeypatch.delenv(THREADS_ENV, raising=False)
    cores = len(os.sched_getaffinity(0))
    assert host_threads(BatchSettings()) == max(1, min(cores, 4))
    monkeypatch.setenv(THREADS_ENV, "3")
    assert host_threads(BatchSettings()) == 3 and host_threads(BatchSettings(threads=2)) == 2
    monkeypatch.setenv(THREADS_ENV, "3.5")
    with pytest.raises(ConfigError, match=r"\$EQSCAN_SOLVE_THREADS = '3.5'"):
        host_threads(BatchSettings())


def test_batch_local_min_out_of_range_and_diverged():
    starts = np.array([[1.5, 0.2], [0.5, -1.0], [3.0, 0.0],      # -> local minimum x0 = 1
                       [-1.5, 0.3],                              # -> root beyond x0 = -2
                       [-3.0, 0.0],                              # starts out of range
                       [0.5, np.inf]])                           # non-finite residual
    r = solve_batch(cubic_with_local_min, starts, in_range=x0_at_least_minus_2)
    assert list(r.status) == [Status.LOCAL_MIN] * 3 + [Status.OUT_OF_RANGE] * 2 + [Status.DIVERGED]
    assert np.allclose(r.x[:3, 0], 1.0, atol=1e-2) and np.all(r.residual_norm[:3] > 0.99)
    assert r.x[3, 0] >= -2.0 and r.iterations[4] == 0 and r.iterations[5] == 0
    blow_up = solve_batch(cubic_with_local_min, starts[2:3], in_range=x0_at_least_minus_2,
                          settings=BatchSettings(x_max=2.0))
    assert blow_up.status[0] == Status.DIVERGED


def x0_at_least(x, lo):
    return x[0] >= lo


@pytest.mark.parametrize("method", ["lm", "newton"])
def test_range_args_are_data_and_give_the_closures_bits(method):
    """in_range(x, *range_args) with the bound as data: the same bits as the bound closed
    over as a constant, for two bounds through one compiled pool."""
    starts = np.array([[1.5, 0.2], [0.5, -1.0], [-1.5, 0.3], [-3.0, 0.0], [-2.05, 0.1]])
    s = BatchSettings(method=method)
    for lo in (-2.0, -2.2):
        got = solve_batch(cubic_with_local_min, starts, settings=s, in_range=x0_at_least,
                          range_args=(jnp.float64(lo),))
        ref = solve_batch(cubic_with_local_min, starts, settings=s,
                          in_range=lambda x, lo=lo: x[0] >= lo)
        for name in ("x", "status", "iterations", "residual_norm"):
            np.testing.assert_array_equal(getattr(got, name), getattr(ref, name))
    # with the wider bound the root x0 = -2.1038 is inside and found from the fourth start
    assert got.status[2] == Status.CONVERGED and abs(got.x[2, 0] + 2.1038) < 1e-3


def test_prepare_batch_compiles_ahead_so_the_solve_only_runs():
    """prepare_batch (in another thread) compiles the pool for the arguments' shapes; the
    later solve_batch, with another number of starts, compiles nothing and gives the bits
    of a pool that was not prepared."""
    from eqscan.background import Background
    from eqscan.solve.batched import prepare_batch
    from eqscan.timings import Timings

    def shifted(x, c):
        return jnp.stack([x[0] ** 3 - c, x[1] - x[0]])
    starts = np.array([[1.0, 0.0], [2.0, 1.0], [0.5, 0.5]])
    options = dict(settings=BatchSettings(method="newton", pool_size=96), case_args=(
        np.array([2.0, 3.0]),), case=np.array([0, 1, 1]))
    t = Timings()
    with t.phase("ahead"):
        Background(lambda stop: prepare_batch(shifted, starts[:1], **{
            **options, "case": np.array([0])}), "test-prepare").result()
    with t.phase("call"):
        got = solve_batch(shifted, starts, **options)
    ahead, call = t.phases
    assert ahead.compile_s > 0 and call.compile_s == 0
    ref = solve_batch(lambda x, c: shifted(x, c), starts, **options)     # another program
    np.testing.assert_array_equal(got.x, ref.x)
    np.testing.assert_allclose(got.x[:, 0], np.cbrt([2.0, 3.0, 3.0]), rtol=1e-12)


def test_batch_stall_window_stops_slow_starts_early_and_keeps_roots():
    """A start that creeps towards the local minimum stops after one stall window (its
    |f| no longer halves) instead of waiting for the gradient test; a root is unaffected.
    Same compiled pool as above: the window is traced data."""
    starts = np.array([[1.5, 0.2], [3.0, 0.0], [-1.5, 0.3]])     # the last -> root -2.1038
    plain = solve_batch(cubic_with_local_min, starts, settings=BatchSettings(gtol=0.0))
    early = solve_batch(cubic_with_local_min, starts,
                        settings=BatchSettings(gtol=0.0, stall_window=6))
    assert list(early.status) == [Status.MAX_ITER] * 2 + [Status.CONVERGED]
    assert np.all(early.iterations[:2] <= 12) and np.all(plain.iterations[:2] > 12)
    assert plain.status[2] == Status.CONVERGED and np.array_equal(early.x[2], plain.x[2])


def test_batch_newton_reports_singular_jacobian():
    r = solve_batch(inconsistent_linear, np.array([[0.3, 0.2], [5.0, -1.0]]),
                    settings=BatchSettings(method="newton"))
    assert list(r.status) == [Status.SINGULAR] * 2 and list(r.iterations) == [0, 0]


def test_batch_newton_method_solves_separable_system(separable_starts):
    roots, starts = separable_starts
    r = solve_batch(separable, starts[:500], (jnp.asarray(MIX),),
                    settings=BatchSettings(method="newton", tol=1e-12, pool_size=64))
    ok = r.status == Status.CONVERGED
    assert ok.all()
    assert np.abs(r.x[ok] - nearest_root(r.x[ok])).max() <= 1e-10


def test_batch_progress_and_scale(separable_starts, separable_result):
    starts = separable_starts[1][:700]
    calls = []
    r = solve_batch(separable, starts, (jnp.asarray(MIX),), x_scale=np.linspace(0.5, 4.0, 8),
                    settings=BatchSettings(tol=1e-12, pool_size=64),
                    progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (700, 700) and all(a[0] <= b[0] for a, b in zip(calls, calls[1:]))
    ok = r.status == Status.CONVERGED
    assert ok[:500].all() and np.abs(r.x[ok] - nearest_root(r.x[ok])).max() <= 1e-10


def test_batch_rejects_bad_input_with_the_value():
    with pytest.raises(ValueError, match=r"shape \(3,\).*got \(1,\)"):
        solve_batch(lambda x: x[:1], np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"\(N, n\)"):
        solve_batch(separable, np.zeros(8))
    for bad in (dict(pool_size=100), dict(method="bfgs"), dict(tol=-1.0), dict(max_iter=0)):
        with pytest.raises(ConfigError, match="solve." + next(iter(bad))):
            BatchSettings(**bad)


# --------------------------------------------------------------------------- newton
def circle_hyperbola(x):
    return jnp.stack([x[0] ** 2 + x[1] ** 2 - 4.0, x[0] * x[1] - 1.0])


def test_newton_converges_quadratically_to_1e13():
    run = jit(lambda x0, k, tol: newton(circle_hyperbola, x0, tol=tol, max_iter=k))
    x0 = jnp.array([2.0, 0.3])
    res = [float(run(x0, k, 0.0).residual_norm) for k in range(1, 9)]
    pairs = [(a, b) for a, b in zip(res, res[1:]) if 1e-14 < b and a < 1e-1]
    assert len(pairs) >= 2 and all(b <= 10.0 * a * a for a, b in pairs)
    sol = run(x0, 50, 1e-13)
    assert sol.status == Status.CONVERGED and sol.residual_norm <= 1e-13


def test_newton_jit_vmap_and_eager_agree():
    starts = jnp.array([[2.0, 0.3], [0.3, 2.0], [-2.0, -0.5], [1.0, 1.0]])
    batch = jit(jax.vmap(lambda x0: newton(circle_hyperbola, x0)))(starts)
    for i in (2,):
        one = newton(circle_hyperbola, starts[i])
        assert int(one.status) == int(batch.status[i]) == Status.CONVERGED
        assert int(one.iterations) == int(batch.iterations[i])
        np.testing.assert_allclose(one.x, batch.x[i], rtol=0, atol=1e-14)
    assert np.all(np.abs(circle_hyperbola(batch.x[0])) <= 1e-12)


def test_newton_statuses():
    def f_log(x):
        return jnp.log(x) - 1.0
    out = jax.vmap(lambda x0: newton(cubic_with_local_min, x0, in_range=x0_at_least_minus_2))(
        jnp.array([[1.5, 0.1], [-1.5, 0.0], [-3.0, 0.0]]))
    assert list(out.status) == [Status.LOCAL_MIN] + [Status.OUT_OF_RANGE] * 2
    assert out.x[1, 0] >= -2.0 and out.iterations[2] == 0
    assert newton(inconsistent_linear, jnp.array([0.3, 0.2])).status == Status.SINGULAR
    assert newton(f_log, jnp.array([-1.0])).status == Status.DIVERGED
    with pytest.raises(ValueError, match=r"shape \(2,\).*got \(1,\)"):
        newton(lambda x: x[:1], jnp.zeros(2))


# --------------------------------------------------------------------------- pieces
@pytest.mark.parametrize("n", [1, 3, 8])
def test_small_linear_algebra_matches_numpy(n):
    rng = np.random.default_rng(n)
    a = rng.normal(size=(5, n, n)) + 3.0 * np.eye(n)
    b = rng.normal(size=(5, n))
    x, ratio = lu_solve_small(jnp.asarray(a), jnp.asarray(b))
    np.testing.assert_allclose(x, np.linalg.solve(a, b[..., None])[..., 0], rtol=1e-12)
    assert np.all((ratio > 0) & (ratio <= 1))
    ata, atb = normal_equations(jnp.asarray(a), jnp.asarray(b))
    np.testing.assert_allclose(ata, np.einsum("bki,bkj->bij", a, a), rtol=1e-13)
    np.testing.assert_allclose(atb, np.einsum("bki,bk->bi", a, b), rtol=1e-13, atol=1e-13)
    spd = np.asarray(ata) + np.eye(n)
    np.testing.assert_allclose(cho_solve_small(jnp.asarray(spd), jnp.asarray(b)),
                               np.linalg.solve(spd, b[..., None])[..., 0], rtol=1e-11)
    assert lu_solve_small(jnp.zeros((n, n)), jnp.ones(n))[1] == 0.0


def test_status_meanings_cover_every_code():
    assert set(STATUS_MEANINGS) == {int(s) for s in Status}
    assert FLAG_VALUES.dtype == np.int8 and len(FLAG_MEANINGS.split()) == len(Status)
    assert all(" " not in m for m in STATUS_MEANINGS.values())
