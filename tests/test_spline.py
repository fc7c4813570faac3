"""Spline fits: every node reproduced, C¹ across knots, exactness, linear mode = simulators."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import RegularGridInterpolator

from eqscan._compile import jit
from eqscan.model.spline import (AxisBasis, evaluate, local_weights, local_weights_and_slopes,
                                 smooth_clip, weights)
from eqscan.model.tables import TABLE_SPECS


def _bases(tables, key, method):
    return tuple(AxisBasis.build(tables.axes[a], method) for a in TABLE_SPECS[key][1])


@pytest.mark.parametrize("method", ["c1", "linear"])
def test_every_table_node_is_reproduced(tables, method):
    for key, (_, axes) in TABLE_SPECS.items():
        grids = np.meshgrid(*[tables.axes[a] for a in axes], indexing="ij")
        fit = jit(evaluate)(_bases(tables, key, method), jnp.asarray(tables.tables[key]), *grids)
        np.testing.assert_allclose(fit, tables.tables[key], rtol=0, atol=1e-12, err_msg=key)


@pytest.mark.parametrize("axis_name", ["ALPHA1", "ALPHA2", "BETA1", "DH1", "DH2"])
def test_first_derivative_continuous_across_every_knot(tables, axis_name, rng):
    knots = tables.axes[axis_name]
    basis = AxisBasis.build(knots, "c1")
    y = jnp.asarray(rng.normal(size=knots.size))
    f = lambda x: weights(basis, x) @ y
    df = jit(jax.vmap(jax.grad(f)))        # compiled once, not op by op
    eps = 1e-7
    left, right = df(jnp.asarray(knots) - eps), df(jnp.asarray(knots) + eps)
    scale = np.abs(np.diff(y)).max() / np.diff(knots).min()
    assert np.max(np.abs(left - right)) < 1e-5 * scale
    # the test can fail: the linear fit has slope jumps at interior knots
    lin = AxisBasis.build(knots, "linear")
    dl = jit(jax.vmap(jax.grad(lambda x: weights(lin, x) @ y)))
    assert np.max(np.abs(dl(jnp.asarray(knots[1:-1]) - eps) - dl(jnp.asarray(knots[1:-1]) + eps))) > 1e-3


def test_table_derivatives_continuous_in_2d(tables, rng):
    bases = _bases(tables, "cz_lef", "c1")
    T = jnp.asarray(tables.tables["cz_lef"])
    grad = jit(jax.grad(lambda a, b: evaluate(bases, T, a, b), argnums=(0, 1)))
    for a in tables.axes["ALPHA2"]:
        b = rng.uniform(-30, 30)
        ga = [grad(a + s, b)[0] for s in (-1e-7, 1e-7)]
        assert abs(ga[0] - ga[1]) < 1e-5


def test_c1_fit_is_exact_for_biquadratics(tables, rng):
    a_knots, b_knots = tables.axes["ALPHA1"], tables.axes["BETA1"]
    quad = lambda a, b: 0.3 + 0.02 * a - 1e-4 * a**2 + 0.01 * b + 3e-4 * b**2 + 2e-5 * a * b
    T = quad(*np.meshgrid(a_knots, b_knots, indexing="ij"))
    bases = (AxisBasis.build(a_knots), AxisBasis.build(b_knots))
    a, b = rng.uniform(-20, 90, 500), rng.uniform(-30, 30, 500)
    np.testing.assert_allclose(evaluate(bases, jnp.asarray(T), a, b), quad(a, b), atol=1e-12)


def test_linear_mode_matches_clamped_multilinear_lookup(tables, rng):
    key = "cx"
    axes = [tables.axes[a] for a in TABLE_SPECS[key][1]]
    ref = RegularGridInterpolator(axes, tables.tables[key], method="linear")
    pts = np.stack([rng.uniform(-30, 100, 400), rng.uniform(-40, 40, 400),
                    rng.uniform(-30, 30, 400)], axis=-1)
    clamped = np.stack([np.clip(pts[:, i], ax[0], ax[-1]) for i, ax in enumerate(axes)], -1)
    fit = evaluate(_bases(tables, key, "linear"), jnp.asarray(tables.tables[key]), *pts.T)
    np.testing.assert_allclose(fit, ref(clamped), atol=1e-13)


def test_hold_extrapolation_is_c1_and_bounded(tables, rng):
    knots = tables.axes["ALPHA2"]
    basis = AxisBasis.build(knots)
    y = jnp.asarray(rng.normal(size=knots.size))
    f = lambda x: weights(basis, x) @ y
    df = jit(jax.grad(f))
    for edge in (knots[0], knots[-1]):
        assert abs(df(edge - 1e-8) - df(edge + 1e-8)) < 1e-6
    far = jax.vmap(f)(jnp.array([45 + 5.0, 60.0, 90.0, 1e4]))
    np.testing.assert_allclose(far, far[0], atol=1e-12)  # held beyond one interval
    assert abs(df(45.0 + 5.0)) < 1e-12


@jit
def _both_weights(basis, x):
    """Dense w and dw/dx, and the local (s, w) and (s, [w, dw/dx]) at the points x."""
    return (weights(basis, x), jax.vmap(jax.jacfwd(lambda y: weights(basis, y)))(x),
            local_weights(basis, x), local_weights_and_slopes(basis, x))


@pytest.mark.parametrize("method", ["c1", "linear"])
def test_local_weights_are_the_window_of_the_dense_weights(tables, method, rng):
    """local_weights computes w on the window's nodes only: the dense w there (every other
    weight and slope is exactly 0); its slopes are the dense dw/dx there (holds included)."""
    for name in ("ALPHA1", "ALPHA2", "BETA1", "DH1", "DH2"):
        knots = tables.axes[name]
        basis = AxisBasis.build(knots, method)
        span = knots[-1] - knots[0]
        x = np.concatenate([knots, rng.uniform(knots[0] - 0.3 * span, knots[-1] + 0.3 * span,
                                               300)])
        dense, slope, (start, w), (_, ws) = (jax.tree.map(np.asarray, r)
                                             for r in _both_weights(basis, x))
        cols = start[:, None] + np.arange(w.shape[1])
        np.testing.assert_allclose(w, np.take_along_axis(dense, cols, axis=1), rtol=0, atol=1e-15)
        outside = np.ones_like(dense, dtype=bool)
        np.put_along_axis(outside, cols, False, axis=1)
        assert np.all(dense[outside] == 0.0) and np.all(slope[outside] == 0.0)
        np.testing.assert_allclose(ws[..., 0], w, rtol=0, atol=1e-15)
        np.testing.assert_allclose(ws[..., 1], np.take_along_axis(slope, cols, axis=1), rtol=0,
                                   atol=2e-15)


def test_smooth_clip_c1_and_exact_beyond_blend():
    x = jnp.linspace(-3, 28, 3101)
    y = smooth_clip(x, 0.0, 25.0, 1.0)
    dy = jit(jax.vmap(jax.grad(lambda z: smooth_clip(z, 0.0, 25.0, 1.0))))(x)
    assert np.all(np.abs(np.diff(dy)) < 0.01)        # no slope jump on a 0.01 grid
    np.testing.assert_array_equal(y[x <= -1.0], 0.0)
    np.testing.assert_array_equal(y[x >= 26.0], 25.0)
    inside = (x >= 1.0) & (x <= 24.0)
    np.testing.assert_allclose(y[inside], x[inside], atol=1e-14)
    np.testing.assert_array_equal(smooth_clip(x, 0.0, 25.0, 0.0), jnp.clip(x, 0, 25))
