"""The zero-gravity reduced model of the paper, Eqs. (10)–(22), as functions of (α, β).

Hypotheses: v = 1, C_W = 0, h = 0, flap at its equilibrium δ_l = k5 + k2 α (limited),
C_T eliminated through v̇ = 0. Setting α̇ = β̇ = 0 in Eqs. (10), (11) with the Eq. (9)
coefficients gives two equations linear in (p̂, q̂, r̂), hence (Eq. 12)

    q̂ = Q0 + Qp p̂,   r̂ = R0 + Rp p̂,

with, writing D = 2μ cosα cosβ + Czq and E = (2μ/A) cosα cosβ − Cyr,

    R0 = Cy0/E,  Rp = ((2μ/A) sinα cosβ + Cyp)/E,  C = sinα tanβ E/D,          (15–17)
    Q0 = C R0 − (Cz0 + Cy0 sinα tanβ)/D,
    Qp = ((2μ/A) cos²α sinβ − Cyp sinα tanβ)/D + C Rp.                          (13–14)

(The print's Eq. (16) has −C_yp in the denominator: the derivation gives −C_yr = E.)
The C terms cancel the sinα tanβ ones exactly, Q0 = −Cz0/D and Qp = (2μ/A) sinβ/D,
which is how they are evaluated (no cancellation, no tanβ).
Eq. (4) with ṗ = ṙ = 0 is then the quadratic L1 p̂² + L2 p̂ + L3 = 0, K = I_y/A³ − I_z,

    L1 = K Qp Rp + Ixz Qp,
    L2 = K (Q0 Rp + Qp R0) + Ixz Q0 + (Clp + Clr Rp)/A,
    L3 = K Q0 R0 + (Cl0 + Clr R0)/A,                                            (19–21)

whose real roots p₁ = (−L2 + √Δ)/(2L1), p₂ = (−L2 − √Δ)/(2L1), Δ = L2² − 4 L1 L3 > 0,
give the residuals (Eq. 22) σ_q = q̂' (Eq. 5) and σ_r = r̂' (Eq. 6 with ṗ = 0).
The roots are evaluated in the cancellation-free form (q = −(L2 + sgn(L2)√Δ)/2,
roots q/L1 and L3/q), which keeps the labels p₁, p₂ above.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from eqscan.model.aero import (AeroModel, Coefficients, GridTables, coefficients,
                               grid_coefficients, grid_tables)
from eqscan.model.aircraft import NondimParams
from eqscan.model.eom import Controls, lef_equilibrium_deg


class ReducedFields(NamedTuple):
    """Eqs. (12)–(22) at (α, β); p, q, r, sigma_q, sigma_r stack the roots on axis 0."""

    Q0: jax.Array
    Qp: jax.Array
    R0: jax.Array
    Rp: jax.Array
    L1: jax.Array
    L2: jax.Array
    L3: jax.Array
    D: jax.Array          # 2μ cosα cosβ + Czq
    E: jax.Array          # (2μ/A) cosα cosβ − Cyr
    delta: jax.Array      # L2² − 4 L1 L3
    p: jax.Array          # (2, ...) p̂₁, p̂₂ (NaN-free: √max(Δ, 0))
    q: jax.Array
    r: jax.Array
    sigma_q: jax.Array
    sigma_r: jax.Array


def linear_rate_relations(c: Coefficients, alpha, beta, P: NondimParams):
    """(Q0, Qp, R0, Rp, D, E) of Eqs. (13)–(17).

    The C R0 and C Rp terms of Eqs. (13), (14) cancel the sinα tanβ parts exactly:
    Q0 = −Cz0/D and Qp = (2μ/A) sinβ/D, which is what is evaluated (no cancellation).
    """
    return _rate_relations(c, _trig(alpha, beta), P)


def _trig(alpha, beta):
    return jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta), jnp.sin(beta)


def _rate_relations(c: Coefficients, trig, P: NondimParams):
    ca, sa, cb, sb = trig
    two_mu, two_mu_A = 2 * P.mu, 2 * P.mu / P.A
    D = two_mu * ca * cb + c.Czq
    E = two_mu_A * ca * cb - c.Cyr
    inv_D, inv_E = 1.0 / D, 1.0 / E
    R0 = c.Cy0 * inv_E
    Rp = (two_mu_A * sa * cb + c.Cyp) * inv_E
    Q0 = -c.Cz0 * inv_D
    Qp = (two_mu_A * sb) * inv_D
    return Q0, Qp, R0, Rp, D, E


def quadratic_coefficients(c: Coefficients, P: NondimParams, Q0, Qp, R0, Rp):
    """(L1, L2, L3) of Eqs. (19)–(21)."""
    K = P.Iy / P.A**3 - P.Iz
    inv_A = 1.0 / P.A
    L1 = Qp * (K * Rp + P.Ixz)
    L2 = K * (Q0 * Rp + Qp * R0) + P.Ixz * Q0 + (c.Clp + c.Clr * Rp) * inv_A
    L3 = K * Q0 * R0 + (c.Cl0 + c.Clr * R0) * inv_A
    return L1, L2, L3


def quadratic_roots(L1, L2, L3):
    """(p₁, p₂) = (−L2 ± √Δ)/(2 L1) without cancellation; Δ clipped at 0.

    At L1 = 0 (β = 0 exactly: Qp = 0) the quadratic is linear, its one root is L3/big =
    −L3/L2 and the other has gone to infinity: big/L1 would be ±inf (or 0/0) and every
    field built from it non-finite. That root is set to 0 there instead; the point is
    flagged singular (|L1| ≈ 0) by the scan, so the placeholder is never used.
    """
    sqrt_delta = jnp.sqrt(jnp.maximum(L2 * L2 - 4 * L1 * L3, 0.0))
    s = jnp.where(L2 >= 0, 1.0, -1.0)
    big = -0.5 * (L2 + s * sqrt_delta)         # never a difference of close numbers
    big = jnp.where(big == 0, jnp.finfo(big.dtype).tiny, big)
    linear = L1 == 0
    root_a = jnp.where(linear, 0.0, big / jnp.where(linear, 1.0, L1))
    root_b = L3 / big                          # root_a pairs with −s√Δ, root_b with +s√Δ
    p1 = jnp.where(s > 0, root_b, root_a)
    p2 = jnp.where(s > 0, root_a, root_b)
    return p1, p2


def residuals(c: Coefficients, P: NondimParams, p, q, r):
    """σ_q = Eq. (5), σ_r = Eq. (6) with ṗ = 0 (h = 0, v = 1)."""
    A = P.A
    inv_Iy, inv_Iz = 1.0 / P.Iy, 1.0 / P.Iz
    Cm = c.Cm0 + c.Cmq * q
    Cn = c.Cn0 + c.Cnp * p + c.Cnr * r
    sigma_q = ((A * (P.Iz - P.Ix) * inv_Iy) * (p * r) + (A * P.Ixz * inv_Iy) * (r * r - p * p)
               + Cm * inv_Iy)
    sigma_r = (((P.Ix - P.Iy / A**3) * inv_Iz) * (p * q) - (P.Ixz * inv_Iz) * (q * r)
               + Cn * (inv_Iz / A))
    return sigma_q, sigma_r


def reduced_fields(c: Coefficients, alpha, beta, P: NondimParams) -> ReducedFields:
    """All of Eqs. (12)–(22) from the Eq. (9) coefficients (any broadcastable shapes)."""
    return _fields(c, _trig(alpha, beta), P)


def _fields(c: Coefficients, trig, P: NondimParams) -> ReducedFields:
    Q0, Qp, R0, Rp, D, E = _rate_relations(c, trig, P)
    L1, L2, L3 = quadratic_coefficients(c, P, Q0, Qp, R0, Rp)
    p = jnp.stack(quadratic_roots(L1, L2, L3))
    q, r = Q0 + Qp * p, R0 + Rp * p
    sigma_q, sigma_r = residuals(c, P, p, q, r)
    return ReducedFields(Q0, Qp, R0, Rp, L1, L2, L3, D, E, L2 * L2 - 4 * L1 * L3,
                         p, q, r, sigma_q, sigma_r)


def reduced_at_points(aero: AeroModel, P: NondimParams, alpha, beta, u: Controls) -> ReducedFields:
    """Reduced fields at scattered (α, β) (rad), flap at its equilibrium."""
    lef = lef_equilibrium_deg(P, alpha)[1]
    c = coefficients(aero, alpha, beta, u.da_deg, u.de_deg, u.dr_deg, lef, P.x_cg, 1.0 / P.A)
    return reduced_fields(c, alpha, beta, P)


class GridAxes(NamedTuple):
    """Axis stage of the reduced fields on a grid: table brackets and trigonometry of α
    (Na, 1) and β (1, Nb), everything that does not need the (Na, Nb) grid. Compiled apart
    from :func:`grid_reduced` (see :func:`eqscan.scan.grid.make_block_fn`)."""

    tables: GridTables
    trig: tuple          # cos α, sin α (Na, 1); cos β, sin β (1, Nb)


def grid_axes(aero: AeroModel, P: NondimParams, alpha, beta, u: Controls) -> GridAxes:
    """alpha (Na,), beta (Nb,) (rad); flap at its equilibrium."""
    lef = lef_equilibrium_deg(P, alpha)[1]
    gt = grid_tables(aero, jnp.rad2deg(alpha), jnp.rad2deg(beta), u.da_deg, u.de_deg, u.dr_deg,
                     lef, P.x_cg, 1.0 / P.A)
    return GridAxes(gt, _trig(alpha[:, None], beta[None, :]))


def grid_reduced(ax: GridAxes, P: NondimParams) -> ReducedFields:
    """Grid stage: Eqs. (12)–(22) on the grid, fields broadcastable to (…, Na, Nb)."""
    return _fields(grid_coefficients(ax.tables), ax.trig, P)


def sigma(aero: AeroModel, P: NondimParams, u: Controls, root, alpha_beta):
    """(σ_q, σ_r) at alpha_beta = (α, β) (rad) for root index 0 (p₁) or 1 (p₂) (traced)."""
    f = reduced_at_points(aero, P, alpha_beta[0], alpha_beta[1], u)
    return jnp.stack([f.sigma_q, f.sigma_r])[:, root]
