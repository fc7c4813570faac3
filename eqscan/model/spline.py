"""One-dimensional cardinal bases for tensor-product table fits.

Both fits offered by eqscan are *linear in the table data*: on an axis with knots
x_0 < ... < x_{n-1} the fitted value is f(x) = w(x) · y with a weight vector w(x) of
length n that depends on the axis alone. A table on several axes is then the tensor
product f(α, β) = w_α(α)ᵀ T w_β(β), which

* evaluates at scattered points as one matrix product per axis group, the weights being
  shared by every table on the same axes, and
* evaluates on a tensor-product grid as W_α T W_βᵀ (two matrix products), the fast path
  of the α–β scan.

Methods (static):

``"c1"`` (default) — piecewise cubic Hermite interpolation with the three-point
(Bessel) slopes d_k = (h_k s_{k-1} + h_{k-1} s_k)/(h_{k-1} + h_k), one-sided three-point
slopes at the ends. It reproduces every node, has a continuous first derivative, is exact
for quadratics, and each piece depends on four nodes only. Outside the axis it *holds*
the end value C¹-smoothly: f(x_end + δ) = y_end + d_end·ρ(δ), ρ(δ) = δ − δ²/(2w) for
δ < w and w/2 beyond, with w the width of the end interval, so the slope decays linearly
to zero over one interval and the value stays bounded.

``"linear"`` — multilinear interpolation with the query clamped to the axis range: the
lookup of the public F-16 simulators, for cross-checks.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

METHODS = ("c1", "linear")


def bessel_slope_matrix(knots: np.ndarray) -> np.ndarray:
    """Matrix D (n, n) with slopes d = D y of the three-point (parabolic) estimate."""
    x = np.asarray(knots, dtype=np.float64)
    n = x.size
    D = np.zeros((n, n))
    if n == 2:
        D[:, 0], D[:, 1] = -1 / (x[1] - x[0]), 1 / (x[1] - x[0])
        return D
    h = np.diff(x)
    for k in range(1, n - 1):
        h0, h1 = h[k - 1], h[k]
        # d_k = (h1 s0 + h0 s1)/(h0 + h1), s0 = (y_k - y_{k-1})/h0, s1 = (y_{k+1} - y_k)/h1
        D[k, k - 1] = -h1 / (h0 * (h0 + h1))
        D[k, k] = (h1 / h0 - h0 / h1) / (h0 + h1)
        D[k, k + 1] = h0 / (h1 * (h0 + h1))
    # ends: slope of the parabola through the three end nodes
    h0, h1 = h[0], h[1]
    D[0, 0] = -(2 * h0 + h1) / (h0 * (h0 + h1))
    D[0, 1] = (h0 + h1) / (h0 * h1)
    D[0, 2] = -h0 / (h1 * (h0 + h1))
    h0, h1 = h[-1], h[-2]
    D[-1, -1] = (2 * h0 + h1) / (h0 * (h0 + h1))
    D[-1, -2] = -(h0 + h1) / (h0 * h1)
    D[-1, -3] = h0 / (h1 * (h0 + h1))
    return D


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AxisBasis:
    """An axis with its precomputed slope matrix; ``method`` is static.

    knots: (n,) breakpoints (table units, degrees for angles).
    slopes: (n, n) matrix D of :func:`bessel_slope_matrix`.
    """

    knots: jax.Array
    slopes: jax.Array
    method: str = dataclasses.field(default="c1", metadata=dict(static=True))

    @classmethod
    def build(cls, knots, method: str = "c1") -> "AxisBasis":
        if method not in METHODS:
            raise ValueError(f"spline method {method!r}: expected one of {METHODS}")
        knots = np.asarray(knots, dtype=np.float64)
        return cls(jnp.asarray(knots), jnp.asarray(bessel_slope_matrix(knots)), method)

    @property
    def size(self) -> int:
        return self.knots.shape[0]


def _hold_ramp(delta: jax.Array, width: jax.Array) -> jax.Array:
    """ρ(δ) = δ − δ²/(2w) on 0 ≤ δ < w, w/2 beyond, 0 for δ ≤ 0 (C¹ at δ = 0 and δ = w)."""
    d = jnp.clip(delta, 0.0, width)
    return d - d * d / (2.0 * width)


def _interval(axis: AxisBasis, x: jax.Array) -> jax.Array:
    """The interval k (0 … n − 2) of x clipped to the axis."""
    knots = axis.knots
    xc = jnp.clip(x, knots[0], knots[-1])
    # compare_all: n ≤ 20 knots, so one vectorised comparison beats a binary-search loop
    # (XLA:CPU runs the default method as a loop)
    return jnp.clip(jnp.searchsorted(knots, xc, side="right", method="compare_all") - 1,
                    0, axis.size - 2)


def _cardinal(axis: AxisBasis, x: jax.Array, k: jax.Array, cols=None) -> jax.Array:
    """The cardinal weights of x (interval k) on the nodes ``cols`` (x.shape + (c,)), on all
    n nodes if None.

    Hermite piece: w = e_k h00(t) + e_k+1 h01(t) + h h10(t) D_k + h h11(t) D_k+1 on
    t = (x − x_k)/h, plus the holds beyond the ends ρ(x − x_end) D_end − ρ(x_0 − x) D_0.
    """
    knots, D = axis.knots, axis.slopes
    if cols is None:
        node = lambda i: jax.nn.one_hot(i, axis.size, dtype=x.dtype)
        row = lambda i: D[i]
    else:
        node = lambda i: (cols == i[..., None]).astype(x.dtype)
        row = lambda i: D[jnp.asarray(i)[..., None], cols]
    h = knots[k + 1] - knots[k]
    t = (jnp.clip(x, knots[0], knots[-1]) - knots[k]) / h
    e0, e1 = node(k), node(k + 1)
    if axis.method == "linear":
        return e0 * (1 - t)[..., None] + e1 * t[..., None]
    t2, t3 = t * t, t * t * t
    h00, h01 = 2 * t3 - 3 * t2 + 1, -2 * t3 + 3 * t2
    h10, h11 = (t3 - 2 * t2 + t) * h, (t3 - t2) * h
    w = (e0 * h00[..., None] + e1 * h01[..., None]
         + h10[..., None] * row(k) + h11[..., None] * row(k + 1))
    lo = _hold_ramp(knots[0] - x, knots[1] - knots[0])
    hi = _hold_ramp(x - knots[-1], knots[-1] - knots[-2])
    return w + hi[..., None] * row(-1) - lo[..., None] * row(0)


def weights(axis: AxisBasis, x: jax.Array) -> jax.Array:
    """Cardinal weights w(x) with f(x) = w(x)·y for any data y on ``axis``.

    x: any shape, table units. Returns x.shape + (n,).
    """
    x = jnp.asarray(x, dtype=axis.knots.dtype)
    return _cardinal(axis, x, _interval(axis, x))


def _node_window(axis: AxisBasis, x: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(k, s, s + [0 … m)) for x: its interval k and window start s = clip(k − 1, 0, n − m)
    (int32), m = min(4, n)."""
    k = _interval(axis, x)
    m = min(4, axis.size)
    s = jnp.clip(k - 1, 0, axis.size - m).astype(jnp.int32)
    return k, s, s[..., None] + jnp.arange(m)


def local_weights(axis: AxisBasis, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(s, w) with w = weights(axis, x)[s : s + m], m = min(4, n): every nonzero weight.

    A Hermite piece on [x_k, x_k+1] uses nodes k−1…k+2 (the slopes are three-point), the
    holds beyond the ends use the end slopes (nodes 0…2, n−3…n−1), the linear fit nodes
    k, k+1; so the window s = clip(k − 1, 0, n − m) holds them all and a table at a point
    is a contraction over m nodes per axis instead of n. The weights are computed on the
    window's nodes only.
    """
    x = jnp.asarray(x, dtype=axis.knots.dtype)
    k, s, cols = _node_window(axis, x)
    return s, _cardinal(axis, x, k, cols)


def local_weights_and_slopes(axis: AxisBasis, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(s, W) with W = [w, dw/dx] (x.shape + (m, 2)) on the window s of :func:`local_weights`.

    dw/dx is the forward-mode derivative of the weights (the C¹ holds included), so a
    table's value and slope at x come from one contraction of its window with W.
    """
    x = jnp.asarray(x, dtype=axis.knots.dtype)
    k, s, cols = _node_window(axis, x)
    w, dw = jax.jvp(lambda y: _cardinal(axis, y, k, cols), (x,), (jnp.ones_like(x),))
    return s, jnp.stack([w, dw], axis=-1)


def smooth_clip(x: jax.Array, lo: float, hi: float, blend: float) -> jax.Array:
    """C¹ limiter: x inside [lo + b, hi − b], lo/hi beyond, quadratic blends of half-width b.

    Near hi: x − (x − hi + b)²/(4b) on [hi − b, hi + b]; symmetric near lo. ``blend`` = 0
    gives the hard clip of the public simulators.
    """
    if blend <= 0:
        return jnp.clip(x, lo, hi)
    up = jnp.clip(x - hi + blend, 0.0, 2 * blend)
    down = jnp.clip(lo + blend - x, 0.0, 2 * blend)
    return jnp.clip(x, lo - blend, hi + blend) - up * up / (4 * blend) + down * down / (4 * blend)


def evaluate(bases: tuple[AxisBasis, ...], table: jax.Array, *coords: jax.Array) -> jax.Array:
    """Tensor-product fit of ``table`` (shape (n_1, …, n_d)) at scattered points.

    coords: d arrays (broadcast together), one per axis of ``bases``, in table units.
    """
    coords = jnp.broadcast_arrays(*[jnp.asarray(c, dtype=jnp.float64) for c in coords])
    nd = coords[0].ndim
    out = jnp.tensordot(weights(bases[0], coords[0]), table, axes=1)   # (..., n_2, ..., n_d)
    for k, (basis, x) in enumerate(zip(bases[1:], coords[1:]), start=2):
        w = weights(basis, x).reshape(x.shape + (basis.size,) + (1,) * (table.ndim - k))
        out = jnp.sum(out * w, axis=nd)
    return out
