"""The paper's nondimensional 10th-order equations of motion, Eqs. (1)–(8), as derived.

State x = (v, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ):
  v = V/V_e; α, β (rad); p̂ = pb/2V_e, q̂ = qc̄/2V_e, r̂ = rb/2V_e; δ_lc, δ_l flap
  command and flap (deg); θ, φ pitch and roll (rad).
Inputs: controls u = (δa, δe, δr) in deg, the thrust and weight coefficients C_T, C_W.
Time: t̂ = t·2V_e/c̄.

The equations are derived from the flat-earth rigid-body equations (see
:mod:`eqscan.model.eom_si`, and docs/equations.md). Where they differ from the print:

* Eq. (1) is garbled in the print; derived: the gravity term is
  C_W(−sinθ cosα cosβ + cosθ sinφ sinβ + cosθ cosφ sinα cosβ).
* Eq. (2) as printed lacks the axial force term −Cx sinα in the bracket (without it
  Eq. (10) would not follow from Eqs. (1)–(2)).
* C_T and C_W are referenced to V_e (T = ½ρV_e²S C_T, mg = ½ρV_e²S C_W), so weight and
  thrust stay constant when v changes: their terms carry 1/(2μ) in Eq. (1) and 1/(2μ v)
  in Eqs. (2)–(3), where the print's v²/(2μ) and v/(2μ) correspond to coefficients at the
  instantaneous speed. At v = 1 (every equilibrium) the two readings coincide.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from eqscan.model.aero import AeroModel, coefficients
from eqscan.model.aircraft import NondimParams

#: (name, units, long name) of the ten states of x, in order: the one table of state
#: columns that the result files' writers use (V_e: the reference speed of Eq. (1)).
STATE_COLUMNS = (("v", "1", "speed ratio V/V_e"), ("alpha_rad", "rad", "angle of attack"),
                 ("beta_rad", "rad", "sideslip angle"), ("p_hat", "1", "roll rate pb/2V_e"),
                 ("q_hat", "1", "pitch rate qc/2V_e"), ("r_hat", "1", "yaw rate rb/2V_e"),
                 ("lef_cmd_deg", "deg", "leading-edge flap command"),
                 ("lef_deg", "deg", "leading-edge flap"), ("theta_rad", "rad", "pitch angle"),
                 ("phi_rad", "rad", "roll angle"))
STATE_NAMES = tuple(name for name, _, _ in STATE_COLUMNS)
STATE_UNITS = tuple(units for _, units, _ in STATE_COLUMNS)


class Controls(NamedTuple):
    """Aileron, elevator and rudder deflections (deg)."""

    da_deg: jax.Array = 0.0
    de_deg: jax.Array = 0.0
    dr_deg: jax.Array = 0.0

    @classmethod
    def from_vector(cls, u_deg) -> "Controls":
        """From a (3,) vector (δa, δe, δr) deg, the layout of control arrays in files and
        of the scan's (K, 3) control rows (traceable: works on a JAX array in jit)."""
        return cls(u_deg[0], u_deg[1], u_deg[2])


def body_coefficients(aero: AeroModel, P: NondimParams, x, u: Controls):
    """Total (Cx, Cy, Cz, Cl, Cm, Cn) at state x: Eq. (9) with the flap at δ_l."""
    v, alpha, beta, p, q, r, _, lef = (x[i] for i in range(8))
    c = coefficients(aero, alpha, beta, u.da_deg, u.de_deg, u.dr_deg, lef, P.x_cg, 1.0 / P.A)
    return c.totals(p, q, r, v)


def gravity_terms(alpha, beta, theta, phi):
    """Body-axis unit weight g_b/g = (−sinθ, cosθ sinφ, cosθ cosφ) projected as in Eqs. (1)–(3).

    Returns (along V, α-direction, β-direction): the factors multiplying C_W.
    """
    gx, gy, gz = -jnp.sin(theta), jnp.cos(theta) * jnp.sin(phi), jnp.cos(theta) * jnp.cos(phi)
    return wind_projections(alpha, beta, gx, gy, gz)


def wind_projections(alpha, beta, fx, fy, fz):
    """(F·e_V, F·e_α cosβ, F·e_β) of a body-axis vector: the brackets of Eqs. (1)–(3).

    e_V = (cosα cosβ, sinβ, sinα cosβ); the α-bracket is fz cosα − fx sinα (divided by
    cosβ in Eq. 2); the β-bracket is −fx cosα sinβ + fy cosβ − fz sinα sinβ.
    """
    ca, sa, cb, sb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta), jnp.sin(beta)
    along = fx * ca * cb + fy * sb + fz * sa * cb
    normal = fz * ca - fx * sa
    side = -fx * ca * sb + fy * cb - fz * sa * sb
    return along, normal, side


def angular_accelerations(P: NondimParams, v, p, q, r, Cl, Cm, Cn):
    """(ṗ, q̇, ṙ) of Eqs. (4)–(6); the coupled roll/yaw pair solved in closed form."""
    A, Ix, Iy, Iz, Ixz, h = P.A, P.Ix, P.Iy, P.Iz, P.Ixz, P.h
    roll = (Iy / A**3 - Iz) * q * r + Ixz * p * q + v**2 * Cl / A      # = Ix ṗ − Ixz ṙ
    yaw = (Ix - Iy / A**3) * p * q - Ixz * q * r + h * q + v**2 * Cn / A  # = Iz ṙ − Ixz ṗ
    det = Ix * Iz - Ixz**2
    p_dot = (Iz * roll + Ixz * yaw) / det
    r_dot = (Ix * yaw + Ixz * roll) / det
    q_dot = (A * (Iz - Ix) * p * r + A * Ixz * (r**2 - p**2) - A * h * r + v**2 * Cm) / Iy
    return p_dot, q_dot, r_dot


def rhs(aero: AeroModel, P: NondimParams, x, u: Controls, C_T, C_W=None):
    """dx/dt̂ of the complete 10th-order model, Eqs. (1)–(8) as derived. x: (10,).

    C_W defaults to P.C_W (the weight coefficient the groups were made for).
    """
    return _rhs(P, x, body_coefficients(aero, P, x, u), C_T, P.C_W if C_W is None else C_W)


def _rhs(P: NondimParams, x, coef, C_T, C_W):
    v, alpha, beta, p, q, r, lef_cmd, lef, theta, phi = (x[i] for i in range(10))
    A, mu = P.A, P.mu
    Cx, Cy, Cz, Cl, Cm, Cn = coef
    aero_V, aero_n, aero_s = wind_projections(alpha, beta, Cx, Cy, Cz)
    thr_V, thr_n, thr_s = wind_projections(alpha, beta, C_T, 0.0, 0.0)
    g_V, g_n, g_s = gravity_terms(alpha, beta, theta, phi)
    ca, sa, cb = jnp.cos(alpha), jnp.sin(alpha), jnp.cos(beta)

    v_dot = (v**2 * aero_V + thr_V + C_W * g_V) / (2 * mu)                          # Eq. 1
    alpha_dot = (q - (r * sa + p * ca) * jnp.tan(beta) / A
                 + (v * aero_n + (thr_n + C_W * g_n) / v) / (2 * mu * cb))           # Eq. 2
    beta_dot = ((p * sa - r * ca) / A
                + (v * aero_s + (thr_s + C_W * g_s) / v) / (2 * mu))                 # Eq. 3
    p_dot, q_dot, r_dot = angular_accelerations(P, v, p, q, r, Cl, Cm, Cn)         # Eqs. 4-6
    lef_cmd_dot = (P.k1 * jnp.rad2deg(alpha_dot) + P.k2 * jnp.rad2deg(alpha) - lef_cmd) / P.k3
    lef_dot = (lef_cmd + P.k5 - lef) / P.k6                                         # Eq. 7
    theta_dot = q * jnp.cos(phi) - r * jnp.sin(phi) / A                             # Eq. 8
    phi_dot = (p + (A * q * jnp.sin(phi) + r * jnp.cos(phi)) * jnp.tan(theta)) / A
    return jnp.stack([v_dot, alpha_dot, beta_dot, p_dot, q_dot, r_dot,
                      lef_cmd_dot, lef_dot, theta_dot, phi_dot])


def rhs_speed_balanced(aero: AeroModel, P: NondimParams, x, u: Controls, C_W=None):
    """(dx/dt̂, C_T) with C_T chosen so that v̇ = 0 (Eq. 1 solved for the thrust).

    From Eq. (1) = 0: C_T cosα cosβ = −v² (C·e_V) − C_W (g_b·e_V).
    With v = 1 this is the paper's elimination of C_T; at C_W = 0 it gives
    C_T = −(Cx + Cy tanβ/cosα + Cz tanα) and Eqs. (10), (11) in the α, β rows.
    """
    C_W = P.C_W if C_W is None else C_W
    coef = body_coefficients(aero, P, x, u)
    v, alpha, beta, theta, phi = x[0], x[1], x[2], x[8], x[9]
    aero_V = wind_projections(alpha, beta, *coef[:3])[0]
    g_V = gravity_terms(alpha, beta, theta, phi)[0]
    C_T = -(v**2 * aero_V + C_W * g_V) / (jnp.cos(alpha) * jnp.cos(beta))
    return _rhs(P, x, coef, C_T, C_W), C_T


def static_lef(P: NondimParams) -> NondimParams:
    """Groups with unit LEF times: for equilibrium residuals, which do not depend on them.

    The Eq. (7) rows become δ_lc − k2 α and δ_lc + k5 − δ_l: O(1) at every C_W (the true
    times k̂ = k·2V_e/c̄ grow without bound as C_W → 0).
    """
    return dataclasses.replace(P, k1=0.0, k3=1.0, k6=1.0)


def lef_equilibrium_deg(P: NondimParams, alpha_rad):
    """Flap command and flap at equilibrium: δ_lc = k2 α, δ_l = k5 + k2 α (deg)."""
    lef_cmd = P.k2 * jnp.rad2deg(alpha_rad)
    return lef_cmd, lef_cmd + P.k5


def vertical_axis_attitude(A, p_hat, q_hat, r_hat, flip: bool = False):
    """(θ, φ) that make Eqs. (8) vanish: ω along the vertical, ω_b = |ω|(−sinθ, sinφ cosθ, cosφ cosθ).

    With dimensional rates tanφ = q/r and tanθ = −p/(q sinφ + r cosφ), i.e. in the
    paper's variables φ = atan2(A q̂, r̂), θ = atan(−p̂/(A q̂ sinφ + r̂ cosφ)). (The print's
    φ = atan[q/(A r)] and θ = atan[−A p/(q sinφ + A r cosφ)] misplace A.) ``flip`` gives
    the other attitude, ω pointing the other way along the vertical: (−θ, φ + π).
    """
    phi = jnp.arctan2(A * q_hat, r_hat)
    theta = jnp.arctan(-p_hat / (A * q_hat * jnp.sin(phi) + r_hat * jnp.cos(phi)))
    if flip:
        return -theta, phi + jnp.pi
    return theta, phi
