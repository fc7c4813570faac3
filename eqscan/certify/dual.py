"""Interval forward-mode differentiation: a value enclosure and a gradient enclosure.

A :class:`Dual` holds, over a box X of the unknowns x ∈ ℝᵐ, an interval ``value`` ⊇ f(X)
and an interval vector ``grad`` ⊇ ∇f(X) (last axis m). The rules are the chain rule with
every factor replaced by its enclosure over X, e.g. ∇(fg) ⊆ f(X)∇g(X) + g(X)∇f(X),
∇(f/g) ⊆ (∇f(X) − (f/g)(X)∇g(X))/g(X), ∇√f ⊆ ∇f(X)/(2√f(X)): each is the range over
X of the exact derivative, by the inclusion property of interval arithmetic
(:mod:`eqscan.certify.interval`). So one evaluation of a function written with these
operators gives both F(X) and the interval Jacobian J(X) that Krawczyk's test needs.

Every operation is its own compiled kernel (:func:`_kernel`), vectorised over all boxes of
a batch. Inside a jitted function the kernels are inlined; called from the host they let
a long formula (the F-16 reduced model, :mod:`eqscan.certify.f16`) run as a sequence of
small programs: one compilation per operation and operand shape, instead of one program
whose compile time grows faster than linearly with its length (docs/certify.md, *Speed*).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from eqscan._compile import jit
from eqscan.certify import interval as iv
from eqscan.certify.interval import Interval


def _kernel(op):
    """``op`` jitted: a few interval operations, compiled once per operand shape."""
    return jit(op)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Dual:
    """value: Interval (...); grad: Interval (..., m)."""

    value: Interval
    grad: Interval

    @classmethod
    def variable(cls, lo, hi, index: int, m: int) -> "Dual":
        """The unknown x_index over [lo, hi]: gradient the unit vector e_index."""
        lo = jnp.asarray(lo, jnp.float64)
        e = jnp.broadcast_to(jnp.eye(m)[index], lo.shape + (m,))
        return cls(Interval(lo, jnp.asarray(hi, jnp.float64)), Interval.point(e))

    @classmethod
    def constant(cls, value: Interval, m: int) -> "Dual":
        z = jnp.zeros(value.shape + (m,))
        return cls(value, Interval(z, z))

    def _other(self, other) -> "Dual":
        if isinstance(other, Dual):
            return other
        return Dual.constant(iv.lift(other), self.grad.shape[-1])

    @_kernel
    def __neg__(self) -> "Dual":
        return Dual(-self.value, -self.grad)

    @_kernel
    def __add__(self, other) -> "Dual":
        o = self._other(other)
        return Dual(self.value + o.value, self.grad + o.grad)

    __radd__ = __add__

    @_kernel
    def __sub__(self, other) -> "Dual":
        return self + (-self._other(other))

    @_kernel
    def __rsub__(self, other) -> "Dual":
        return self._other(other) - self

    @_kernel
    def __mul__(self, other) -> "Dual":
        o = self._other(other)
        return Dual(self.value * o.value, _col(self.value) * o.grad + _col(o.value) * self.grad)

    __rmul__ = __mul__

    @_kernel
    def __truediv__(self, other) -> "Dual":
        o = self._other(other)
        q = self.value / o.value
        return Dual(q, (self.grad - _col(q) * o.grad) / _col(o.value))

    @_kernel
    def __rtruediv__(self, other) -> "Dual":
        return self._other(other) / self


def _col(x: Interval) -> Interval:
    return Interval(x.lo[..., None], x.hi[..., None])


@_kernel
def square(x: Dual) -> Dual:
    return Dual(iv.square(x.value), _col(x.value) * x.grad * 2.0)


@_kernel
def sqrt(x: Dual) -> Dual:
    """√x over x ≥ 0; the gradient is unbounded where x may vanish."""
    s = iv.sqrt(x.value)
    return Dual(s, x.grad / (_col(s) * 2.0))


@_kernel
def cos(x: Dual) -> Dual:
    return Dual(iv.cos(x.value), -(_col(iv.sin(x.value)) * x.grad))


@_kernel
def sin(x: Dual) -> Dual:
    return Dual(iv.sin(x.value), _col(iv.cos(x.value)) * x.grad)


@_kernel
def where(cond, x: Dual, y: Dual) -> Dual:
    return Dual(iv.where(cond, x.value, y.value), iv.where(cond[..., None], x.grad, y.grad))


@_kernel
def intersect(x: Dual, y: Dual) -> Dual:
    """Both enclose the same function: keep the intersection of values and gradients."""
    return Dual(iv.intersect(x.value, y.value), iv.intersect(x.grad, y.grad))
