"""Equilibrium equations of the complete F-16 model at fixed controls and thrust (multistart).

Unknowns X = (v, α, β, p̂, q̂, r̂, θ, φ) (1, rad, rad, 1, 1, 1, rad, rad), made
nondimensional with a fixed *reference speed* V_ref (default 120 m/s):
v = V/V_ref, p̂ = p b/(2V_ref), q̂ = q c̄/(2V_ref), r̂ = r b/(2V_ref); the groups
μ, I, h and the weight coefficient C_W = mg/(½ρV_ref²S) at V_ref; the thrust enters as
C_T = T/(½ρV_ref²S), T = (T/T_max)·``Aircraft.T_max_N``. Because :func:`eqscan.model.eom.rhs`
references C_T and C_W to that fixed speed (weight and thrust constant as v varies), its
equations are exact for every v, so the equilibrium speed V = v V_ref is an unknown and
the choice of V_ref only scales the variables.

The flap sits at its static equilibrium of Eq. (7), δ_lc = k2 α, δ_l = k5 + k2 α (deg),
so the two Eq. (7) rows vanish identically. The residual is the other eight rows of
``eom.rhs`` (v̇, α̇, β̇, ṗ, q̇, ṙ, θ̇, φ̇) times :func:`row_weights`:
(2μ, 2μ, 2μ, I_x, I_y, I_z, 1, 1), which puts force and moment rows in coefficient units,
times :data:`ROW_BALANCE`, which equilibrates the rows of J·diag(X_SCALE) (their median
norms at the u = 0 equilibria were 0.20, 2.9, 1.2, 0.003, 0.044, 0.003, 0.010, 0.008).
Equilibrated rows cut the Levenberg–Marquardt iterations per converged start from a
median of 68 to 13 (measured on 1024 random starts); the zeros are unchanged, and every
weight is ≥ 1, so a weighted residual ≤ tol bounds the unweighted ``eom.rhs`` rows too.

Starts are (V, α, β, Ω, θ, φ) in the columns of
:class:`eqscan.multistart.starts.MultistartGrid` (V in ft/s, angles in rad, Ω in rad/s)
with the angular velocity along the vertical, ω_b = Ω (−sinθ, sinφ cosθ, cosφ cosθ),
the paper's p = −|ω| sinθ, q = |ω| sinφ cosθ, r = |ω| cosφ cosθ. Ω is the paper's |ω|
with a sign: Ω > 0 turns about the downward vertical (clockwise seen from above), Ω < 0
the other way. With θ in [−90°, 90°] and φ in (−180°, 180°] the attitude fixes the
vertical, so a grid of |ω| ≥ 0 alone has no start near a spin of the other sense.

The attitude (θ, φ) and (π − θ, φ + π) give the same body-axis vertical, hence the same
residual; :func:`canonical` maps a state to θ in [−π/2, π/2], φ in (−π, π].
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._traced import persistent_jit
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft, NondimParams
from eqscan.model.aircraft import FT_M
from eqscan.model.eom import STATE_NAMES, STATE_UNITS, Controls, rhs, static_lef
from eqscan.multistart.starts import MultistartGrid, omega_vertical_rates

REFERENCE_SPEED_MPS = 120.0
#: The unknowns X: the state columns of ``eom`` without the flap (δ_lc, δ_l static).
UNKNOWN_INDEX = (0, 1, 2, 3, 4, 5, 8, 9)
UNKNOWN_NAMES = tuple(STATE_NAMES[i] for i in UNKNOWN_INDEX)
UNKNOWN_UNITS = tuple(STATE_UNITS[i] for i in UNKNOWN_INDEX)
START_NAMES = MultistartGrid.NAMES     # (v_ft_s, alpha_rad, beta_rad, omega_rad_s, θ, φ)
START_UNITS = ("ft/s", "rad", "rad", "rad/s", "rad", "rad")
#: Rows of ``eom.rhs`` that form the residual (the Eq. 7 rows 6, 7 vanish identically).
ROWS = (0, 1, 2, 3, 4, 5, 8, 9)
#: Typical sizes of X: LM damping, the stall test and clustering act on X / X_SCALE.
X_SCALE = np.array([0.1, 0.1, 0.1, 0.01, 0.01, 0.01, 0.5, 0.5])
#: Row equilibration on top of the coefficient units (module docstring), all ≥ 1.
ROW_BALANCE = np.array([10.0, 1.0, 2.0, 1000.0, 100.0, 1000.0, 300.0, 300.0])
ALPHA_RANGE_RAD = (np.deg2rad(-20.0), np.deg2rad(90.0))   # TP-1538 ALPHA1 axis
BETA_MAX_RAD = np.deg2rad(30.0)                            # TP-1538 BETA1 axis


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrimProblem:
    """Traced data of the residual: aerodynamics, groups at V_ref, controls, thrust."""

    aero: AeroModel
    P: NondimParams             # static_lef(aircraft.nondim(C_W at V_ref))
    controls_deg: jax.Array     # (3,) δa, δe, δr
    C_T: jax.Array              # T / (½ρV_ref²S)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CaseParams:
    """The part of a :class:`TrimProblem` that differs between multistart cases (controls,
    thrust, aircraft); stacked along a leading case axis, each solver lane reads its row."""

    P: NondimParams
    controls_deg: jax.Array     # (3,) δa, δe, δr
    C_T: jax.Array              # T / (½ρV_ref²S)


def case_params(aircraft: Aircraft, controls_deg=(0.0, 0.0, 0.0), thrust_fraction: float = 0.2,
                reference_speed_mps: float = REFERENCE_SPEED_MPS) -> CaseParams:
    """Groups at ``reference_speed_mps``, controls and C_T at T = thrust_fraction · T_max."""
    qS = 0.5 * aircraft.rho_kgm3 * reference_speed_mps**2 * aircraft.S_m2
    P = static_lef(aircraft.nondim(aircraft.CW_from_speed(reference_speed_mps)))
    return CaseParams(P, jnp.asarray(controls_deg, dtype=jnp.float64),
                      jnp.asarray(thrust_fraction * aircraft.T_max_N / qS, dtype=jnp.float64))


def make_problem(aero: AeroModel, aircraft: Aircraft, controls_deg=(0.0, 0.0, 0.0),
                 thrust_fraction: float = 0.2,
                 reference_speed_mps: float = REFERENCE_SPEED_MPS) -> TrimProblem:
    """The problem at T = thrust_fraction · T_max (N), groups at ``reference_speed_mps``."""
    c = case_params(aircraft, controls_deg, thrust_fraction, reference_speed_mps)
    return TrimProblem(aero, c.P, c.controls_deg, c.C_T)


def full_state(X, P: NondimParams):
    """The 10-state x of ``eom.rhs`` from X (8,), flap at its static equilibrium."""
    lef_cmd = P.k2 * jnp.rad2deg(X[1])
    return jnp.concatenate([X[:6], jnp.stack([lef_cmd, lef_cmd + P.k5]), X[6:]])


def row_weights(P: NondimParams):
    """(2μ, 2μ, 2μ, I_x, I_y, I_z, 1, 1) × :data:`ROW_BALANCE` (module docstring), (8,)."""
    two_mu, one = 2.0 * P.mu, jnp.ones(())
    units = jnp.stack([two_mu, two_mu, two_mu, P.Ix, P.Iy, P.Iz, one, one])
    return units * jnp.asarray(ROW_BALANCE)


def complete_rhs(X, pb: TrimProblem):
    """dx/dt̂ (10,) of the complete model at X with the flap at its static equilibrium."""
    u = Controls.from_vector(pb.controls_deg)
    return rhs(pb.aero, pb.P, full_state(X, pb.P), u, pb.C_T)


def residual(X, pb: TrimProblem):
    """Weighted equilibrium residual (8,): rows :data:`ROWS` of ``eom.rhs`` × :func:`row_weights`."""
    return complete_rhs(X, pb)[jnp.array(ROWS)] * row_weights(pb.P)


def residual_case(X, aero: AeroModel, case: CaseParams):
    """:func:`residual` of the problem ``(aero, case)``: the solver's per-case form."""
    return residual(X, TrimProblem(aero, case.P, case.controls_deg, case.C_T))


# module-level kernels of argument data only: kept traced across processes (key = ())
_complete_rhs_batch = persistent_jit(jax.vmap(complete_rhs, in_axes=(0, None)),
                                     "multistart_complete_rhs", ())


def complete_rhs_rows(X, pb: TrimProblem) -> np.ndarray:
    """:func:`complete_rhs` of states X (K, 8) on the host: (K, 10)."""
    X = np.asarray(X, dtype=float).reshape(-1, 8)
    if not len(X):
        return np.zeros((0, 10))
    return np.asarray(_complete_rhs_batch(jnp.asarray(_pad_rows(X)), pb))[:len(X)]


def _pad_rows(a) -> np.ndarray:
    """``a`` (K, ...) with its first row repeated up to a power of two >= 8 rows, so that
    the per-equilibrium functions compile for few shapes over many cases."""
    a = np.asarray(a)
    k = max(8, 1 << (len(a) - 1).bit_length())
    return np.concatenate([a, np.repeat(a[:1], k - len(a), axis=0)])


def in_range(X):
    """α in [−20°, 90°], |β| ≤ 30° (the tables' axes) and v > 0."""
    return ((X[0] > 0.0) & (X[1] >= ALPHA_RANGE_RAD[0]) & (X[1] <= ALPHA_RANGE_RAD[1])
            & (jnp.abs(X[2]) <= BETA_MAX_RAD))


# ------------------------------------------------------------------ host-side maps
def rate_scales(aircraft: Aircraft, reference_speed_mps: float) -> np.ndarray:
    """(b, c̄, b)/(2 V_ref): p̂ = p · scale[0] etc. (s)."""
    b, c = aircraft.b_m, aircraft.cbar_m
    return np.array([b, c, b]) / (2.0 * reference_speed_mps)


def starts_to_unknowns(starts, aircraft: Aircraft,
                       reference_speed_mps: float = REFERENCE_SPEED_MPS) -> np.ndarray:
    """(N, 6) starts (V ft/s, α, β, Ω rad/s signed, θ, φ) → (N, 8) X, ω along the vertical.

    p, q, r from :func:`eqscan.multistart.starts.omega_vertical_rates` (|Ω|) times sign(Ω).
    """
    s = np.asarray(starts, dtype=float)
    omega, theta, phi = s[:, 3], s[:, 4], s[:, 5]
    pqr = np.sign(omega)[:, None] * np.stack(omega_vertical_rates(omega, theta, phi), axis=1)
    v = s[:, :1] * FT_M / reference_speed_mps
    return np.concatenate([v, s[:, 1:3], pqr * rate_scales(aircraft, reference_speed_mps),
                           s[:, 4:6]], axis=1)


def wrap_angle(a):
    """Angle(s) mapped to (−π, π]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def canonical(X) -> np.ndarray:
    """States (N, 8) with θ in [−π/2, π/2] and φ in (−π, π] (same vertical, same residual)."""
    X = np.array(X, dtype=float, copy=True)
    theta = wrap_angle(X[:, 6])
    flip = np.abs(theta) > np.pi / 2
    X[:, 6] = np.where(flip, wrap_angle(np.pi - theta), theta)
    X[:, 7] = wrap_angle(np.where(flip, X[:, 7] + np.pi, X[:, 7]))
    return X


def to_si(X, aircraft: Aircraft, reference_speed_mps: float = REFERENCE_SPEED_MPS) -> dict:
    """SI columns of states X (N, 8): V (m/s), α, β, p, q, r (rad/s), θ, φ, thrust-free."""
    X = np.asarray(X, dtype=float)
    pqr = X[:, 3:6] / rate_scales(aircraft, reference_speed_mps)
    return {"V_mps": X[:, 0] * reference_speed_mps, "alpha_rad": X[:, 1], "beta_rad": X[:, 2],
            "p_radps": pqr[:, 0], "q_radps": pqr[:, 1], "r_radps": pqr[:, 2],
            "theta_rad": X[:, 6], "phi_rad": X[:, 7]}


def state_at_own_speed(X, aircraft: Aircraft, reference_speed_mps: float = REFERENCE_SPEED_MPS):
    """The 10-state at the equilibrium's own speed V_e = v V_ref (v = 1, rates over v)."""
    X = np.asarray(X, dtype=float)
    v = X[:, :1]
    lef_cmd = aircraft.lef_k2 * np.rad2deg(X[:, 1:2])
    return np.concatenate([np.ones_like(v), X[:, 1:3], X[:, 3:6] / v, lef_cmd,
                           lef_cmd + aircraft.lef_k5_deg, X[:, 6:8]], axis=1)


# ------------------------------------------------------------------ stability
def _jacobian_at_own_speed(aero, P, x, controls_deg, C_T):
    u = Controls.from_vector(controls_deg)
    return jax.jacfwd(lambda y: rhs(aero, P, y, u, C_T))(x)


_jacobians = persistent_jit(jax.vmap(_jacobian_at_own_speed, in_axes=(None, 0, 0, None, 0)),
                            "multistart_jacobians", ())


def eigenvalues(aero: AeroModel, aircraft: Aircraft, X, controls_deg, thrust_N: float,
                reference_speed_mps: float = REFERENCE_SPEED_MPS) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (K, 10) of the complete 10th-order model, Eqs. (1)–(8) with the LEF
    dynamics, linearised at fixed thrust at each equilibrium X (K, 8).

    Made nondimensional at the equilibrium's own speed V_e = v V_ref (v = 1, C_W and C_T at
    V_e, real LEF times k̂ = k·2V_e/c̄). Returns (eigenvalues in 1/t̂, t̂ = t·2V_e/c̄;
    the factor 2V_e/c̄ in 1/s that turns them into 1/s).
    """
    X = np.asarray(X, dtype=float)
    if X.shape[0] == 0:
        return np.zeros((0, 10), complex), np.zeros(0)
    V_e = X[:, 0] * reference_speed_mps
    params = [aircraft.nondim(aircraft.CW_from_speed(float(V))) for V in V_e]
    P = jax.tree.map(lambda *leaves: jnp.asarray(_pad_rows(np.stack(leaves))), *params)
    C_T = thrust_N / (0.5 * aircraft.rho_kgm3 * V_e**2 * aircraft.S_m2)
    x = state_at_own_speed(X, aircraft, reference_speed_mps)
    jac = np.asarray(_jacobians(aero, P, jnp.asarray(_pad_rows(x)),
                                jnp.asarray(controls_deg, float),
                                jnp.asarray(_pad_rows(C_T))))[:len(X)]
    ev = np.linalg.eigvals(jac)
    order = np.lexsort((ev.imag, ev.real), axis=-1)   # deterministic order: by Re, then Im
    return np.take_along_axis(ev, order, axis=-1), 2.0 * V_e / aircraft.cbar_m
