"""Interval machinery of eqscan.certify: outward arithmetic, table enclosures, branch and prune
on a manufactured problem with known zeros, and a narrowed enclosure that must fail."""

from __future__ import annotations

import math
from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import eqscan  # noqa: F401  (float64)
from eqscan._compile import jit
from eqscan.certify import cells as cl
from eqscan.certify import dual as du
from eqscan.certify import interval as iv
from eqscan.certify import manufactured
from eqscan.certify.dual import Dual
from eqscan.certify.interval import Interval
from eqscan.certify.prune import (EXCLUDED_F0, EXCLUDED_F1, UNDECIDED, UNIQUE, PruneSettings,
                                  branch_and_prune)
from eqscan.model.spline import evaluate

RNG = np.random.default_rng(17)


def _random_intervals(n, scale=10.0):
    a, b = RNG.normal(0, scale, n), RNG.normal(0, scale, n)
    return np.minimum(a, b), np.maximum(a, b)


def test_arithmetic_contains_exact_results_of_every_operation():
    """x op y for points of X, Y (exact rationals) lies in X op Y (outward rounding)."""
    lo1, hi1 = _random_intervals(300)
    lo2, hi2 = _random_intervals(300)
    X, Y = Interval(jnp.asarray(lo1), jnp.asarray(hi1)), Interval(jnp.asarray(lo2), jnp.asarray(hi2))
    ops = {"add": (X + Y, lambda a, b: a + b), "sub": (X - Y, lambda a, b: a - b),
           "mul": (X * Y, lambda a, b: a * b), "div": (X / Y, lambda a, b: a / b)}
    for name, (Z, exact) in ops.items():
        lo, hi = np.asarray(Z.lo), np.asarray(Z.hi)
        for i in range(0, 300, 7):
            for s, t in ((0.0, 0.0), (1.0, 1.0), (0.3, 0.8), (1.0, 0.0)):
                a = Fraction(lo1[i]) + Fraction(s) * (Fraction(hi1[i]) - Fraction(lo1[i]))
                b = Fraction(lo2[i]) + Fraction(t) * (Fraction(hi2[i]) - Fraction(lo2[i]))
                if name == "div" and lo2[i] <= 0 <= hi2[i]:
                    assert np.isinf(lo[i]) and np.isinf(hi[i])
                    continue
                z = exact(a, b)
                assert Fraction(lo[i]) <= z <= Fraction(hi[i]), (name, i)


def test_outward_rounding_is_strict_where_round_to_nearest_is_wrong():
    """0.1 + 0.2 rounds to a float above the exact sum of the two floats' values; the
    enclosure still holds the exact sum, and is no wider than a few ulps."""
    Z = Interval.point(0.1) + Interval.point(0.2)
    exact = Fraction(0.1) + Fraction(0.2)
    assert Fraction(float(Z.lo)) < exact < Fraction(float(Z.hi))
    assert float(Z.hi - Z.lo) < 8 * np.spacing(0.3)


def test_trig_sqrt_square_enclose_the_c_library_values():
    """cos, sin, sqrt, square over random intervals hold math.* at sampled points; this also
    checks the assumed error bound TRIG_ABS of XLA's sin/cos against the C library."""
    lo, hi = _random_intervals(2000, 3.0)
    X = Interval(jnp.asarray(lo), jnp.asarray(hi))
    encl = {"cos": (iv.cos(X), math.cos), "sin": (iv.sin(X), math.sin),
            "square": (iv.square(X), lambda x: x * x)}
    t = RNG.uniform(size=(2000, 20))
    pts = lo[:, None] + t * (hi - lo)[:, None]
    for name, (Z, f) in encl.items():
        vals = np.vectorize(f)(pts)
        assert np.all(vals >= np.asarray(Z.lo)[:, None]) and np.all(vals <= np.asarray(Z.hi)[:, None]), name
    # XLA's sin/cos against the C library on 2e5 points: within TRIG_ABS / 4
    x = RNG.uniform(-4, 4, 200_000)
    for jf, mf in ((jnp.cos, math.cos), (jnp.sin, math.sin)):
        err = np.max(np.abs(np.asarray(jf(jnp.asarray(x))) - np.vectorize(mf)(x)))
        assert err <= iv.TRIG_ABS / 4
    S = iv.sqrt(Interval(jnp.abs(X.lo), jnp.abs(X.lo) + jnp.abs(X.hi)))
    v = np.sqrt(np.abs(lo))
    assert np.all(np.asarray(S.lo) <= v) and np.all(v <= np.asarray(S.hi))


def test_dual_gradient_encloses_autodiff_gradient():
    """∇f over a box (interval forward mode) holds jax.grad of f at points of the box."""
    def f_dual(x, y):
        return du.sin(x * y) / (du.square(x) + 1.0) + du.sqrt(du.square(y) + 2.0) * x

    def f_point(p):
        x, y = p
        return jnp.sin(x * y) / (x * x + 1.0) + jnp.sqrt(y * y + 2.0) * x

    lo = RNG.uniform(-2, 2, (200, 2))
    hi = lo + RNG.uniform(0.01, 0.5, (200, 2))
    d = f_dual(Dual.variable(lo[:, 0], hi[:, 0], 0, 2), Dual.variable(lo[:, 1], hi[:, 1], 1, 2))
    pts = lo[:, None, :] + RNG.uniform(size=(200, 10, 2)) * (hi - lo)[:, None, :]
    val = np.asarray(jax.vmap(jax.vmap(f_point))(jnp.asarray(pts)))
    grad = np.asarray(jax.vmap(jax.vmap(jax.grad(f_point)))(jnp.asarray(pts)))
    assert np.all(val >= np.asarray(d.value.lo)[:, None] - 1e-15)
    assert np.all(val <= np.asarray(d.value.hi)[:, None] + 1e-15)
    assert np.all(grad >= np.asarray(d.grad.lo)[:, None, :] - 1e-15)
    assert np.all(grad <= np.asarray(d.grad.hi)[:, None, :] + 1e-15)


# ---------------------------------------------------------------- fitted tables

def _box_enclosure_2d(aero, T, lo, hi):
    a1, b1 = cl.axis_cells(aero.alpha1), cl.axis_cells(aero.beta1)
    C, E = cl.cell_coefficients_2d(a1, b1, T, jnp.zeros_like(T))
    sa, sb = cl.box_side(a1, lo[:, 0], hi[:, 0]), cl.box_side(b1, lo[:, 1], hi[:, 1])
    c, e = C[:, sa.cell, sb.cell], E[:, sa.cell, sb.cell]
    return cl.bernstein_range_2d(c, e, sa.L3, sb.L3), sa.inside & sb.inside


_evaluate = jit(evaluate)         # the fit's point values, compiled once per shape


def _boxes_in_cells(aero, n, frac):
    ka, kb = np.asarray(aero.alpha1.knots), np.asarray(aero.beta1.knots)
    ia, ib = RNG.integers(0, ka.size - 1, n), RNG.integers(0, kb.size - 1, n)
    ha, hb = np.diff(ka)[ia], np.diff(kb)[ib]
    fa, fb = RNG.uniform(0, 1 - frac, n), RNG.uniform(0, 1 - frac, n)
    lo = np.stack([ka[ia] + fa * ha, kb[ib] + fb * hb], 1)
    return lo, lo + frac * np.stack([ha, hb], 1)


@pytest.mark.parametrize("method", ["c1", "linear"])
def test_every_fitted_table_enclosure_holds_point_values(tables, method):
    """Each ALPHA1 × BETA1 table (the 12 of the 2-D group and the 3-D ones at δe = 0): the
    Bernstein enclosure on random boxes holds the fit's values at 32 random points each."""
    from eqscan.model.aero import build_aero
    aero = build_aero(tables, method)
    T = jnp.concatenate([aero.t2_a1, aero.t3_dh1[..., 2], aero.t3_dh2[..., 1]])
    lo, hi = _boxes_in_cells(aero, 300, 0.3)
    enc, inside = _box_enclosure_2d(aero, T, jnp.asarray(lo), jnp.asarray(hi))
    assert bool(jnp.all(inside))
    pts = lo[:, None, :] + RNG.uniform(size=(300, 32, 2)) * (hi - lo)[:, None, :]
    for k in range(T.shape[0]):
        v = np.asarray(_evaluate((aero.alpha1, aero.beta1), T[k], pts[..., 0], pts[..., 1]))
        tol = 1e-13 * np.max(np.abs(np.asarray(T[k])))     # the point evaluation's own rounding
        assert np.all(v >= np.asarray(enc.lo[k])[:, None] - tol)
        assert np.all(v <= np.asarray(enc.hi[k])[:, None] + tol)


def test_table_enclosure_excess_shrinks_quadratically(aero):
    """Bernstein enclosure minus the sampled range: O(h²) as the box shrinks (halving h
    divides the excess by ≥ 3), while the width itself is O(h)."""
    T = aero.t2_a1[:4]
    centre_lo, _ = _boxes_in_cells(aero, 200, 0.5)
    excess, width = [], []
    ka, kb = np.asarray(aero.alpha1.knots), np.asarray(aero.beta1.knots)
    for frac in (0.4, 0.2, 0.1, 0.05):
        lo = centre_lo
        ia = np.searchsorted(ka, lo[:, 0], side="right") - 1
        ib = np.searchsorted(kb, lo[:, 1], side="right") - 1
        hi = lo + frac * np.stack([np.diff(ka)[ia], np.diff(kb)[ib]], 1)
        enc, _ = _box_enclosure_2d(aero, T, jnp.asarray(lo), jnp.asarray(hi))
        g = np.linspace(0, 1, 21)
        pa = lo[:, 0, None, None] + g[None, :, None] * (hi - lo)[:, 0, None, None]
        pb = lo[:, 1, None, None] + g[None, None, :] * (hi - lo)[:, 1, None, None]
        pa, pb = np.broadcast_arrays(pa, pb)
        v = np.stack([np.asarray(_evaluate((aero.alpha1, aero.beta1), T[k], pa, pb))
                      for k in range(T.shape[0])]).reshape(T.shape[0], lo.shape[0], -1)
        rng_w = v.max(-1) - v.min(-1)
        excess.append(np.sum(np.asarray(enc.hi - enc.lo) - rng_w))
        width.append(np.sum(np.asarray(enc.hi - enc.lo)))
    ratios = np.array(excess[:-1]) / np.array(excess[1:])
    assert np.all(ratios >= 3.0), ratios
    wr = np.array(width[:-1]) / np.array(width[1:])
    assert np.all((wr > 1.6) & (wr < 2.6)), wr


# ---------------------------------------------------------------- branch and prune

STEP, ROOTS, _tiling = manufactured.STEP, manufactured.ROOTS, manufactured.tiling


def _holding(res, label, point):
    b = res
    return np.flatnonzero((b.label == label) & np.all((b.lo <= point) & (b.hi >= point), axis=1))


def test_manufactured_problem_certified_exactly():
    """Every known zero lies in a unique box (its Krawczyk box), no other box is unique,
    nothing is undecided, and the boxes tile the domain for both labels."""
    lo, hi, label = _tiling()
    res = branch_and_prune(STEP, None, lo, hi, label, PruneSettings(min_width=1e-3, chunk=256))
    assert np.sum(res.status == UNDECIDED) == 0
    for lab, roots in ROOTS.items():
        unique = np.flatnonzero((res.status == UNIQUE) & (res.label == lab))
        assert unique.size == len(roots)
        for root in roots:
            hits = np.intersect1d(_holding(res, lab, np.array(root)), unique)
            assert hits.size == 1
            k = hits[0]
            assert np.all(res.k_lo[k] <= root) and np.all(np.array(root) <= res.k_hi[k])
        assert res.area(UNIQUE, lab) + sum(res.area(s, lab) for s in range(1, 5)) == pytest.approx(36.0)


def test_narrowed_enclosure_makes_the_certificate_fail():
    """Shrinking the enclosures to 1e-3 of their width (no longer enclosures) makes the run
    exclude boxes that hold known zeros: the check of the known zeros against the excluded
    boxes, which the correct run passes, fails."""
    lo, hi, label = _tiling()
    s = PruneSettings(min_width=1e-3, chunk=256)
    narrow = branch_and_prune(STEP, 1e-3, lo, hi, label, s)
    good = branch_and_prune(STEP, None, lo, hi, label, s)

    def zeros_in_excluded(res):
        return sum(bool(np.any(np.isin(res.status[_holding(res, lab, np.array(r))],
                                       (EXCLUDED_F0, EXCLUDED_F1))))
                   for lab, roots in ROOTS.items() for r in roots)

    assert zeros_in_excluded(good) == 0
    assert zeros_in_excluded(narrow) > 0
