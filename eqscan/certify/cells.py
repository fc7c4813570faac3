"""Fitted tables as piecewise polynomials, and their Bernstein enclosures on boxes.

Every fit of :mod:`eqscan.model.spline` is, on each *cell* of an axis, a cubic in the
local coordinate u = (x − e_c)/h_c ∈ [0, 1] whose power coefficients are linear in the
node data y: a = Hp_c G_c y. G_c (4, n) picks node values and Bessel slopes (rows of the
model's slope matrix D, exactly as stored) and Hp_c (4, 4) is the Hermite-to-power map,
whose entries (0, ±1, ±2, ±3, ±h, ±2h, ±h/2) are exact in float64:

* cell [x_k, x_k+1] (c1): y_k(1 − 3u² + 2u³) + y_k+1(3u² − 2u³) + h d_k(u − 2u² + u³)
  + h d_k+1(u³ − u²);
* the C¹ holds beyond the ends (c1): y₀ − d₀w₀(1 − u²)/2 on [x₀ − w₀, x₀] and the constant
  y₀ − d₀w₀/2 below; y_e + d_e w_e(u − u²/2) on [x_e, x_e + w_e] and y_e + d_e w_e/2 above
  (:func:`eqscan.model.spline._hold_ramp`);
* ``linear``: y_k + (y_k+1 − y_k)u inside, the end values (clamped) outside.

A tensor-product table T on a cell pair is the bicubic C = Hp_a G_a T G_bᵀ Hp_bᵀ. On a
sub-box [t0, t0 + w] × [s0, s0 + v] of the cell the Taylor shift S(t0, w) (entries
C(j, i) wⁱ t0^(j−i)) and the power-to-Bernstein map M (entries C(k, i)/C(3, i)) give the
Bernstein coefficients B = M S C Sᵀ Mᵀ, and the range over the box lies in
[min B, max B] (convex-hull property). Its excess over the true range is O(h²) in the
box width h. Derivatives use the same construction on the derivative polynomial.

Rounding: each linear step Y = L X is computed with a bound E_Y = |L| E_X + γ_n |L||X|
(γ_n = n u/(1 − n u), n the inner length plus the rounding steps of L's entries), the
standard bound for floating-point dot products; the enclosure is widened by the final E.
"""

from __future__ import annotations

import dataclasses
from math import comb

import jax
import jax.numpy as jnp
import numpy as np

from eqscan.certify.interval import U, Interval, down, up
from eqscan.model.spline import AxisBasis

#: length added beyond the outer hold cells (deg): far beyond any angle the model sees
FAR_DEG = 1.0e4


def gamma(n: int) -> float:
    """γ_n = n u/(1 − n u), widened by 1 % for the rounding of the bound itself."""
    return 1.01 * n * U / (1 - n * U)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AxisCells:
    """Cells of one fitted axis: edges (C+1,), Hp (C, 4, 4), G (C, 4, n)."""

    edges: jax.Array
    Hp: jax.Array
    G: jax.Array


def axis_cells(axis: AxisBasis) -> AxisCells:
    """The cells (below-hold, ramp, n−1 table cells, ramp, above-hold) of a fitted axis."""
    x = np.asarray(axis.knots)
    D = np.asarray(axis.slopes)
    n = x.size
    w0, we = x[1] - x[0], x[-1] - x[-2]
    edges = np.concatenate([[x[0] - w0 - FAR_DEG, x[0] - w0], x, [x[-1] + we, x[-1] + we + FAR_DEG]])
    e = np.eye(n)
    Hp, G = [], []

    def cell(hp, rows):
        Hp.append(np.asarray(hp, float))
        G.append(np.stack(list(rows) + [np.zeros(n)] * (4 - len(rows))))

    linear = axis.method == "linear"
    hw0, hwe = (0.0, 0.0) if linear else (w0 / 2, we / 2)
    const_lo = [[1, -hw0, 0, 0], [0] * 4, [0] * 4, [0] * 4]
    cell(const_lo, [e[0], D[0]])
    cell(const_lo if linear else [[1, -hw0, 0, 0], [0] * 4, [0, hw0, 0, 0], [0] * 4], [e[0], D[0]])
    for k in range(n - 1):
        h = x[k + 1] - x[k]
        if linear:
            cell([[1, 0, 0, 0], [-1, 1, 0, 0], [0] * 4, [0] * 4], [e[k], e[k + 1]])
        else:
            cell([[1, 0, 0, 0], [0, 0, h, 0], [-3, 3, -2 * h, -h], [2, -2, h, h]],
                 [e[k], e[k + 1], D[k], D[k + 1]])
    const_hi = [[1, hwe, 0, 0], [0] * 4, [0] * 4, [0] * 4]
    cell(const_hi if linear else [[1, 0, 0, 0], [0, 2 * hwe, 0, 0], [0, -hwe, 0, 0], [0] * 4],
         [e[-1], D[-1]])
    cell(const_hi, [e[-1], D[-1]])
    return AxisCells(jnp.asarray(edges), jnp.asarray(np.stack(Hp)), jnp.asarray(np.stack(G)))


def cell_index(cells: AxisCells, x_lo, x_hi):
    """Cell of each interval [x_lo, x_hi] (by its midpoint; boxes never straddle an edge)."""
    mid = 0.5 * (x_lo + x_hi)
    n_cells = cells.edges.shape[0] - 1
    return jnp.clip(jnp.searchsorted(cells.edges, mid, side="right") - 1, 0, n_cells - 1)


# ---------------------------------------------------------------- cell power coefficients

def linear_map(spec, L, X, E, n):
    """Y = einsum(spec, L, X) with bound E_Y = |L| E + γ_n |L||X|."""
    Y = jnp.einsum(spec, L, X)
    aL = jnp.abs(L)
    return Y, jnp.einsum(spec, aL, E) + gamma(n) * jnp.einsum(spec, aL, jnp.abs(X))


def cell_coefficients_2d(ca: AxisCells, cb: AxisCells, T, E_T):
    """Power coefficients (K, Ca, Cb, 4, 4) of tables T (K, na, nb) (known to ±E_T) on
    every cell pair, with their rounding bound (same shape)."""
    na, nb = T.shape[1:]
    X, E = linear_map("cai,kij->kcaj", ca.G, T, E_T, na)          # (K, Ca, 4, nb)
    X, E = linear_map("cpa,kcaj->kcpj", ca.Hp, X, E, 4)
    X, E = linear_map("dbj,kcpj->kcdpb", cb.G, X, E, nb)                          # (K, Ca, Cb, 4, 4)
    X, E = linear_map("dqb,kcdpb->kcdpq", cb.Hp, X, E, 4)
    return X, E


def cell_coefficients_1d(ca: AxisCells, T, E_T):
    """Power coefficients (K, Ca, 4) of 1-D tables T (K, na) (known to ±E_T), with bound."""
    X, E = linear_map("cai,ki->kca", ca.G, T, E_T, T.shape[1])
    return linear_map("cpa,kca->kcp", ca.Hp, X, E, 4)


# ---------------------------------------------------------------- per-box Bernstein form

DIFF = np.array([[0, 1, 0, 0], [0, 0, 2, 0], [0, 0, 0, 3]], float)   # d/du on cubics


def _bernstein_matrix(deg: int) -> np.ndarray:
    return np.array([[comb(k, i) / comb(deg, i) if i <= k else 0.0 for i in range(deg + 1)]
                     for k in range(deg + 1)])


def local_span(cells: AxisCells, c, x_lo, x_hi):
    """(t0, w, h): the box side as [t0, t0 + w] ⊇ [(x_lo − e_c)/h, (x_hi − e_c)/h] ∩ [0, 1]
    in the cell's coordinate, rounded outward, and the cell width h."""
    e0, h = cells.edges[c], cells.edges[c + 1] - cells.edges[c]
    t0 = jnp.clip(down((x_lo - e0) / h), 0.0, 1.0)
    t1 = jnp.clip(up((x_hi - e0) / h), 0.0, 1.0)
    return t0, jnp.maximum(up(t1 - t0), 0.0), h


def shift_matrix(t0, w, deg: int):
    """S (..., deg+1, deg+1): power coefficients of p(t0 + w u) from those of p(t)."""
    rows = []
    for i in range(deg + 1):
        rows.append(jnp.stack([comb(j, i) * w ** i * t0 ** (j - i) if j >= i else jnp.zeros_like(t0)
                               for j in range(deg + 1)], axis=-1))
    return jnp.stack(rows, axis=-2)


def _side(t0, w, deg):
    """Bernstein-of-shift matrix M S (..., deg+1, deg+1) and the rounding count of its use."""
    return jnp.einsum("ki,...ij->...kj", _bernstein_matrix(deg), shift_matrix(t0, w, deg))


def bernstein_range_2d(C, E, Lα, Lβ) -> Interval:
    """Range enclosure of one bicubic per box: C, E (..., p, q) power coefficients with
    bound, Lα (..., p', p), Lβ (..., q', q) the per-box Bernstein-of-shift matrices."""
    n = 2 * 4 + 8          # inner lengths, the entries of S (≤ 3 products) and of M (1)
    X, Ex = linear_map("...ap,...pq->...aq", Lα, C, E, n)
    Y = jnp.einsum("...aq,...bq->...ab", X, Lβ)
    aL = jnp.abs(Lβ)
    Ey = jnp.einsum("...aq,...bq->...ab", Ex, aL) + gamma(n) * jnp.einsum(
        "...aq,...bq->...ab", jnp.abs(X), aL)
    lo, hi = Y - 1.01 * Ey, Y + 1.01 * Ey
    return Interval(down(jnp.min(lo, axis=(-2, -1))), up(jnp.max(hi, axis=(-2, -1))))


def bernstein_range_1d(C, E, L) -> Interval:
    X, Ex = linear_map("...ap,...p->...a", L, C, E, 4 + 8)
    return Interval(down(jnp.min(X - 1.01 * Ex, -1)), up(jnp.max(X + 1.01 * Ex, -1)))


def derivative_coefficients(C, E, axis: int):
    """Power coefficients of ∂/∂t (axis −2) or ∂/∂s (axis −1) of cubics C, with bound."""
    spec = "ip,...pq->...iq" if axis == -2 else "iq,...pq->...pi"
    return linear_map(spec, jnp.asarray(DIFF), C, E, 4)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BoxSide:
    """One box side on one axis: cell index, Bernstein-of-shift matrices of degree 3 and
    2 (value, derivative) and the cell width h (deg)."""

    cell: jax.Array
    L3: jax.Array
    L2: jax.Array
    h: jax.Array
    inside: jax.Array       # the side lies within its cell (else the enclosure is invalid)


def box_side(cells: AxisCells, x_lo, x_hi) -> BoxSide:
    c = cell_index(cells, x_lo, x_hi)
    t0, w, h = local_span(cells, c, x_lo, x_hi)
    inside = (x_lo >= cells.edges[c]) & (x_hi <= cells.edges[c + 1])
    return BoxSide(c, _side(t0, w, 3), _side(t0, w, 2), h, inside)
