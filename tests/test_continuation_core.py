"""Pseudo-arclength continuation core on manufactured problems with known branches.

Every problem has an analytic equilibrium curve and analytic folds, Hopf or branch points,
so the tests compare the located points with the exact ones, check that every branch point
solves f = 0, and that results do not depend on the step settings or the direction.
"""

import dataclasses
import time

import eqscan  # noqa: F401  (float64 first)
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._settings import ConfigError
from eqscan.continuation import (END_STATUS_MEANING, STEP_STATUS_MEANING, ContinuationSettings,
                                 EndStatus, StepStatus, continue_branch)

LAM_FOLD = 2.0 / (3.0 * np.sqrt(3.0))   # cubic x^3 - x + lam: folds at (x, lam) = (+-1/sqrt3, +-LAM_FOLD)
P_FOLD = 1.0 / np.sqrt(3.0)


def cubic(x, lam):
    return x ** 3 - x + lam


def _rotation(n, seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(n, n)))
    return jnp.asarray(q)


# 3-D problem f = M g(R x): g1 = y1^3 - y1 + lam, g2 = y2 - y1^2, g3 = y3 + y1 y2 / 2 - sin y1.
# Curve: y1 = p, lam = p - p^3, y2 = p^2, y3 = sin p - p^3 / 2; folds where 3 p^2 = 1.
R3 = _rotation(3, 1)
M3 = jnp.array([[2.0, 0.3, -0.1], [0.2, 1.0, 0.4], [-0.5, 0.1, 1.5]])


def cubic3(x, lam):
    y = R3 @ x
    g = jnp.stack([y[0] ** 3 - y[0] + lam, y[1] - y[0] ** 2, y[2] + 0.5 * y[0] * y[1] - jnp.sin(y[0])])
    return M3 @ g


def cubic3_x(p):
    y = np.stack([p, p ** 2, np.sin(p) - 0.5 * p ** 3], axis=-1)
    return y @ np.asarray(R3)        # x = R^T y, row-wise


def cubic3_p(x):
    return (np.asarray(x) @ np.asarray(R3).T)[..., 0]


def residuals(f, branch, args=()):
    res = jax.vmap(lambda x, lam: f(x, lam, *args))(jnp.asarray(branch.x), jnp.asarray(branch.lam))
    return np.max(np.abs(np.asarray(res)), axis=1)


def folds(branch):
    return branch.special_of("fold")


SET_CUBIC = ContinuationSettings(ds=0.05, ds_max=0.1, lam_min=-1.0, lam_max=1.0)


@pytest.fixture(scope="module")
def cubic_branch():
    return continue_branch(cubic, jnp.array([1.3]), -1.0, SET_CUBIC)


def test_cubic_folds_located_exactly(cubic_branch):
    fs = folds(cubic_branch)
    assert [p.status for p in fs] == ["located", "located"]
    assert abs(fs[0].lam - LAM_FOLD) <= 1e-10 and abs(fs[0].x[0] - P_FOLD) <= 1e-8
    assert abs(fs[1].lam + LAM_FOLD) <= 1e-10 and abs(fs[1].x[0] + P_FOLD) <= 1e-8
    assert not cubic_branch.special_of("branch_point") and not cubic_branch.special_of("hopf")


def test_cubic_branch_points_solve_f_and_stability_is_analytic(cubic_branch):
    b = cubic_branch
    assert np.all(residuals(cubic, b) <= 1e-9) and np.all(b.residual <= 1e-9)
    expected = (3 * b.x[:, 0] ** 2 - 1 > SET_CUBIC.unstable_tol).astype(int)
    np.testing.assert_array_equal(b.n_unstable, expected)
    np.testing.assert_array_equal(b.stable, expected == 0)
    np.testing.assert_allclose(b.eigenvalues[:, 0].real, 3 * b.x[:, 0] ** 2 - 1, atol=1e-12)


def test_bounds_put_last_point_exactly_on_lam_bound(cubic_branch):
    assert cubic_branch.end_status == EndStatus.LAM_MAX
    assert cubic_branch.lam[-1] == 1.0 and cubic_branch.step_status[-1] == StepStatus.BOUND
    assert cubic_branch.special[-1].kind == "bound"
    back = continue_branch(cubic, cubic_branch.x[-1], 1.0, ContinuationSettings(
        ds=0.05, ds_max=0.1, lam_min=-0.9, lam_max=1.0, direction=-1))
    assert back.end_status == EndStatus.LAM_MIN and back.lam[-1] == -0.9
    assert abs(cubic(back.x[-1], -0.9)[0]) <= 1e-12


def test_backward_run_retraces_forward_branch(cubic_branch):
    s = ContinuationSettings(ds=0.03, ds_max=0.07, lam_min=-1.0, lam_max=1.0, direction=-1)
    back = continue_branch(cubic, cubic_branch.x[-1], 1.0, s)
    assert back.end_status == EndStatus.LAM_MIN and back.lam[-1] == -1.0
    np.testing.assert_allclose(back.x[-1], cubic_branch.x[0], atol=1e-12)
    # every backward point on the forward curve lam = x - x^3, traversed in the opposite x order
    np.testing.assert_allclose(back.lam, back.x[:, 0] - back.x[:, 0] ** 3, atol=1e-10)
    assert np.all(np.diff(back.x[:, 0]) > 0) and np.all(np.diff(cubic_branch.x[:, 0]) < 0)
    assert back.lam[1] < back.lam[0]                      # direction = -1: lam decreases first
    assert len(folds(back)) == len(folds(cubic_branch)) == 2
    for p, q in zip(folds(back), folds(cubic_branch)[::-1]):
        assert abs(p.lam - q.lam) <= 1e-10 and np.max(np.abs(p.x - q.x)) <= 1e-8


def test_reversed_branch_keeps_points_arclength_and_special_positions(cubic_branch):
    b, rev = cubic_branch, cubic_branch.reversed()
    np.testing.assert_array_equal(rev.lam, b.lam[::-1])
    assert rev.ds[0] == 0.0 and abs(rev.arclength[-1] - b.arclength[-1]) <= 1e-12
    assert [p.kind for p in rev.special] == ["bound", "fold", "fold", "end"]
    for p in rev.special_of("fold"):   # located between points index and index + 1, at arclength s
        s_fold = rev.arclength[p.index] + p.detail["s"]
        assert rev.arclength[p.index] <= s_fold <= rev.arclength[p.index + 1]
        assert abs(np.interp(s_fold, rev.arclength, rev.lam) - p.lam) < 1e-2


def test_large_steps_are_reduced_and_turns_stay_below_limit():
    s = ContinuationSettings(ds=0.5, ds_max=0.5, lam_min=-1.0, lam_max=1.0, max_turn_deg=20.0)
    b = continue_branch(cubic, jnp.array([1.3]), -1.0, s)
    assert np.any(b.step_status == StepStatus.STEP_REDUCED) and b.end_status == EndStatus.LAM_MAX
    t = b.tangent / np.linalg.norm(b.tangent, axis=1, keepdims=True)
    turn_deg = np.degrees(np.arccos(np.clip(np.sum(t[1:] * t[:-1], axis=1), -1, 1)))
    assert np.all(turn_deg <= 20.0 + 1e-9)
    fs = folds(b)
    assert len(fs) == 2 and abs(fs[0].lam - LAM_FOLD) <= 1e-10 and abs(fs[1].lam + LAM_FOLD) <= 1e-10


def test_max_steps_ends_branch():
    b = continue_branch(cubic, jnp.array([1.3]), -1.0, dataclasses.replace(SET_CUBIC, max_steps=5))
    assert b.end_status == EndStatus.MAX_STEPS and len(b) == 6 and b.special[-1].kind == "end"


@pytest.mark.parametrize("ds, ds_max, scale", [(0.02, 0.05, None), (0.1, 0.3, [0.5, 2.0, 1.0])])
def test_cubic3_folds_and_curve_independent_of_steps(ds, ds_max, scale):
    s = ContinuationSettings(ds=ds, ds_max=ds_max, lam_min=-1.0, lam_max=1.0)
    x0 = cubic3_x(np.array(1.3247)) + 0.01        # not converged: corrected at lam0 first
    b = continue_branch(cubic3, x0, -1.0, s, x_scale=scale)
    assert b.end_status == EndStatus.LAM_MAX and b.lam[-1] == 1.0
    assert np.all(residuals(cubic3, b) <= 1e-9)
    p = cubic3_p(b.x)
    np.testing.assert_allclose(b.lam, p - p ** 3, atol=1e-9)
    np.testing.assert_allclose(b.x, cubic3_x(p), atol=1e-9)
    fs = folds(b)
    assert len(fs) == 2 and all(f.status == "located" for f in fs)
    for f, sign in zip(fs, (1, -1)):
        assert abs(f.lam - sign * LAM_FOLD) <= 1e-8
        assert np.max(np.abs(f.x - cubic3_x(np.array(sign * P_FOLD)))) <= 1e-8
        assert f.residual <= 1e-12


# Hopf normal form around the curve x*(lam) = (sin lam, lam^2, cos lam), mixed by B:
# f = B^-1 N(B (x - x*)), eigenvalues (lam - LAM_H) +- i (2 + lam) and -(1 + lam^2).
LAM_H = 0.3
B3 = jnp.array([[1.0, 0.5, 0.0], [-0.3, 1.0, 0.2], [0.1, 0.0, 1.0]])


def x_star(lam):
    return jnp.stack([jnp.sin(lam), lam ** 2, jnp.cos(lam)])


def hopf3(x, lam, lam_h):
    v = B3 @ (x - x_star(lam))
    mu, omega, r2 = lam - lam_h, 2.0 + lam, v[0] ** 2 + v[1] ** 2
    n = jnp.stack([mu * v[0] - omega * v[1] - v[0] * r2,
                   omega * v[0] + mu * v[1] - v[1] * r2,
                   -(1.0 + lam ** 2) * v[2] + v[0] * v[1]])
    return jnp.linalg.solve(B3, n)


def test_hopf_located_on_nontrivial_curve_with_frequency():
    s = ContinuationSettings(ds=0.05, ds_max=0.15, lam_min=-1.0, lam_max=1.0)
    b = continue_branch(hopf3, x_star(-1.0) + 0.02, -1.0, s, args=(LAM_H,))
    assert b.end_status == EndStatus.LAM_MAX
    assert np.all(residuals(hopf3, b, (LAM_H,)) <= 1e-9)
    np.testing.assert_allclose(b.x, np.asarray(jax.vmap(x_star)(b.lam)), atol=1e-9)
    (h,) = b.special_of("hopf")
    assert h.status == "located" and abs(h.lam - LAM_H) <= 1e-8
    assert abs(h.detail["omega"] - (2.0 + LAM_H)) <= 1e-8
    assert np.max(np.abs(h.x - np.asarray(x_star(LAM_H)))) <= 1e-8
    assert not folds(b) and not b.special_of("branch_point")
    np.testing.assert_array_equal(b.n_unstable, np.where(b.lam > LAM_H, 2, 0))


# Transcritical around the curve c(lam) = (sin lam, lam): u = x - c, u1' = lam u1 - u1^2,
# u2' = -u2 + u1^2. Branches u1 = 0 and u1 = lam cross at the branch point lam = 0.
def transcritical(x, lam):
    u = x - jnp.stack([jnp.sin(lam), lam])
    return jnp.stack([lam * u[0] - u[0] ** 2, -u[1] + u[0] ** 2])


def test_real_crossing_without_fold_is_a_branch_point():
    s = ContinuationSettings(ds=0.07, ds_max=0.1, lam_min=-0.5, lam_max=0.5)
    b = continue_branch(transcritical, [np.sin(-0.5), -0.5], -0.5, s)
    assert b.end_status == EndStatus.LAM_MAX and not folds(b)
    (bp,) = b.special_of("branch_point")
    assert bp.status == "located" and abs(bp.lam) <= 1e-8 and np.max(np.abs(bp.x)) <= 1e-8
    np.testing.assert_allclose(b.x, np.stack([np.sin(b.lam), b.lam], axis=1), atol=1e-9)
    np.testing.assert_array_equal(b.n_unstable, (b.lam > s.unstable_tol).astype(int))


def test_custom_eig_fn_sets_stability(cubic_branch):
    def eig_fn(x, lam):                        # the adjoint flow x' = -f: stability flips
        return jnp.asarray(1.0 - 3.0 * x ** 2, jnp.complex128)
    b = continue_branch(cubic, jnp.array([1.3]), -1.0, SET_CUBIC, eig_fn=eig_fn)
    np.testing.assert_allclose(b.lam, cubic_branch.lam, atol=1e-14)
    np.testing.assert_array_equal(b.n_unstable, 1 - cubic_branch.n_unstable)
    assert len(folds(b)) == 2 and not b.special_of("branch_point")


def test_stop_fn_reason_is_reported():
    b = continue_branch(cubic, jnp.array([1.3]), -1.0, SET_CUBIC,
                        stop_fn=lambda x, lam: "x crossed 0" if x[0] < 0 else None)
    assert b.end_status == EndStatus.STOP_FN and b.end_reason == "stop_fn: x crossed 0"
    assert b.x[-1, 0] < 0 <= b.x[-2, 0] and b.special[-1].kind == "end"


def test_nonfinite_eigenvalues_end_branch():
    def eig_fn(x, lam):
        return jnp.where(lam > 0.0, jnp.nan, 3.0 * x ** 2 - 1.0).astype(jnp.complex128)
    b = continue_branch(cubic, jnp.array([1.3]), -1.0, SET_CUBIC, eig_fn=eig_fn)
    assert b.end_status == EndStatus.NONFINITE and "non-finite" in b.end_reason
    assert np.all(b.lam <= 0.0) and b.lam[-1] > -0.1 and np.all(np.isfinite(b.eigenvalues))


def test_start_failure_is_reported_not_raised():
    b = continue_branch(lambda x, lam: x ** 2 + 1.0 + lam ** 2, [0.3], 0.0, SET_CUBIC)
    assert b.end_status == EndStatus.START_FAILED and len(b) == 0
    assert "did not converge" in b.end_reason and b.special == ()


def test_nonfinite_residual_shrinks_step_until_ds_min():
    # x = sqrt(lam): f is NaN for lam < 0, so every step beyond lam = 0 fails
    s = ContinuationSettings(ds=0.05, ds_max=0.1, ds_min=1e-6, lam_min=-1.0, lam_max=2.0,
                             direction=-1)
    b = continue_branch(lambda x, lam: x - jnp.sqrt(lam), [1.0], 1.0, s)
    assert b.end_status == EndStatus.DS_MIN and "non-finite" in b.end_reason
    assert 0.0 <= b.lam[-1] < 1e-3 and np.all(b.residual <= 1e-10)


def test_settings_reject_bad_values_naming_the_key():
    with pytest.raises(ConfigError, match="continuation.ds "):
        ContinuationSettings(ds=1.0, ds_max=0.5)
    with pytest.raises(ConfigError, match="continuation.lam_min"):
        ContinuationSettings(lam_min=1.0, lam_max=1.0)
    with pytest.raises(ConfigError, match="continuation.direction"):
        ContinuationSettings(direction=0)
    assert set(STEP_STATUS_MEANING) == set(StepStatus) and set(END_STATUS_MEANING) == set(EndStatus)


# 10 unknowns, nonsymmetric, with an expensive positive factor w(x, lam) (an MLP) that does not
# move the zero set: f = w(x, lam) M g(R x), g1 = y1^3 - y1 + lam, g_i = y_i - c_i y1^2 - d_i sin y_{i-1}.
N10 = 10
R10 = _rotation(N10, 2)
M10 = jnp.eye(N10) + 0.2 * jnp.asarray(np.random.default_rng(3).normal(size=(N10, N10)))
C10 = jnp.linspace(0.5, 1.5, N10)
D10 = jnp.linspace(-0.4, 0.4, N10)
W10 = [jnp.asarray(np.random.default_rng(4 + k).normal(size=(64, 64 if k else N10 + 1)) / 8)
       for k in range(8)]


def expensive10(x, lam):
    y = R10 @ x
    g_tail = y[1:] - C10[1:] * y[0] ** 2 - D10[1:] * jnp.sin(y[:-1])
    g = jnp.concatenate([jnp.array([y[0] ** 3 - y[0] + lam]), g_tail])
    h = jnp.append(x, lam)
    for w in W10:
        h = jnp.tanh(w @ h)
    return (1.0 + 0.5 * jnp.tanh(jnp.sum(h)) ** 2) * (M10 @ g)


def curve10(p):
    y = [p]
    for i in range(1, N10):
        y.append(C10[i] * p ** 2 + D10[i] * np.sin(y[-1]))
    return np.asarray(R10).T @ np.array(y)


def test_fold_of_10_unknown_problem():
    s = ContinuationSettings(ds=0.01, ds_max=0.03, lam_min=-1.0, lam_max=1.0, max_steps=1000)
    x0 = curve10(1.3247)
    t0 = time.perf_counter()
    continue_branch(expensive10, x0, -1.0, dataclasses.replace(s, max_steps=2))   # compile
    t1 = time.perf_counter()
    b = continue_branch(expensive10, x0, -1.0, s)
    t2 = time.perf_counter()
    print(f"\n10-unknown branch: compile + 2 steps {t1 - t0:.2f} s; {len(b)} points in {t2 - t1:.3f} s "
          f"({1e3 * (t2 - t1) / len(b):.2f} ms/point, mean Newton iterations "
          f"{b.newton_iters.mean():.2f}, {len(folds(b))} folds located)")
    assert b.end_status == EndStatus.LAM_MAX and len(b) >= 200
    assert np.all(residuals(expensive10, b) <= 1e-9)
    fs = folds(b)
    assert len(fs) == 2
    for f, sign in zip(fs, (1, -1)):
        assert f.status == "located" and abs(f.lam - sign * LAM_FOLD) <= 1e-8
        assert np.max(np.abs(f.x - curve10(sign * P_FOLD))) <= 1e-8

