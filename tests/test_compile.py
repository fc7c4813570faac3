"""eqscan's kernels are compiled with its XLA options (eqscan/_compile.py): every jit of
eqscan and the kernels kept across processes get them, a caller's own options are merged
in, a jaxlib that does not know them falls back to JAX's defaults, and the emitter they
choose changes the F-16 model's values by rounding only."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan import _compile, _traced
from eqscan.model.aircraft import Aircraft
from eqscan.model.eom import Controls, rhs


def test_this_jaxlib_takes_the_kernel_options():
    assert _compile.compiler_options() == _compile.KERNEL_OPTIONS


def test_every_kernel_is_compiled_with_the_options(tmp_path, monkeypatch):
    """An option XLA rejects, put in their place, fails every kind of eqscan kernel: so the
    options reach XLA through :func:`jit`, the kept kernels and a caller's own options."""
    monkeypatch.setattr(_compile, "compiler_options", lambda: {"no_such_kernel_option": 1})
    x = jnp.arange(3.0)
    with pytest.raises(Exception, match="no_such_kernel_option"):
        _compile.jit(lambda y: jnp.sin(y))(x)
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    with pytest.raises(Exception, match="no_such_kernel_option"):
        _traced.persistent_jit(lambda y: jnp.cos(y), "toy_options", ("k",))(x)
    monkeypatch.setattr(_compile, "compiler_options", lambda: {})
    with pytest.raises(Exception, match="no_such_caller_option"):
        _compile.jit(lambda y: y + 1, compiler_options={"no_such_caller_option": 1})(x)
    assert np.allclose(_compile.jit(lambda y: 2 * y)(x), 2 * np.arange(3.0))


def test_a_kernel_traced_inside_another_leaves_the_options_to_it(monkeypatch):
    """JAX takes compiler options at the top level only: a kernel called while another is
    traced is inlined into it without them, and the outer kernel is compiled with them."""
    inner = _compile.jit(lambda y: jnp.sin(y) + 1.0)
    x = jnp.linspace(0.0, 1.0, 5)
    outer = jax.jit(lambda y: 2.0 * inner(y))
    assert np.array_equal(outer(x), jax.jit(lambda y: 2.0 * (jnp.sin(y) + 1.0))(x))
    monkeypatch.setattr(_compile, "compiler_options", lambda: {"no_such_kernel_option": 1})
    with pytest.raises(Exception, match="no_such_kernel_option"):
        _compile.jit(lambda y: 3.0 * _compile.jit(jnp.cos)(y))(x)


def test_kernels_compose_with_transformations_and_bind_as_methods():
    """jacfwd of a kernel, a kernel of that, and a kernel as a method: as with jax.jit (a
    wrapper that copies another kernel's attributes must not take its place)."""
    f = _compile.jit(lambda z: jnp.sin(z) * z[0])
    x = jnp.arange(1.0, 4.0)
    expected = jax.jacfwd(jax.jit(lambda z: jnp.sin(z) * z[0]))(x)
    np.testing.assert_allclose(jax.jacfwd(f)(x), expected, rtol=1e-15)
    np.testing.assert_allclose(_compile.jit(jax.jacfwd(f))(x), expected, rtol=1e-15)

    class Scaled:
        def __init__(self, k):
            self.k = k
        times = _compile.jit(lambda self, y: self.k * y, static_argnums=0)
    assert np.array_equal(Scaled(3.0).times(x), 3.0 * x)


def test_a_jaxlib_without_the_options_gets_jax_defaults(monkeypatch):
    monkeypatch.setattr(_compile, "KERNEL_OPTIONS", {"no_such_kernel_option": 1})
    _compile.compiler_options.cache_clear()
    try:
        assert _compile.compiler_options() == {}
    finally:
        monkeypatch.undo()
        _compile.compiler_options.cache_clear()
    assert _compile.compiler_options() == _compile.KERNEL_OPTIONS


def test_the_options_change_the_model_by_rounding_only(aero):
    """The complete model's right-hand side (43 tables, trigonometry, the engine) at 512
    random states and controls, compiled with eqscan's options and with JAX's defaults:
    equal to within a few units in the last place of each row's scale."""
    rng = np.random.default_rng(3)
    n = 512
    lo = np.array([0.5, -0.3, -0.5, -0.05, -0.05, -0.05, -5.0, 0.0, -1.5, -3.0])
    hi = np.array([1.5, 1.5, 0.5, 0.05, 0.05, 0.05, 25.0, 25.0, 1.5, 3.0])
    x = jnp.asarray(rng.uniform(lo, hi, (n, 10)))
    u = jnp.asarray(rng.uniform([-20, -25, -30], [20, 25, 30], (n, 3)))
    P = Aircraft().nondim(0.4)

    def f(x, u):
        return jax.vmap(lambda xi, ui: rhs(aero, P, xi, Controls.from_vector(ui), 0.3))(x, u)

    ours, plain = np.asarray(_compile.jit(f)(x, u)), np.asarray(jax.jit(f)(x, u))
    assert np.all(np.isfinite(ours))
    scale = np.max(np.abs(plain), axis=0)
    assert np.max(np.abs(ours - plain) / scale) <= 64 * np.finfo(float).eps
