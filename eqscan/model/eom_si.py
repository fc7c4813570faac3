"""Dimensional flat-earth 6-DOF model of the F-16 in SI units (independent of Eqs. 1–8).

State X = (V, α, β, p, q, r, δ_lc, δ_l, θ, φ): V (m/s), α, β (rad), p, q, r (rad/s),
δ_lc, δ_l (deg), θ, φ (rad). Inputs: controls (deg), thrust T (N) along body x.

Written in body-velocity form: (u, v, w) = V(cosα cosβ, sinβ, sinα cosβ),
m(u̇, v̇, ẇ) = q̄S(Cx, Cy, Cz) + (T, 0, 0) + m g(−sinθ, cosθ sinφ, cosθ cosφ) − m ω×(u, v, w),
then V̇ = (u u̇ + v v̇ + w ẇ)/V, α̇ = (u ẇ − w u̇)/(u² + w²), β̇ = (V v̇ − v V̇)/(V² cosβ);
I ω̇ = M − ω × (I ω + h_e) with the full inertia matrix and the engine's angular
momentum h_e = (H, 0, 0); LEF law of Eq. (7) in seconds; Euler-angle rates.
It shares only the aerodynamic coefficients with :mod:`eqscan.model.eom`, so agreement
between the two after scaling tests the nondimensional derivation.
"""

from __future__ import annotations

import jax.numpy as jnp

from eqscan.model.aero import AeroModel, coefficients
from eqscan.model.aircraft import Aircraft
from eqscan.model.eom import Controls


def rhs_si(aero: AeroModel, ac: Aircraft, X, u: Controls, thrust_N):
    """dX/dt (SI) of the dimensional model. X: (10,)."""
    V, alpha, beta, p, q, r, lef_cmd, lef, theta, phi = (X[i] for i in range(10))
    m, S, b, c, g, rho = ac.mass_kg, ac.S_m2, ac.b_m, ac.cbar_m, ac.g_mps2, ac.rho_kgm3
    coef = coefficients(aero, alpha, beta, u.da_deg, u.de_deg, u.dr_deg, lef, ac.x_cg, c / b)
    Cx, Cy, Cz, Cl, Cm, Cn = coef.totals(p * b / (2 * V), q * c / (2 * V), r * b / (2 * V))
    qbar_S = 0.5 * rho * V**2 * S

    vel = V * jnp.stack([jnp.cos(alpha) * jnp.cos(beta), jnp.sin(beta),
                         jnp.sin(alpha) * jnp.cos(beta)])
    omega = jnp.stack([p, q, r])
    force = (qbar_S * jnp.stack([Cx, Cy, Cz]) + jnp.stack([thrust_N, 0.0, 0.0])
             + m * g * jnp.stack([-jnp.sin(theta), jnp.cos(theta) * jnp.sin(phi),
                                  jnp.cos(theta) * jnp.cos(phi)]))
    acc = force / m - jnp.cross(omega, vel)
    uu, vv, ww = vel
    V_dot = jnp.dot(vel, acc) / V
    alpha_dot = (uu * acc[2] - ww * acc[0]) / (uu**2 + ww**2)
    beta_dot = (V * acc[1] - vv * V_dot) / (V**2 * jnp.cos(beta))

    inertia = jnp.array([[ac.Ix_kgm2, 0.0, -ac.Ixz_kgm2],
                         [0.0, ac.Iy_kgm2, 0.0],
                         [-ac.Ixz_kgm2, 0.0, ac.Iz_kgm2]])
    moment = qbar_S * jnp.stack([b * Cl, c * Cm, b * Cn])
    h_total = inertia @ omega + jnp.array([ac.H_engine_kgm2s, 0.0, 0.0])
    omega_dot = jnp.linalg.solve(inertia, moment - jnp.cross(omega, h_total))

    lef_cmd_dot = (ac.lef_k1_s * jnp.rad2deg(alpha_dot) + ac.lef_k2 * jnp.rad2deg(alpha)
                   - lef_cmd) / ac.lef_k3_s
    lef_dot = (lef_cmd + ac.lef_k5_deg - lef) / ac.lef_k6_s
    theta_dot = q * jnp.cos(phi) - r * jnp.sin(phi)
    phi_dot = p + (q * jnp.sin(phi) + r * jnp.cos(phi)) * jnp.tan(theta)
    return jnp.stack([V_dot, alpha_dot, beta_dot, *omega_dot, lef_cmd_dot, lef_dot,
                      theta_dot, phi_dot])


def nondim_to_si(ac: Aircraft, x, V_e):
    """Map a nondimensional state of Eqs. (1)–(8) at reference speed V_e to SI."""
    b, c = ac.b_m, ac.cbar_m
    scale = jnp.array([V_e, 1, 1, 2 * V_e / b, 2 * V_e / c, 2 * V_e / b, 1, 1, 1, 1.0])
    return x * scale


def si_rate_to_nondim(ac: Aircraft, X_dot, V_e):
    """Map dX/dt (SI) to dx/dt̂ of the nondimensional state (t̂ = t·2V_e/c̄)."""
    b, c = ac.b_m, ac.cbar_m
    scale = jnp.array([1 / V_e, 1, 1, b / (2 * V_e), c / (2 * V_e), b / (2 * V_e), 1, 1, 1, 1.0])
    return X_dot * scale * c / (2 * V_e)
