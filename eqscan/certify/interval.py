"""Interval arithmetic in float64 with an explicit rounding-error bound (no directed rounding).

XLA has no directed rounding modes, so every operation is computed in round-to-nearest
and its result widened outward by a bound of its rounding error (docs/certify.md):

* ``+ − × ÷ √`` are correctly rounded (IEEE 754), so a computed endpoint x̃ satisfies
  |x̃ − x| ≤ u|x| (u = 2⁻⁵³) plus an underflow term. :func:`down` / :func:`up` move x̃ by
  ``REL |x̃| + ABS`` with REL = 4u, ABS = 2⁻¹⁰⁰⁰ (covers flush-to-zero of subnormals and
  the rounding of the widening itself), so the widened endpoint is on the safe side.
* ``sin``/``cos`` of XLA are not correctly rounded; their error is taken as at most
  ``TRIG_ABS`` = 2⁻⁴⁸ (16 ulp of 1) absolute — an assumption, checked against the C
  library at 2·10⁵ points in tests/test_certify_interval.py.
* 0·∞ is taken as 0; a NaN endpoint (∞ − ∞) becomes −∞ / +∞: an operation never returns a narrower
  interval than the truth, at worst the whole line.

:class:`Interval` is a PyTree (lo, hi) of equal-shape arrays; Python floats mixed in are
exact point values. Division by an interval that contains 0 gives (−∞, +∞).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

U = 2.0 ** -53
REL = 4 * U
ABS = 2.0 ** -1000
TRIG_ABS = 2.0 ** -48


def down(x):
    """A lower bound of the exact value of which x is the round-to-nearest result.

    min(x(1 − REL), x(1 + REL)) − ABS = x − REL|x| − ABS up to one more rounding (covered:
    REL = 4u); ±∞ stay, NaN stays NaN (callers that can make NaN map it, see __mul__).
    """
    x = jnp.asarray(x, jnp.float64)
    return jnp.minimum(x * (1 - REL), x * (1 + REL)) - ABS


def up(x):
    """An upper bound of the exact value of which x is the round-to-nearest result."""
    x = jnp.asarray(x, jnp.float64)
    return jnp.maximum(x * (1 - REL), x * (1 + REL)) + ABS


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Interval:
    """[lo, hi] elementwise (arrays of one shape, float64)."""

    lo: jax.Array
    hi: jax.Array

    @classmethod
    def point(cls, x) -> "Interval":
        x = jnp.asarray(x, jnp.float64)
        return cls(x, x)

    @property
    def shape(self):
        return jnp.shape(self.lo)

    @property
    def width(self):
        return self.hi - self.lo

    @property
    def mid(self):
        return 0.5 * self.lo + 0.5 * self.hi

    def contains_zero(self):
        return (self.lo <= 0) & (self.hi >= 0)

    def __getitem__(self, idx) -> "Interval":
        return Interval(self.lo[idx], self.hi[idx])

    def __neg__(self) -> "Interval":
        return Interval(-self.hi, -self.lo)

    def __add__(self, other) -> "Interval":
        if _is_dual(other):
            return NotImplemented
        o = lift(other)
        return _fenced(_nan_to(down(self.lo + o.lo), -jnp.inf), _nan_to(up(self.hi + o.hi), jnp.inf))

    __radd__ = __add__

    def __sub__(self, other) -> "Interval":
        if _is_dual(other):
            return NotImplemented
        return self + (-lift(other))

    def __rsub__(self, other) -> "Interval":
        return lift(other) - self

    def __mul__(self, other) -> "Interval":
        if _is_dual(other):
            return NotImplemented
        o = lift(other)
        a, b, c, d = (_times(self.lo, o.lo), _times(self.lo, o.hi),
                      _times(self.hi, o.lo), _times(self.hi, o.hi))
        lo = jnp.minimum(jnp.minimum(a, b), jnp.minimum(c, d))
        hi = jnp.maximum(jnp.maximum(a, b), jnp.maximum(c, d))
        return _fenced(_nan_to(down(lo), -jnp.inf), _nan_to(up(hi), jnp.inf))

    __rmul__ = __mul__

    def reciprocal(self) -> "Interval":
        bad = self.contains_zero() | jnp.isnan(self.lo) | jnp.isnan(self.hi)
        return _fenced(jnp.where(bad, -jnp.inf, down(1.0 / self.hi)),
                       jnp.where(bad, jnp.inf, up(1.0 / self.lo)))

    def __truediv__(self, other) -> "Interval":
        if _is_dual(other):
            return NotImplemented
        return self * lift(other).reciprocal()

    def __rtruediv__(self, other) -> "Interval":
        return lift(other) * self.reciprocal()


def _fenced(lo, hi) -> "Interval":
    """The result of one operation, kept out of its consumers' fusions.

    Every endpoint feeds several products and both widenings of the next operation; left to
    itself XLA fuses whole chains and recomputes shared producers per consumer, which grew
    compile and run time exponentially with the depth of σ's formula. The barrier makes
    each interval operation one small fused kernel.
    """
    lo, hi = jax.lax.optimization_barrier((lo, hi))
    return Interval(lo, hi)


def _times(x, y):
    """x·y with 0·∞ = 0 (an endpoint 0 times an unbounded one bounds nothing away)."""
    return jnp.where((x == 0) | (y == 0), 0.0, x * y)


def _nan_to(x, value):
    return jnp.where(jnp.isnan(x), value, x)


def _is_dual(x) -> bool:
    """A value with a gradient (eqscan.certify.dual.Dual): let it handle the operation."""
    return hasattr(x, "grad")


def lift(x) -> Interval:
    """An Interval as is; a number or array as the exact point interval."""
    return x if isinstance(x, Interval) else Interval.point(x)


def square(x: Interval) -> Interval:
    """x² without the dependency of x·x: [0, max] when x ∋ 0."""
    a, b = x.lo * x.lo, x.hi * x.hi
    lo = jnp.where(x.contains_zero(), 0.0, down(jnp.minimum(a, b)))
    return _fenced(jnp.maximum(lo, 0.0), up(jnp.maximum(a, b)))


def sqrt(x: Interval) -> Interval:
    """√x over the part of x that is ≥ 0 (the caller decides what x < 0 means)."""
    return _fenced(jnp.maximum(down(jnp.sqrt(jnp.maximum(x.lo, 0.0))), 0.0),
                   up(jnp.sqrt(jnp.maximum(x.hi, 0.0))))


def _hits(x: Interval, phase):
    """Whether x contains a point phase + 2kπ (tested on x widened by 1e-12 rad)."""
    k = jnp.ceil((x.lo - 1e-12 - phase) / (2 * jnp.pi))
    return phase + 2 * jnp.pi * k <= x.hi + 1e-12


def cos(x: Interval) -> Interval:
    """cos over x: endpoint values, 1 where x meets 2kπ, −1 where it meets (2k+1)π."""
    a, b = jnp.cos(x.lo), jnp.cos(x.hi)
    lo = jnp.where(_hits(x, jnp.pi), -1.0, jnp.minimum(a, b) - TRIG_ABS)
    hi = jnp.where(_hits(x, 0.0), 1.0, jnp.maximum(a, b) + TRIG_ABS)
    wide = (x.hi - x.lo) >= 2 * jnp.pi
    return _fenced(jnp.where(wide, -1.0, jnp.maximum(lo, -1.0)),
                   jnp.where(wide, 1.0, jnp.minimum(hi, 1.0)))


def sin(x: Interval) -> Interval:
    """sin x = cos(x − π/2), the shift enclosed outward."""
    return cos(Interval(down(x.lo - jnp.pi / 2), up(x.hi - jnp.pi / 2)))


def hull(x: Interval, axis) -> Interval:
    """The smallest interval holding every element along ``axis``."""
    return Interval(jnp.min(x.lo, axis=axis), jnp.max(x.hi, axis=axis))


def intersect(x: Interval, y: Interval) -> Interval:
    """x ∩ y (lo > hi where empty)."""
    return Interval(jnp.maximum(x.lo, y.lo), jnp.minimum(x.hi, y.hi))


def where(cond, x: Interval, y: Interval) -> Interval:
    x, y = lift(x), lift(y)
    return Interval(jnp.where(cond, x.lo, y.lo), jnp.where(cond, x.hi, y.hi))
