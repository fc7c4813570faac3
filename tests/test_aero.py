"""Coefficient build-up: against an independent NumPy/SciPy transcription of the README,
grid path = point path, range flags, autodiff = finite differences, the lookup's derivative
rule = autodiff of the lookup."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from scipy.interpolate import RegularGridInterpolator

from eqscan._compile import jit
import pytest

from eqscan.model.aero import (FLAG_ALPHA, FLAG_BETA, FLAG_LEF_ALPHA, _table_values_point,
                               coefficients, coefficients_on_grid, range_flags)
from eqscan.model.tables import TABLE_SPECS


def _reference_totals(tables, alpha, beta, de, da, dr, lef, p, q, r, V, x_cg, b=9.144, c=3.450336):
    """The README's build-up, written out with SciPy's clamped multilinear lookup."""
    def lookup(key, *x):
        axes = [tables.axes[a] for a in TABLE_SPECS[key][1]]
        pts = [np.clip(xi, ax[0], ax[-1]) for xi, ax in zip(x, axes)]
        return RegularGridInterpolator(axes, tables.tables[key])(np.stack(pts, -1))
    d_lef = 1 - np.clip(lef, 0, 25) / 25
    a2 = np.minimum(alpha, 45.0)
    cq, bp = c / (2 * V), b / (2 * V)
    base0 = {k: lookup(k, alpha, beta, 0 * de) for k in ("cx", "cz", "cm", "cn", "cl")}
    base0["cy"] = lookup("cy", alpha, beta)
    d = lambda k: lookup(f"{k}_lef", a2, beta) - base0[k]
    da20 = {k: lookup(f"{k}_a20", alpha, beta) - base0[k] for k in ("cy", "cn", "cl")}
    da20lef = {k: lookup(f"{k}_a20_lef", a2, beta) - lookup(f"{k}_lef", a2, beta) - da20[k]
               for k in ("cy", "cn", "cl")}
    dr30 = {k: lookup(f"{k}_r30", alpha, beta) - base0[k] for k in ("cy", "cn", "cl")}
    one = lambda k, x: lookup(k, x)
    Cx = lookup("cx", alpha, beta, de) + d("cx") * d_lef + cq * (one("cxq", alpha) + one("dcxq_lef", a2) * d_lef) * q
    Cz = lookup("cz", alpha, beta, de) + d("cz") * d_lef + cq * (one("czq", alpha) + one("dczq_lef", a2) * d_lef) * q
    Cm = (lookup("cm", alpha, beta, de) * one("eta_el", de) + Cz * (0.35 - x_cg) + d("cm") * d_lef
          + cq * (one("cmq", alpha) + one("dcmq_lef", a2) * d_lef) * q + one("dcm", alpha))
    Cy = (base0["cy"] + d("cy") * d_lef + (da20["cy"] + da20lef["cy"] * d_lef) * da / 21.5 + dr30["cy"] * dr / 30
          + bp * ((one("cyr", alpha) + one("dcyr_lef", a2) * d_lef) * r + (one("cyp", alpha) + one("dcyp_lef", a2) * d_lef) * p))
    Cn = (lookup("cn", alpha, beta, de) + d("cn") * d_lef - Cy * (0.35 - x_cg) * c / b
          + (da20["cn"] + da20lef["cn"] * d_lef) * da / 21.5 + dr30["cn"] * dr / 30
          + bp * ((one("cnr", alpha) + one("dcnr_lef", a2) * d_lef) * r + (one("cnp", alpha) + one("dcnp_lef", a2) * d_lef) * p)
          + one("dcnb", alpha) * beta)
    Cl = (lookup("cl", alpha, beta, de) + d("cl") * d_lef
          + (da20["cl"] + da20lef["cl"] * d_lef) * da / 21.5 + dr30["cl"] * dr / 30
          + bp * ((one("clr", alpha) + one("dclr_lef", a2) * d_lef) * r + (one("clp", alpha) + one("dclp_lef", a2) * d_lef) * p)
          + one("dclb", alpha) * beta)
    return Cx, Cy, Cz, Cl, Cm, Cn


def test_build_up_matches_independent_transcription(tables, aero_linear, rng):
    n = 300
    alpha, beta = rng.uniform(-20, 90, n), rng.uniform(-30, 30, n)
    de, da, dr = rng.uniform(-25, 25, n), rng.uniform(-21.5, 21.5, n), rng.uniform(-30, 30, n)
    lef = rng.uniform(-5, 30, n)
    p, q, r = rng.uniform(-1, 1, (3, n))
    V, x_cg = rng.uniform(50, 200, n), 0.3
    ref = _reference_totals(tables, alpha, beta, de, da, dr, lef, p, q, r, V, x_cg)

    @jit
    def totals(alpha, beta, da, de, dr, lef, p, q, r, V):
        c = coefficients(aero_linear, jnp.deg2rad(alpha), jnp.deg2rad(beta), da, de, dr, lef,
                         x_cg, 3.450336 / 9.144)
        return c.totals(p * 9.144 / (2 * V), q * 3.450336 / (2 * V), r * 9.144 / (2 * V))
    got = totals(alpha, beta, de=de, da=da, dr=dr, lef=lef, p=p, q=q, r=r, V=V)
    for name, g, e in zip("x y z l m n".split(), got, ref):
        np.testing.assert_allclose(g, e, atol=1e-12, err_msg=f"C{name}")


def test_grid_path_equals_point_path(aero, rng):
    alpha = jnp.deg2rad(jnp.linspace(-25, 95, 61))
    beta = jnp.deg2rad(jnp.linspace(-33, 33, 23))
    lef = 1.38 * jnp.rad2deg(alpha) + 1.45
    grid = jit(coefficients_on_grid)(aero, alpha, beta, 3.0, -7.0, 5.0, lef, 0.31, 0.377)
    A, B = jnp.meshgrid(alpha, beta, indexing="ij")
    pts = jit(coefficients)(aero, A, B, 3.0, -7.0, 5.0, 1.38 * jnp.rad2deg(A) + 1.45,
                                0.31, 0.377)
    for g, p in zip(grid, pts):
        np.testing.assert_allclose(jnp.broadcast_to(g, A.shape), p, atol=1e-13)


def test_range_flags(aero):
    a = jnp.deg2rad(jnp.array([10.0, 95.0, 50.0, 50.0]))
    b = jnp.deg2rad(jnp.array([0.0, 0.0, 31.0, 0.0]))
    lef = jnp.array([15.0, 30.0, 30.0, 10.0])
    f = np.asarray(range_flags(aero, a, b, lef))
    assert f.tolist() == [0, FLAG_ALPHA, FLAG_BETA, FLAG_LEF_ALPHA]


def test_jacfwd_equals_jacrev_and_finite_differences(aero, rng):
    """Each of f, jacfwd(f), jacrev(f) compiled once (op by op they cost ~30 s CPU)."""
    @jit
    def f(z):
        c = coefficients(aero, z[0], z[1], z[2], z[3], z[4], z[5])
        return jnp.stack(c.totals(0.01, 0.02, -0.01))
    jacfwd, jacrev = jit(jax.jacfwd(f)), jit(jax.jacrev(f))
    for _ in range(5):
        z = jnp.array([np.deg2rad(rng.uniform(-15, 85)), np.deg2rad(rng.uniform(-28, 28)),
                       rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(-25, 25),
                       rng.uniform(2, 23)])
        jf, jr = jacfwd(z), jacrev(z)
        np.testing.assert_allclose(jf, jr, rtol=1e-12, atol=1e-14)
        h = 1e-6
        fd = jnp.stack([(f(z + h * e) - f(z - h * e)) / (2 * h) for e in jnp.eye(6)], axis=1)
        np.testing.assert_allclose(jf, fd, rtol=1e-5, atol=1e-7)


def _lookup_points(rng, n=200):
    """(α, β, δe) in degrees, inside and beyond every axis (the holds), some on knots."""
    pts = np.stack([rng.uniform(-35, 105, n), rng.uniform(-40, 40, n), rng.uniform(-32, 32, n)], 1)
    pts[:5] = [[-20, -30, -25], [45, 0, 0], [90, 30, 25], [10, 5, 10], [50, -10, -5]]
    return jnp.asarray(pts)


def _stacked(lookup, model, x):
    return jnp.stack([v for _, v in sorted(lookup(model, *x).items())])


@functools.partial(jit, static_argnums=(0, 4))
def _lookup_derivatives(lookup, model, pts, mix, second=False):
    """At points (P, 3): the stacked table values and their Jacobian in (α, β, δe), or (with
    ``second``) the Hessian of their combination with ``mix``."""
    f = lambda y: _stacked(lookup, model, y)
    if second:
        return jax.vmap(jax.hessian(lambda y: f(y) @ mix))(pts)
    return jax.vmap(lambda x: (f(x), jax.jacfwd(f)(x)))(pts)


@jit
def _rule_partial_derivatives(model, pts, tables_dot):
    """The rule's Jacobian in (α, β) with δe not differentiated (a symbolic zero, as in the
    multistart), and its derivative along ``tables_dot``, a tangent of the tables only."""
    f = lambda m, y: _stacked(_table_values_point, m, y)
    def at(x):
        in_ab = jax.jacfwd(lambda ab: f(model, jnp.concatenate([ab, x[2:]])))(x[:2])
        return in_ab, jax.jvp(lambda m: f(m, x), (model,), (tables_dot,))[1]
    return jax.vmap(at)(pts)


def _assert_close(checks):
    for name, got, want in checks:
        scale = float(jnp.max(jnp.abs(want)))
        assert scale > 1e-3, name                # not all zero
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-14 * max(scale, 1.0), err_msg=name)


@pytest.mark.parametrize("method", ["c1", pytest.param("linear", marks=pytest.mark.slow)])
def test_lookup_derivative_rule_equals_autodiff(aero, aero_linear, method, rng):
    """The custom JVP of the table lookup (values and slopes from one window contraction)
    gives the values and Jacobians that autodiff of the lookup itself gives; the same
    Jacobian columns with δe not differentiated; and, along a tangent of the tables, the
    lookup of that tangent (the fit is linear in the data)."""
    model = aero if method == "c1" else aero_linear
    pts = _lookup_points(rng)
    got = _lookup_derivatives(_table_values_point, model, pts, None)
    want = _lookup_derivatives(_table_values_point.fun, model, pts, None)
    tables = {k: v for k, v in vars(model).items() if k.startswith("t")
              and isinstance(v, jax.Array)}
    dot_tables = {k: jnp.asarray(rng.normal(size=v.shape)) for k, v in tables.items()}
    zero = jax.tree.map(jnp.zeros_like, model)
    in_ab, by_tables = _rule_partial_derivatives(model, pts,
                                                 dataclasses.replace(zero, **dot_tables))
    of_dot = _lookup_derivatives(_table_values_point.fun, dataclasses.replace(model, **dot_tables),
                                 pts, None)[0]
    _assert_close([("value", got[0], want[0]), ("jacobian", got[1], want[1]),
                   ("in α, β only", in_ab, want[1][..., :2]), ("tables", by_tables, of_dot)])


@pytest.mark.slow
@pytest.mark.parametrize("method", ["c1", "linear"])
def test_lookup_derivative_rule_second_derivatives(aero, aero_linear, method, rng):
    """Differentiating the rule (forward over reverse) gives the Hessians of autodiff of the
    lookup itself, for a random combination of the tables."""
    model = aero if method == "c1" else aero_linear
    pts = _lookup_points(rng)
    mix = jnp.asarray(rng.normal(size=_stacked(_table_values_point.fun, model, pts[0]).shape))
    _assert_close([("hessian", _lookup_derivatives(_table_values_point, model, pts, mix, True),
                    _lookup_derivatives(_table_values_point.fun, model, pts, mix, True))])
