"""Interval enclosures of σ_q, σ_r (Eq. 22) of the zero-gravity reduced model over (α, β) boxes.

The unknowns are x = (α, β) in degrees (the tables' unit; the trigonometry takes
α·π/180 with π/180 enclosed). For each box and root label (0: p₁, 1: p₂) the function
evaluates, in interval forward mode (:mod:`eqscan.certify.dual`):

1. every table of the build-up on the box from its piecewise-polynomial form
   (:mod:`eqscan.certify.cells`), combined first as the grid path combines them
   (:func:`eqscan.model.aero.field_weight_matrices`), C = T1 + d_lef(α)(T2 + T3) plus the
   α-only and β terms, with d_lef from the flap schedule δ_l = k5 + k2 α through the C¹
   limit (monotone: its range is its endpoint values, its slope a unimodal function);
2. D, E, Q0, Qp, R0, Rp, L1, L2, L3 and Δ = L2² − 4L1L3 of Eqs. (13)–(21) as
   :mod:`eqscan.scan.reduced` writes them;
3. the root p_r = (−L2 ± √Δ)/(2L1) = 2L3/(−L2 ∓ √Δ) over the part of the box where
   Δ ≥ 0, from whichever form has a denominator bounded away from 0 (both, intersected,
   where both have). Where neither has (L1 ∋ 0 near β = 0 with −L2 ∓ √Δ ∋ 0), the root may
   be unbounded: then w = 1/p = 2L1/(−L2 ± √Δ) is bounded and σ is evaluated in the
   homogeneous form σ(p,q,r)·w² = σʰ(1, q w, r w; w), whose zeros with w ≠ 0 are those of σ
   (exclusion only);
4. σ_q, σ_r of Eqs. (5), (6) (:func:`eqscan.scan.reduced.residuals`).

Constants that do not depend on (α, β) (the nondimensional groups, the build-up weights at
the given controls, the δe weights of the 3-D tables) are the float64 values the model
itself computes; everything that varies over the box is enclosed with outward rounding.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._compile import jit
from eqscan.certify import cells as cl
from eqscan.certify import dual as du
from eqscan.certify import interval as iv
from eqscan.certify.dual import Dual
from eqscan.certify.interval import Interval
from eqscan.certify.prune import Enclosure
from eqscan.model.aero import (LEF_MAX_DEG, RATE_FIELDS, AeroModel, field_weight_matrices,
                               rate_weight_matrices)
from eqscan.model.aircraft import NondimParams
from eqscan.model.eom import Controls
from eqscan.model.spline import smooth_clip, weights
from eqscan.scan.reduced import reduced_at_points

REASON_DELTA_SIGN = 1      # Δ may change sign on the box: the root is real on part of it only
REASON_SINGULAR = 2        # D or E may vanish on the box (Eqs. 13-17 singular)
REASON_ROOT_UNBOUNDED = 4  # L1 and −L2 ∓ √Δ may both vanish: p unbounded, exclusion only
REASON_COS_ALPHA = 8       # |cos α| < 1e-3 on part of the box: C_T = −(…)/cos α unbounded
REASON_OUT_OF_TABLE = 16   # part of the box lies outside the table axes (holds)
REASON_NEAR_SINGULAR = 32  # |D| < 1 % of 2μ or |E| < 1 % of 2μ/A somewhere on the box
REASON_MEANINGS = {REASON_DELTA_SIGN: "delta_may_change_sign",
                   REASON_SINGULAR: "singular_denominator",
                   REASON_ROOT_UNBOUNDED: "root_may_be_unbounded",
                   REASON_COS_ALPHA: "cos_alpha_near_zero", REASON_OUT_OF_TABLE: "outside_tables",
                   REASON_NEAR_SINGULAR: "near_singular_denominator"}
#: |D|, |E| below this fraction of their scale 2μ, 2μ/A flag a box near_singular_denominator
NEAR_SINGULAR_FRACTION = 1e-2
# numpy scalars: a jax array here would start the XLA backend on import (and its threads
# in the figure workers' fork server, which imports this module)
_DEG = Interval(np.float64(np.nextafter(np.pi / 180, 0)), np.float64(np.nextafter(np.pi / 180, 1)))
_COS_ALPHA_MIN_DEG = float(np.rad2deg(np.arccos(1e-3)))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class F16Problem:
    """The fitted model at fixed controls and parameters, as cell polynomials.

    C2, E2 (10, Ca1, Cb, 4, 4): T1 then T2 of :func:`field_weight_matrices` on ALPHA1 ×
    BETA1 cells; C3, E3 (5, Ca2, Cb, 4, 4): T3 on ALPHA2 × BETA1; R1, ER1 (11, Ca1, 4) and
    R2, ER2 (11, Ca2, 4) the 1-D fields of :data:`RATE_FIELDS`; P the groups at C_W = 0.
    """

    a1: cl.AxisCells
    a2: cl.AxisCells
    b1: cl.AxisCells
    C2: jax.Array
    E2: jax.Array
    C3: jax.Array
    E3: jax.Array
    R1: jax.Array
    ER1: jax.Array
    R2: jax.Array
    ER2: jax.Array
    P: NondimParams
    table_box: jax.Array            # (α_min, α_max, β_min, β_max) of the table axes, deg
    lef_blend_deg: float = dataclasses.field(default=1.0, metadata=dict(static=True))


def _stack_at_de(T3, w):
    """T3 (K, a, b, d) contracted with the δe weights w (d,), with its rounding bound."""
    return T3 @ w, cl.gamma(T3.shape[-1]) * (jnp.abs(T3) @ jnp.abs(w))


def build_problem(aero: AeroModel, P: NondimParams, u: Controls) -> F16Problem:
    """Cell polynomials of every combined table of the build-up at controls u."""
    parts = [_stack_at_de(aero.t3_dh1, weights(aero.dh1, u.de_deg)),
             _stack_at_de(aero.t3_dh2, weights(aero.dh2, u.de_deg)),
             (aero.t2_a1, jnp.zeros_like(aero.t2_a1))]
    S1 = jnp.concatenate([p[0] for p in parts])
    ES1 = jnp.concatenate([p[1] for p in parts])
    W1, W2, W3 = field_weight_matrices(aero, u.da_deg, u.de_deg, P.x_cg, 1.0 / P.A, u.dr_deg)
    T12, E12 = cl.linear_map("fk,kab->fab", jnp.concatenate([W1, W2]), S1, ES1, S1.shape[0])
    S2 = aero.t2_a2
    T3, E3 = cl.linear_map("fk,kab->fab", W3, S2, jnp.zeros_like(S2), S2.shape[0])
    V1, V2 = rate_weight_matrices(aero, P.x_cg, 1.0 / P.A)
    R1, ER1 = cl.linear_map("fk,ka->fa", V1, aero.t1_a1, jnp.zeros_like(aero.t1_a1), V1.shape[1])
    R2, ER2 = cl.linear_map("fk,ka->fa", V2, aero.t1_a2, jnp.zeros_like(aero.t1_a2), V2.shape[1])
    a1, a2, b1 = cl.axis_cells(aero.alpha1), cl.axis_cells(aero.alpha2), cl.axis_cells(aero.beta1)
    C2, EC2 = cl.cell_coefficients_2d(a1, b1, T12, E12)
    C3, EC3 = cl.cell_coefficients_2d(a2, b1, T3, E3)
    Q1, EQ1 = cl.cell_coefficients_1d(a1, R1, ER1)
    Q2, EQ2 = cl.cell_coefficients_1d(a2, R2, ER2)
    k1, kb = np.asarray(aero.alpha1.knots), np.asarray(aero.beta1.knots)
    return F16Problem(a1, a2, b1, C2, EC2, C3, EC3, Q1, EQ1, Q2, EQ2, P,
                      jnp.array([k1[0], k1[-1], kb[0], kb[-1]]), aero.lef_blend_deg)


# ---------------------------------------------------------------- tables on boxes

def _table_2d(C, E, sa: cl.BoxSide, sb: cl.BoxSide) -> Dual:
    """Value and gradient (per deg) enclosures of the stacked bicubics C (K, Ca, Cb, 4, 4)
    on N boxes: Dual of shape (K, N)."""
    c, e = C[:, sa.cell, sb.cell], E[:, sa.cell, sb.cell]            # (K, N, 4, 4)
    val = cl.bernstein_range_2d(c, e, sa.L3, sb.L3)
    da = cl.bernstein_range_2d(*cl.derivative_coefficients(c, e, -2), sa.L2, sb.L3) / sa.h
    db = cl.bernstein_range_2d(*cl.derivative_coefficients(c, e, -1), sa.L3, sb.L2) / sb.h
    return Dual(val, Interval(jnp.stack([da.lo, db.lo], -1), jnp.stack([da.hi, db.hi], -1)))


def _table_1d(C, E, sa: cl.BoxSide) -> Dual:
    c, e = C[:, sa.cell], E[:, sa.cell]                               # (K, N, 4)
    val = cl.bernstein_range_1d(c, e, sa.L3)
    dc, de = cl.linear_map("ip,...p->...i", jnp.asarray(cl.DIFF), c, e, 4)
    da = cl.bernstein_range_1d(dc, de, sa.L2) / sa.h
    z = jnp.zeros_like(da.lo)
    return Dual(val, Interval(jnp.stack([da.lo, z], -1), jnp.stack([da.hi, z], -1)))


def _flap_factor(prob: F16Problem, alpha: Dual) -> Dual:
    """d_lef = 1 − s(k5 + k2 α)/25, s the C¹ limit (monotone, slope s′ ∈ [0, 1] unimodal)."""
    P, b = prob.P, prob.lef_blend_deg
    x = alpha * P.k2 + P.k5
    lo, hi = x.value.lo, x.value.hi
    slack = 1e-12 * (1.0 + jnp.abs(lo) + jnp.abs(hi))
    s = Interval(smooth_clip(lo, 0.0, LEF_MAX_DEG, b) - slack, smooth_clip(hi, 0.0, LEF_MAX_DEG, b) + slack)

    def slope(v):
        if b <= 0:
            return jnp.where((v > 0.0) & (v < LEF_MAX_DEG), 1.0, 0.0)
        rise = jnp.clip(v - LEF_MAX_DEG + b, 0.0, 2 * b) + jnp.clip(b - v, 0.0, 2 * b)
        return jnp.clip(1.0 - rise / (2 * b), 0.0, 1.0)

    s_lo, s_hi = slope(lo), slope(hi)
    plateau = (hi >= b) & (lo <= LEF_MAX_DEG - b)
    ds = Interval(jnp.maximum(jnp.minimum(s_lo, s_hi) - 1e-12, 0.0),
                  jnp.where(plateau, 1.0, jnp.minimum(jnp.maximum(s_lo, s_hi) + 1e-12, 1.0)))
    s_dual = Dual(s, x.grad * Interval(ds.lo[..., None], ds.hi[..., None]))
    return 1.0 - s_dual * (1.0 / LEF_MAX_DEG)


def coefficients_on_boxes(prob: F16Problem, alpha: Dual, beta: Dual, lo, hi):
    """Cy0, Cz0, Cl0, Cm0, Cn0 and the :data:`RATE_FIELDS` as Duals (N,) on the boxes."""
    sa1 = cl.box_side(prob.a1, lo[:, 0], hi[:, 0])
    sa2 = cl.box_side(prob.a2, lo[:, 0], hi[:, 0])
    sb = cl.box_side(prob.b1, lo[:, 1], hi[:, 1])
    inside = sa1.inside & sa2.inside & sb.inside
    d_lef = _flap_factor(prob, alpha)
    t12 = _table_2d(prob.C2, prob.E2, sa1, sb)
    t3 = _table_2d(prob.C3, prob.E3, sa2, sb)
    r1, r2 = _table_1d(prob.R1, prob.ER1, sa1), _table_1d(prob.R2, prob.ER2, sa2)
    row = lambda d, k: Dual(d.value[k], d.grad[k])
    base = {f: row(t12, i) + d_lef * (row(t12, 5 + i) + row(t3, i))
            for i, f in enumerate(("Cy0", "Cz0", "Cl0", "Cm0", "Cn0"))}
    rates = {f: row(r1, i) + d_lef * row(r2, i) for i, f in enumerate(RATE_FIELDS)}
    base["Cl0"] = base["Cl0"] + rates["dclb"] * beta
    base["Cn0"] = base["Cn0"] + rates["dcnb"] * beta
    base["Cm0"] = base["Cm0"] + rates["dcm"]
    return {**base, **rates}, inside


# ---------------------------------------------------------------- reduced model

def _sigma_h(c, P: NondimParams, p, q, r, s):
    """σ_q, σ_r of :func:`eqscan.scan.reduced.residuals`, homogeneous of degree 2 in
    (p, q, r, s): s = 1 gives σ, (1, q/p, r/p, 1/p) gives σ/p²."""
    A = P.A
    inv_Iy, inv_Iz = 1.0 / P.Iy, 1.0 / P.Iz
    ss = du.square(s) if isinstance(s, Dual) else s * s
    Cm = c["Cm0"] * ss + c["Cmq"] * q * s
    Cn = c["Cn0"] * ss + (c["Cnp"] * p + c["Cnr"] * r) * s
    sq = ((A * (P.Iz - P.Ix) * inv_Iy) * (p * r) + (A * P.Ixz * inv_Iy) * (_sq(r) - _sq(p))
          + Cm * inv_Iy)
    sr = (((P.Ix - P.Iy / A**3) * inv_Iz) * (p * q) - (P.Ixz * inv_Iz) * (q * r)
          + Cn * (inv_Iz / A))
    return sq, sr


def _sq(x):
    return du.square(x) if isinstance(x, Dual) else x * x


def _reduced(c, ab_rad, P: NondimParams, root):
    """Eqs. (13)–(22) on Duals; returns (σ_q, σ_r, Δ, D, E, flags of the root form)."""
    alpha_rad, beta_rad = ab_rad
    ca, sa, cb, sb = du.cos(alpha_rad), du.sin(alpha_rad), du.cos(beta_rad), du.sin(beta_rad)
    two_mu, two_mu_A = 2 * P.mu, 2 * P.mu / P.A
    cacb = ca * cb
    D = cacb * two_mu + c["Czq"]
    E = cacb * two_mu_A - c["Cyr"]
    Q0, Qp = -c["Cz0"] / D, (sb * two_mu_A) / D
    R0, Rp = c["Cy0"] / E, (sa * cb * two_mu_A + c["Cyp"]) / E
    K, inv_A = P.Iy / P.A**3 - P.Iz, 1.0 / P.A
    L1 = Qp * (Rp * K + P.Ixz)
    L2 = (Q0 * Rp + Qp * R0) * K + Q0 * P.Ixz + (c["Clp"] + c["Clr"] * Rp) * inv_A
    L3 = Q0 * R0 * K + (c["Cl0"] + c["Clr"] * R0) * inv_A
    delta = du.square(L2) - L1 * L3 * 4.0
    sgn = jnp.where(root == 0, 1.0, -1.0)
    rt = du.sqrt(delta) * sgn
    n_plus, n_minus = rt - L2, -L2 - rt
    ok_a = ~L1.value.contains_zero()
    ok_b = ~n_minus.value.contains_zero()
    p_a, p_b = n_plus / (L1 * 2.0), (L3 * 2.0) / n_minus
    p = du.where(ok_a & ok_b, du.intersect(p_a, p_b), du.where(ok_a, p_a, p_b))
    sq, sr = _sigma_h(c, P, p, Q0 + Qp * p, R0 + Rp * p, 1.0)
    w = (L1 * 2.0) / n_plus                   # 1/p, bounded where −L2 ± √Δ ∌ 0
    sq_h, sr_h = _sigma_h(c, P, 1.0, Q0 * w + Qp, R0 * w + Rp, w)
    bounded = ok_a | ok_b
    sq, sr = du.where(bounded, sq, sq_h), du.where(bounded, sr, sr_h)
    return sq, sr, delta, D, E, bounded, ~n_plus.value.contains_zero()


def sigma_enclosure(prob: F16Problem, lo, hi, label) -> Enclosure:
    """(σ_q, σ_r) over boxes lo, hi (N, 2) = (α, β) deg, root label (N,) 0 → p₁, 1 → p₂.

    The table stage is one compiled program; the reduced model runs on the host as a
    sequence of small compiled kernels, one per Dual operation (:mod:`eqscan.certify.dual`),
    each vectorised over the boxes: as one program with a barrier per interval operation
    it did not compile in 10 minutes, without barriers its run time explodes
    (docs/certify.md, *Speed*).
    """
    c, inside = _tables_stage(prob, lo, hi)
    return _reduced_stage(c, inside, prob.P, prob.table_box, lo, hi, label)


def _variables(lo, hi):
    return Dual.variable(lo[:, 0], hi[:, 0], 0, 2), Dual.variable(lo[:, 1], hi[:, 1], 1, 2)


@jit
def _tables_stage(prob: F16Problem, lo, hi):
    return coefficients_on_boxes(prob, *_variables(lo, hi), lo, hi)


def _reduced_stage(c, inside, P: NondimParams, table_box, lo, hi, label) -> Enclosure:
    """Eqs. (13)–(22) and the decision inputs on the host, from compiled Dual kernels."""
    alpha, beta = _variables(lo, hi)
    sq, sr, delta, D, E, bounded, w_ok = _reduced(c, (alpha * _DEG, beta * _DEG), P, label)
    F = Interval(jnp.stack([sq.value.lo, sr.value.lo], -1), jnp.stack([sq.value.hi, sr.value.hi], -1))
    J = Interval(jnp.stack([sq.grad.lo, sr.grad.lo], -2), jnp.stack([sq.grad.hi, sr.grad.hi], -2))
    singular = D.value.contains_zero() | E.value.contains_zero()
    near = ((_magnitude_lo(D.value) < NEAR_SINGULAR_FRACTION * 2 * P.mu)
            | (_magnitude_lo(E.value) < NEAR_SINGULAR_FRACTION * 2 * P.mu / P.A))
    empty = (delta.value.hi < 0) & inside
    finite = jnp.all(jnp.isfinite(J.lo) & jnp.isfinite(J.hi), axis=(-2, -1))
    smooth = inside & (delta.value.lo > 0) & ~singular & bounded & finite & jnp.all(
        jnp.isfinite(F.lo) & jnp.isfinite(F.hi), axis=-1)
    tb = table_box
    reason = (jnp.where(delta.value.contains_zero(), REASON_DELTA_SIGN, 0)
              | jnp.where(singular, REASON_SINGULAR, 0)
              | jnp.where(near, REASON_NEAR_SINGULAR, 0)
              | jnp.where(~bounded, REASON_ROOT_UNBOUNDED, 0)
              | jnp.where(hi[:, 0] > _COS_ALPHA_MIN_DEG, REASON_COS_ALPHA, 0)
              | jnp.where((lo[:, 0] < tb[0]) | (hi[:, 0] > tb[1]) | (lo[:, 1] < tb[2])
                          | (hi[:, 1] > tb[3]), REASON_OUT_OF_TABLE, 0))
    # exclusion in the homogeneous form needs w bounded; a straddled cell proves nothing
    F = iv.where(((bounded | w_ok) & inside)[:, None], F,
                 Interval(jnp.full_like(F.lo, -jnp.inf), jnp.full_like(F.hi, jnp.inf)))
    return Enclosure(F, J, empty, smooth, reason.astype(jnp.int32))


def _magnitude_lo(x: Interval):
    """min |x| over x (0 where x ∋ 0)."""
    return jnp.where(x.contains_zero(), 0.0, jnp.minimum(jnp.abs(x.lo), jnp.abs(x.hi)))


def sigma_points(aero: AeroModel, P: NondimParams, u: Controls, alpha_deg, beta_deg, root):
    """Point values (σ_q, σ_r, Δ, p̂) of the scan's model, for checks of the enclosures."""
    f = reduced_at_points(aero, P, jnp.deg2rad(alpha_deg), jnp.deg2rad(beta_deg), u)
    idx = jnp.asarray(root)[None]
    pick = lambda x: jnp.take_along_axis(x, idx, 0)[0]
    return pick(f.sigma_q), pick(f.sigma_r), f.delta, pick(f.p)
