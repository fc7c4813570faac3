"""Smooth F-16 aerodynamics of NASA TP-1538 in the form of Eq. (9) of the paper.

The coefficient build-up of the shared README (ΔCZq_lef in the q-term of Cz) is written
out in :func:`_build_up` over table values at scattered points (:func:`coefficients`). On
a tensor-product α–β grid (:func:`coefficients_on_grid`) the same build-up, collected by
table (:func:`_field_weights`), combines the tables before the one product over the grid
(see "table evaluation: tensor-product grid"); tests/test_aero.py checks that both agree.
Both return :class:`Coefficients`: the base coefficients C₀ and the rate derivatives, so
that the total body-axis coefficients at nondimensional rates p̂ = pb/2V_e,
q̂ = qc̄/2V_e, r̂ = rb/2V_e and speed ratio v = V/V_e are (Eq. 9)

    Cx = Cx0 + Cxq q̂/v,   Cz = Cz0 + Czq q̂/v,   Cm = Cm0 + Cmq q̂/v,
    Cy = Cy0 + (Cyp p̂ + Cyr r̂)/v,  Cl = Cl0 + (Clp p̂ + Clr r̂)/v,  Cn = Cn0 + (Cnp p̂ + Cnr r̂)/v.

The c.g. transfer uses the *total* Cz and Cy (as the public simulators do), so it adds
Czq(0.35 − x_cg) to Cmq and −Cy{p,r}(0.35 − x_cg)c̄/b to Cn{p,r}. Angles enter in radians
(α, β) and degrees (controls δa, δe, δr and the flap δ_lef); the tables are in degrees.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero
import numpy as np

from eqscan.model.spline import (AxisBasis, local_weights, local_weights_and_slopes,
                                 smooth_clip, weights)
from eqscan.model.tables import TableSet

#: Reference moment centre of the tables, fraction of c̄.
X_CG_REF = 0.35
LEF_MAX_DEG = 25.0
AILERON_REF_DEG = 21.5
RUDDER_REF_DEG = 30.0

# Table groups by axes; each group is stacked and evaluated by one matrix product.
_G3_DH1 = ("cx", "cz", "cm")                       # (ALPHA1, BETA1, DH1)
_G3_DH2 = ("cn", "cl")                             # (ALPHA1, BETA1, DH2)
_G2_A1 = ("cx_de0", "cz_de0", "cm_de0", "cn_de0", "cl_de0", "cy",
          "dcy_r30", "dcn_r30", "dcl_r30", "dcy_a20", "dcn_a20", "dcl_a20")
_G2_A2 = ("cx_lef", "cz_lef", "cm_lef", "cy_lef", "cn_lef", "cl_lef",
          "cy_a20_lef", "cn_a20_lef", "cl_a20_lef")
_G1_A1 = ("cxq", "czq", "cmq", "cyp", "cyr", "cnp", "cnr", "clp", "clr", "dcnb", "dclb", "dcm")
_G1_A2 = ("dcxq_lef", "dczq_lef", "dcmq_lef", "dcyp_lef", "dcyr_lef",
          "dcnp_lef", "dcnr_lef", "dclp_lef", "dclr_lef")

#: Bits of :func:`range_flags`.
FLAG_ALPHA = 1      # α outside the ALPHA1 axis (−20…90°): tables held C¹ (c1) or clamped
FLAG_BETA = 2       # β outside ±30°
FLAG_LEF_ALPHA = 4  # α > 45° with the flap off its 25° stop: LEF tables held beyond ALPHA2
FLAG_CONTROL = 8    # |δe| > 25°, |δa| > 21.5° or |δr| > 30°: beyond the measured deflections


class Coefficients(NamedTuple):
    """Eq. (9): base coefficients C₀ and rate derivatives (per nondimensional rate)."""

    Cx0: jax.Array
    Cy0: jax.Array
    Cz0: jax.Array
    Cl0: jax.Array
    Cm0: jax.Array
    Cn0: jax.Array
    Cxq: jax.Array
    Czq: jax.Array
    Cmq: jax.Array
    Cyp: jax.Array
    Cyr: jax.Array
    Clp: jax.Array
    Clr: jax.Array
    Cnp: jax.Array
    Cnr: jax.Array

    def totals(self, p_hat, q_hat, r_hat, v=1.0):
        """(Cx, Cy, Cz, Cl, Cm, Cn) at nondimensional rates and speed ratio v (Eq. 9)."""
        return (self.Cx0 + self.Cxq * q_hat / v,
                self.Cy0 + (self.Cyp * p_hat + self.Cyr * r_hat) / v,
                self.Cz0 + self.Czq * q_hat / v,
                self.Cl0 + (self.Clp * p_hat + self.Clr * r_hat) / v,
                self.Cm0 + self.Cmq * q_hat / v,
                self.Cn0 + (self.Cnp * p_hat + self.Cnr * r_hat) / v)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AeroModel:
    """Fitted TP-1538 tables, built once by :func:`build_aero` and passed to jitted code.

    Each ``t_*`` array stacks the tables of one axis group along a leading table index.
    ``lef_blend_deg`` is the half-width of the C¹ limit of δ_lef at 0 and 25° (0 = hard
    clip, used by the linear mode).
    """

    alpha1: AxisBasis
    alpha2: AxisBasis
    beta1: AxisBasis
    dh1: AxisBasis
    dh2: AxisBasis
    t3_dh1: jax.Array   # (3, 20, 19, 5)
    t3_dh2: jax.Array   # (2, 20, 19, 3)
    t2_a1: jax.Array    # (12, 20, 19)
    t2_a2: jax.Array    # (9, 14, 19)
    t1_a1: jax.Array    # (12, 20)
    t1_a2: jax.Array    # (9, 14)
    t_eta: jax.Array    # (5,)
    lef_blend_deg: float = dataclasses.field(default=1.0, metadata=dict(static=True))
    table_hash: str = dataclasses.field(default="", metadata=dict(static=True))  # TableSet.sha256

    @property
    def method(self) -> str:
        return self.alpha1.method


def derived_tables(tables: TableSet) -> dict[str, np.ndarray]:
    """The tables plus the build-up's increments formed on the nodes (NumPy).

    ``<c>_de0``: the δe = 0 slices; ``d<c>_r30``, ``d<c>_a20``: rudder and aileron
    increments over the δe = 0 base; ``<c>_a20_lef`` = C(a20, LEF 0) − C(LEF 0), the ALPHA2
    part of ΔC_a20,lef (its ALPHA1 part −ΔC_a20 is added in the build-up). Forming them on
    the nodes is exact because the fits are linear in the data.
    """
    t, ax = tables.tables, tables.axes
    i_de0_dh1 = int(np.flatnonzero(ax["DH1"] == 0.0)[0])
    i_de0_dh2 = int(np.flatnonzero(ax["DH2"] == 0.0)[0])
    derived = dict(t)
    for c in ("cx", "cz", "cm"):
        derived[f"{c}_de0"] = t[c][:, :, i_de0_dh1]
    for c in ("cn", "cl"):
        derived[f"{c}_de0"] = t[c][:, :, i_de0_dh2]
    base0 = {"cy": t["cy"], "cn": derived["cn_de0"], "cl": derived["cl_de0"]}
    for c in ("cy", "cn", "cl"):
        derived[f"d{c}_r30"] = t[f"{c}_r30"] - base0[c]
        derived[f"d{c}_a20"] = t[f"{c}_a20"] - base0[c]
        derived[f"{c}_a20_lef"] = t[f"{c}_a20_lef"] - t[f"{c}_lef"]
    return derived


def build_aero(tables: TableSet, method: str = "c1", lef_blend_deg: float = 1.0) -> AeroModel:
    """Fit every table of ``tables`` (and the increments of :func:`derived_tables`) with
    ``method`` ("c1" default, or "linear")."""
    ax = tables.axes
    derived = derived_tables(tables)
    stack = lambda keys: jnp.asarray(np.stack([derived[k] for k in keys]))
    basis = lambda name: AxisBasis.build(ax[name], method)
    return AeroModel(
        alpha1=basis("ALPHA1"), alpha2=basis("ALPHA2"), beta1=basis("BETA1"),
        dh1=basis("DH1"), dh2=basis("DH2"),
        t3_dh1=stack(_G3_DH1), t3_dh2=stack(_G3_DH2), t2_a1=stack(_G2_A1),
        t2_a2=stack(_G2_A2), t1_a1=stack(_G1_A1), t1_a2=stack(_G1_A2),
        t_eta=jnp.asarray(derived["eta_el"]),
        lef_blend_deg=float(lef_blend_deg) if method == "c1" else 0.0,
        table_hash=tables.sha256)


def lef_deflection_deg(aero: AeroModel, lef_cmd_deg: jax.Array) -> jax.Array:
    """Flap deflection seen by the tables: the command limited to 0…25° (C¹ limit)."""
    return smooth_clip(lef_cmd_deg, 0.0, LEF_MAX_DEG, aero.lef_blend_deg)


# --- table evaluation: scattered points ---------------------------------------------------

def _window(T, starts, sizes, weights_):
    """Σ over the local window of T (K, n_1, …) at starts with per-axis weights, each (m,)
    or (m, 2) (then the sum carries a trailing (2,) per such axis, in axis order). The (m,)
    axes are contracted first, which keeps the intermediate sums small."""
    blk = jax.lax.dynamic_slice(T, (jnp.int32(0), *starts), (T.shape[0], *sizes))
    order = sorted(range(len(weights_)), key=lambda i: weights_[i].ndim)
    left = list(range(len(weights_)))
    for i in order:
        blk = jnp.tensordot(blk, weights_[i], axes=([1 + left.index(i)], [0]))
        left.remove(i)
    return blk


#: The stacked table groups: (tables of the AeroModel, their names, their axes).
_GROUPS = ((lambda m: m.t3_dh1, _G3_DH1, ("alpha1", "beta1", "dh1")),
           (lambda m: m.t3_dh2, _G3_DH2, ("alpha1", "beta1", "dh2")),
           (lambda m: m.t2_a1, _G2_A1, ("alpha1", "beta1")),
           (lambda m: m.t2_a2, _G2_A2, ("alpha2", "beta1")),
           (lambda m: m.t1_a1, _G1_A1, ("alpha1",)),
           (lambda m: m.t1_a2, _G1_A2, ("alpha2",)),
           (lambda m: m.t_eta[None], ("eta_el",), ("dh1",)))
#: Which of the lookup's inputs (α, β, δe, in degrees) each axis takes.
_AXIS_INPUT = {"alpha1": 0, "alpha2": 0, "beta1": 1, "dh1": 2, "dh2": 2}


def _group_windows(aero: AeroModel, coords, slopes=(False, False, False)):
    """Per group (names, axes with a slope, window sums): each table's window contracted
    with the local weights of its axes: w (m,) of :func:`local_weights`, or [w, dw/dx]
    (m, 2) of :func:`local_weights_and_slopes` on the axes of the inputs flagged in
    ``slopes``; the sums are (K,) or (K, 2, …, 2), one index per axis with a slope (0: w,
    1: dw/dx)."""
    weights_of = lambda a, i: (local_weights_and_slopes if slopes[i] else local_weights)(
        getattr(aero, a), coords[i])
    lw = {a: weights_of(a, i) for a, i in _AXIS_INPUT.items()}
    out = []
    for table, names, axes in _GROUPS:
        ws = [lw[a][1] for a in axes]
        out.append((names, [a for a in axes if slopes[_AXIS_INPUT[a]]],
                    _window(table(aero), [lw[a][0] for a in axes], [w.shape[0] for w in ws], ws)))
    return out


@jax.custom_jvp
def _table_values_point(aero: AeroModel, alpha_deg, beta_deg, de_deg):
    """Every table at one point (scalars), through the local windows of the fits.

    Differentiated by :func:`_table_values_jvp`: the value and the slopes in α, β, δe of
    every table from one contraction of its window, then combined with the tangents (2–3
    live inputs instead of one pass per tangent; the same derivative as autodiff of this
    function, tests/test_aero.py).
    """
    vals = {}
    for names, _, sums in _group_windows(aero, (alpha_deg, beta_deg, de_deg)):
        vals.update(zip(names, sums))
    return vals


def _table_values_jvp(primals, tangents):
    """d v = Σ_i ∂v/∂x_i dx_i over the inputs x = (α, β, δe) with a tangent; ∂v/∂x_i is the
    window sum with dw/dx in place of w on x_i's axis (index 1 there, 0 elsewhere). Tangents of
    the tables themselves (eqscan has none) go through plain autodiff."""
    aero, *coords = primals
    aero_dot, *coords_dot = tangents
    live = lambda t: not isinstance(t, SymbolicZero)
    vals, dvals = {}, {}
    for names, axes, sums in _group_windows(aero, coords, [live(t) for t in coords_dot]):
        value = (slice(None),) + (0,) * len(axes)
        partial = lambda i: sums[value[:i + 1] + (1,) + value[i + 2:]]
        vals.update(zip(names, sums[value]))
        dvals.update(zip(names, functools.reduce(
            jnp.add, [partial(i) * coords_dot[_AXIS_INPUT[a]] for i, a in enumerate(axes)],
            jnp.zeros_like(sums[value]))))
    if any(map(live, jax.tree.leaves(aero_dot))):
        zeros = lambda t: jnp.zeros(t.shape, t.dtype) if isinstance(t, SymbolicZero) else t
        _, by_tables = jax.jvp(lambda m: _table_values_point.fun(m, *coords), (aero,),
                               (jax.tree.map(zeros, aero_dot),))
        dvals = jax.tree.map(jnp.add, dvals, by_tables)
    return vals, dvals


_table_values_point.defjvp(_table_values_jvp, symbolic_zeros=True)


def _table_values_points(aero: AeroModel, alpha_deg, beta_deg, de_deg):
    """Every table at scattered points (broadcast shapes): 4 × 4 (× 4) nodes per table and
    point instead of the whole table, which makes solvers ~3× faster than dense weights."""
    shape = jnp.broadcast_shapes(jnp.shape(alpha_deg), jnp.shape(beta_deg), jnp.shape(de_deg))
    flat = [jnp.broadcast_to(jnp.asarray(x, dtype=jnp.float64), shape).reshape(-1)
            for x in (alpha_deg, beta_deg, de_deg)]
    vals = jax.vmap(lambda a, b, d: _table_values_point(aero, a, b, d))(*flat)
    return {k: v.reshape(shape) for k, v in vals.items()}


# --- table evaluation: tensor-product grid ------------------------------------------------
#
# The build-up is linear in the tables, and its multipliers are scalars (controls, η_el,
# c.g. arms) or depend on α alone (the flap factor d_lef). A body-axis field is therefore
#     C(α_i, β_j) = Σ_b [Σ_g m_g(α_i) Σ_a W_g(α_i, a) T_g(a, b)] W_β(j, b),
# with T_g a scalar-weighted sum of the tables of group g (ALPHA1 × 1, ALPHA1 × d_lef,
# ALPHA2 × d_lef). The α-side bracket H (Na, 19) is cheap; the one product over the grid is
# H W_βᵀ with an inner dimension of 19, whatever the number of tables: 38 flop per field
# and point instead of 2·20 per table and point for W_α T W_βᵀ table by table.

_S1 = _G3_DH1 + _G3_DH2 + _G2_A1     # ALPHA1 × BETA1 tables, 3-D ones sliced at δe
_S2 = _G2_A2                          # ALPHA2 × BETA1 tables (LEF increments)
_GRID_FIELDS = ("cy", "cz", "cl", "cm", "cn")   # what the reduced model needs (no Cx)


def _field_weights(d_a, d_r, eta, arm, yaw_arm):
    """Per body-axis field, the weights of the tables in the three groups of the build-up.

    Returns {field: (ALPHA1 × 1, ALPHA1 × d_lef, ALPHA2 × d_lef)}, each a {table: weight}
    dict: the coefficients of :func:`_build_up` collected by table (β terms excluded).
    """
    def lateral(c):
        return ({c: 1.0, f"d{c}_a20": d_a, f"d{c}_r30": d_r},
                {f"{c}_de0": -1.0, f"d{c}_a20": -d_a},
                {f"{c}_lef": 1.0, f"{c}_a20_lef": d_a})

    def plus(row, scale, other):
        return tuple({**r, **{k: r.get(k, 0.0) + scale * w for k, w in o.items()}}
                     for r, o in zip(row, other))

    w = {"cx": ({"cx": 1.0}, {"cx_de0": -1.0}, {"cx_lef": 1.0}),
         "cz": ({"cz": 1.0}, {"cz_de0": -1.0}, {"cz_lef": 1.0}),
         "cy": ({"cy": 1.0, "dcy_a20": d_a, "dcy_r30": d_r}, {"cy": -1.0, "dcy_a20": -d_a},
                {"cy_lef": 1.0, "cy_a20_lef": d_a}),
         "cl": lateral("cl")}
    w["cn"] = plus(lateral("cn"), -yaw_arm, w["cy"])                 # Cn0 − Cy0 (0.35 − x_cg) c̄/b
    w["cm"] = plus(({"cm": eta}, {"cm_de0": -1.0}, {"cm_lef": 1.0}), arm, w["cz"])  # + Cz0 arm
    return w


def _weight_matrix(rows, names, dtype):
    """Stack {table: weight} rows into an (F, len(names)) matrix (weights may be traced)."""
    return jnp.stack([jnp.stack([jnp.asarray(r.get(n, 0.0), dtype) for n in names])
                      for r in rows])


class GridTables(NamedTuple):
    """The α- and β-axis part of :func:`coefficients_on_grid` (O(Na + Nb) work).

    H stacks the α-side brackets (before the β product) of Cy0, Cz0, Cl0, Cm0, Cn0 and
    H_cx that of Cx0, each (F, Na, nb); Wb (Nb, nb) are the β weights, beta_deg (1, Nb);
    beta_terms (2, Na, 1) the α-only factors of β in Cl0, Cn0; dcm (Na, 1) the α-only
    term of Cm0; rates the rate derivatives of :class:`Coefficients` (Na, 1).
    """

    H: jax.Array
    H_cx: jax.Array
    Wb: jax.Array
    beta_deg: jax.Array
    beta_terms: jax.Array
    dcm: jax.Array
    rates: dict


def _alpha_brackets(aero: AeroModel, fields, Wa1, Wa2, S1, d_lef, field_w):
    """H (F, Na, nb) = Σ_g m_g(α) W_g T_g of the fields, T_g weighted sums of the tables.

    The three groups are stacked along the contracted axis: one (Na, 54) × (54, F·nb)
    product.
    """
    dt = S1.dtype
    T = [jnp.einsum("fk,kab->afb", _weight_matrix([field_w[f][g] for f in fields], names, dt), S)
         for g, (names, S) in enumerate(((_S1, S1), (_S1, S1), (_S2, aero.t2_a2)))]
    W = jnp.concatenate([Wa1, d_lef * Wa1, d_lef * Wa2], axis=1)
    T = jnp.concatenate(T, axis=0)
    H = W @ T.reshape(T.shape[0], -1)
    return jnp.moveaxis(H.reshape(W.shape[0], len(fields), T.shape[-1]), 1, 0)


def grid_tables(aero: AeroModel, alpha_deg, beta_deg, da_deg, de_deg, dr_deg, lef_cmd_deg,
                x_cg, cbar_over_b) -> GridTables:
    """Axis stage of the grid path: alpha_deg (Na,), beta_deg (Nb,), scalar controls,
    lef_cmd_deg scalar or (Na,)."""
    Wa1, Wa2 = weights(aero.alpha1, alpha_deg), weights(aero.alpha2, alpha_deg)
    wd1, wd2 = weights(aero.dh1, de_deg), weights(aero.dh2, de_deg)
    S1 = jnp.concatenate([aero.t3_dh1 @ wd1, aero.t3_dh2 @ wd2, aero.t2_a1])
    lef = jnp.broadcast_to(lef_cmd_deg, alpha_deg.shape)[:, None]
    d_lef, d_a, d_r = _controls(aero, lef, da_deg, dr_deg)
    arm = X_CG_REF - x_cg
    yaw_arm = arm * cbar_over_b
    field_w = _field_weights(d_a, d_r, wd1 @ aero.t_eta, arm, yaw_arm)
    v = dict(zip(_G1_A1, (Wa1 @ aero.t1_a1.T).T[:, :, None]))
    v.update(zip(_G1_A2, (Wa2 @ aero.t1_a2.T).T[:, :, None]))
    rate = {k: v[k] + v[f"d{k}_lef"] * d_lef for k in ("cxq", "czq", "cmq", "cyp", "cyr",
                                                       "clp", "clr", "cnp", "cnr")}
    rates = dict(Cxq=rate["cxq"], Czq=rate["czq"], Cmq=rate["cmq"] + rate["czq"] * arm,
                 Cyp=rate["cyp"], Cyr=rate["cyr"], Clp=rate["clp"], Clr=rate["clr"],
                 Cnp=rate["cnp"] - rate["cyp"] * yaw_arm, Cnr=rate["cnr"] - rate["cyr"] * yaw_arm)
    H = _alpha_brackets(aero, _GRID_FIELDS + ("cx",), Wa1, Wa2, S1, d_lef, field_w)
    return GridTables(
        H=H[:-1], H_cx=H[-1:],
        Wb=weights(aero.beta1, beta_deg), beta_deg=beta_deg[None, :],
        beta_terms=jnp.stack([v["dclb"], v["dcnb"]]), dcm=v["dcm"], rates=rates)


def field_weight_matrices(aero: AeroModel, da_deg, de_deg, x_cg, cbar_over_b, dr_deg=0.0):
    """The build-up collected by table, as matrices, for enclosures on boxes (eqscan.certify).

    Returns (W1, W2, W3), each (5, K_g), for the fields Cy0, Cz0, Cl0, Cm0, Cn0 without their
    α-only and β terms: C = W1·S1 + d_lef (W2·S1 + W3·S2), with S1 the ALPHA1 × BETA1 stack
    concat(t3_dh1 @ wd1(δe), t3_dh2 @ wd2(δe), t2_a1) and S2 = t2_a2 (ALPHA2 × BETA1): the
    rows of :func:`_field_weights`, as :func:`_alpha_brackets` applies them.
    """
    wd1 = weights(aero.dh1, de_deg)
    _, d_a, d_r = _controls(aero, LEF_MAX_DEG, da_deg, dr_deg)
    arm = X_CG_REF - x_cg
    field_w = _field_weights(d_a, d_r, wd1 @ aero.t_eta, arm, arm * cbar_over_b)
    dt = aero.t2_a1.dtype
    return tuple(_weight_matrix([field_w[f][g] for f in _GRID_FIELDS], names, dt)
                 for g, names in enumerate((_S1, _S1, _S2)))


#: Rate derivatives and α-only terms of Eq. (9) as (ALPHA1 × 1, ALPHA2 × d_lef) rows of
#: the 1-D tables, with the c.g. transfer of :func:`_build_up` (arm, yaw_arm symbolic).
RATE_FIELDS = ("Czq", "Cmq", "Cyp", "Cyr", "Clp", "Clr", "Cnp", "Cnr", "dclb", "dcnb", "dcm")


def rate_weight_matrices(aero: AeroModel, x_cg, cbar_over_b):
    """(W1 (11, 12), W2 (11, 9)): the fields of :data:`RATE_FIELDS` as
    W1 t1_a1 + d_lef W2 t1_a2 (ALPHA1 and ALPHA2 1-D tables)."""
    arm = X_CG_REF - x_cg
    yaw = arm * cbar_over_b
    rows = {"Czq": ({"czq": 1.0}, {"dczq_lef": 1.0}),
            "Cmq": ({"cmq": 1.0, "czq": arm}, {"dcmq_lef": 1.0, "dczq_lef": arm}),
            "Cyp": ({"cyp": 1.0}, {"dcyp_lef": 1.0}), "Cyr": ({"cyr": 1.0}, {"dcyr_lef": 1.0}),
            "Clp": ({"clp": 1.0}, {"dclp_lef": 1.0}), "Clr": ({"clr": 1.0}, {"dclr_lef": 1.0}),
            "Cnp": ({"cnp": 1.0, "cyp": -yaw}, {"dcnp_lef": 1.0, "dcyp_lef": -yaw}),
            "Cnr": ({"cnr": 1.0, "cyr": -yaw}, {"dcnr_lef": 1.0, "dcyr_lef": -yaw}),
            "dclb": ({"dclb": 1.0}, {}), "dcnb": ({"dcnb": 1.0}, {}), "dcm": ({"dcm": 1.0}, {})}
    dt = aero.t1_a1.dtype
    return (_weight_matrix([rows[f][0] for f in RATE_FIELDS], _G1_A1, dt),
            _weight_matrix([rows[f][1] for f in RATE_FIELDS], _G1_A2, dt))


def _beta_product(H, Wb):
    F, Na, nb = H.shape
    return (H.reshape(F * Na, nb) @ Wb.T).reshape(F, Na, Wb.shape[0])


def grid_coefficients(gt: GridTables) -> Coefficients:
    """Grid stage: the one product over the grid, H W_βᵀ, and the β and α-only terms."""
    cy, cz, cl, cm, cn = _beta_product(gt.H, gt.Wb)
    (cx,) = _beta_product(gt.H_cx, gt.Wb)             # dead code, and dropped, if unused
    return Coefficients(
        Cx0=cx, Cy0=cy, Cz0=cz, Cl0=cl + gt.beta_terms[0] * gt.beta_deg, Cm0=cm + gt.dcm,
        Cn0=cn + gt.beta_terms[1] * gt.beta_deg, **gt.rates)


# --- the build-up (README of the tables), written once ------------------------------------

def _build_up(v, beta_deg, d_lef, d_a, d_r, x_cg, cbar_over_b) -> Coefficients:
    arm = X_CG_REF - x_cg
    Cz0 = v["cz"] + (v["cz_lef"] - v["cz_de0"]) * d_lef
    Czq = v["czq"] + v["dczq_lef"] * d_lef
    Cy0 = (v["cy"] + (v["cy_lef"] - v["cy"]) * d_lef
           + (v["dcy_a20"] + (v["cy_a20_lef"] - v["dcy_a20"]) * d_lef) * d_a + v["dcy_r30"] * d_r)
    Cyp = v["cyp"] + v["dcyp_lef"] * d_lef
    Cyr = v["cyr"] + v["dcyr_lef"] * d_lef

    def lateral(c, beta_term):
        base = (v[c] + (v[f"{c}_lef"] - v[f"{c}_de0"]) * d_lef
                + (v[f"d{c}_a20"] + (v[f"{c}_a20_lef"] - v[f"d{c}_a20"]) * d_lef) * d_a
                + v[f"d{c}_r30"] * d_r + beta_term * beta_deg)
        return base, v[f"{c}p"] + v[f"d{c}p_lef"] * d_lef, v[f"{c}r"] + v[f"d{c}r_lef"] * d_lef

    Cl0, Clp, Clr = lateral("cl", v["dclb"])
    Cn0, Cnp, Cnr = lateral("cn", v["dcnb"])
    yaw_arm = arm * cbar_over_b
    return Coefficients(
        Cx0=v["cx"] + (v["cx_lef"] - v["cx_de0"]) * d_lef,
        Cy0=Cy0, Cz0=Cz0, Cl0=Cl0,
        Cm0=v["cm"] * v["eta_el"] + Cz0 * arm + (v["cm_lef"] - v["cm_de0"]) * d_lef + v["dcm"],
        Cn0=Cn0 - Cy0 * yaw_arm,
        Cxq=v["cxq"] + v["dcxq_lef"] * d_lef,
        Czq=Czq,
        Cmq=v["cmq"] + v["dcmq_lef"] * d_lef + Czq * arm,
        Cyp=Cyp, Cyr=Cyr, Clp=Clp, Clr=Clr,
        Cnp=Cnp - Cyp * yaw_arm, Cnr=Cnr - Cyr * yaw_arm)


def _controls(aero, lef_cmd_deg, da_deg, dr_deg):
    d_lef = 1.0 - lef_deflection_deg(aero, lef_cmd_deg) / LEF_MAX_DEG
    return d_lef, da_deg / AILERON_REF_DEG, dr_deg / RUDDER_REF_DEG


def coefficients(aero: AeroModel, alpha_rad, beta_rad, da_deg, de_deg, dr_deg, lef_cmd_deg,
                 x_cg=X_CG_REF, cbar_over_b=3.4503 / 9.144) -> Coefficients:
    """Eq. (9) coefficients at scattered points (all arguments broadcast together).

    alpha_rad, beta_rad: aerodynamic angles (rad); da/de/dr_deg: aileron, elevator,
    rudder (deg); lef_cmd_deg: flap command (deg), limited by :func:`lef_deflection_deg`;
    x_cg: c.g. (fraction of c̄); cbar_over_b: c̄/b (1/A).
    """
    alpha_deg, beta_deg = jnp.rad2deg(alpha_rad), jnp.rad2deg(beta_rad)
    vals = _table_values_points(aero, alpha_deg, beta_deg, de_deg)
    return _build_up(vals, beta_deg, *_controls(aero, lef_cmd_deg, da_deg, dr_deg),
                     x_cg, cbar_over_b)


def coefficients_on_grid(aero: AeroModel, alpha_rad, beta_rad, da_deg, de_deg, dr_deg,
                         lef_cmd_deg, x_cg=X_CG_REF, cbar_over_b=3.4503 / 9.144) -> Coefficients:
    """Eq. (9) coefficients on the tensor grid alpha_rad (Na,) × beta_rad (Nb,).

    Controls are scalars; lef_cmd_deg is scalar or (Na,) (a schedule in α). Fields come
    out broadcastable to (Na, Nb): α-only ones (the rate derivatives) as (Na, 1).
    """
    return grid_coefficients(grid_tables(aero, jnp.rad2deg(alpha_rad), jnp.rad2deg(beta_rad),
                                         da_deg, de_deg, dr_deg, lef_cmd_deg, x_cg, cbar_over_b))


def range_flags(aero: AeroModel, alpha_rad, beta_rad, lef_cmd_deg=LEF_MAX_DEG,
                da_deg=0.0, de_deg=0.0, dr_deg=0.0) -> jax.Array:
    """Bitmask (int32) of where the model leaves its tables: FLAG_* of this module."""
    alpha_deg, beta_deg = jnp.rad2deg(alpha_rad), jnp.rad2deg(beta_rad)
    a1, b1 = aero.alpha1.knots, aero.beta1.knots
    flags = jnp.where((alpha_deg < a1[0]) | (alpha_deg > a1[-1]), FLAG_ALPHA, 0)
    flags |= jnp.where((beta_deg < b1[0]) | (beta_deg > b1[-1]), FLAG_BETA, 0)
    lef_off_stop = lef_deflection_deg(aero, lef_cmd_deg) < LEF_MAX_DEG
    flags |= jnp.where((alpha_deg > aero.alpha2.knots[-1]) & lef_off_stop, FLAG_LEF_ALPHA, 0)
    bad_ctl = ((jnp.abs(de_deg) > 25.0) | (jnp.abs(da_deg) > AILERON_REF_DEG)
               | (jnp.abs(dr_deg) > RUDDER_REF_DEG))
    return (flags | jnp.where(bad_ctl, FLAG_CONTROL, 0)).astype(jnp.int32)
