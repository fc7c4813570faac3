"""The paper's continuation of the F-16 equilibria, on the general core :func:`continue_branch`.

**In C_W** (the paper's step 2). Unknowns z = (α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) (rad, 1, deg,
rad), v = 1, C_T eliminated through v̇ = 0 with gravity included; the residual is rows 1..9
of :func:`eqscan.model.eom.rhs_speed_balanced` with the groups ``static_lef(nondim(C_W))``,
i.e. Eqs. (2)–(8) with h = 4H √C_W / (b² √(2ρSmg)) varying along the branch. The branch
starts at C_W = 0 exactly, from a zero-gravity equilibrium with the attitude of
:func:`eqscan.model.eom.vertical_axis_attitude` (or its flip).

Because h ∝ √C_W, ∂f/∂C_W is infinite at C_W = 0 and the branch leaves it with
dz/dC_W ~ C_W^(-1/2). The continuation variable is therefore ``lam = σ = √C_W`` (f is smooth
in σ); columns and special points report C_W = σ². For σ > 0 folds in σ and in C_W coincide.

**In a control** (δa, δe or δr, deg) at fixed C_W: the same unknowns and residual, lam = the
control / 10 deg (so that a unit of arclength is about 10 deg). **In thrust** at fixed
controls with the speed free: unknowns
x = (v, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) of the complete model made nondimensional with a
reference speed V_ref (C_W,ref = mg/(½ρV_ref²S), h and k̂ at V_ref), residual
``eom.rhs(static_lef(P_ref), x, C_T = T/(½ρV_ref²S))``, lam = T / T_max.

Every point is reported at its own speed V_e (v = 1): state (N, 10), C_W, C_T = T/(½ρV_e²S),
T = m g C_T / C_W (N; at C_W = 0 the limit, ±inf, or NaN when C_T = 0), V_e = √(mg/(½ρSC_W))
(+inf at C_W = 0). Eigenvalues are those of the complete 10th-order model, Eqs. (1)–(8),
linearised at fixed C_T with the real LEF times k̂ = k·2V_e/c̄, in units of t̂ = t·2V_e/c̄.
The Eq. (7) rows are linearised in the rate form k̂1/k̂3 = k1/k3, 1/k̂ = c̄/(2V_e k), which is
the same for C_W > 0 and has the finite limit (frozen flap) at C_W = 0.

A zero eigenvalue of that model on a C_W or control branch is a fold in *thrust* (the
physical curve of equilibria turns in T), not a singularity of the continuation system, so
the core's branch-point test (which assumes eigenvalues of ∂f/∂z) is switched off there;
such crossings are reported as ``thrust_fold`` between points, "not located" (state and
parameter interpolated linearly on Re μ; detail: Re μ at both ends). On thrust branches
they are the core's folds. Hopf points are those of the complete model, located by the core.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._settings import ConfigError, check_settings, setting
from eqscan.continuation.arclength import continue_branch
from eqscan.continuation.branch import Branch, EndStatus
from eqscan.continuation.settings import ContinuationSettings
from eqscan.continuation.special import eigen_crossings
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft, NondimParams
from eqscan.model.eom import Controls, rhs, rhs_speed_balanced, static_lef, vertical_axis_attitude
from eqscan.scan.labels import branch_label, letters

PARAMETERS = ("C_W", "da_deg", "de_deg", "dr_deg", "thrust_N")
PARAMETER_UNITS = {"C_W": "1", "da_deg": "deg", "de_deg": "deg", "dr_deg": "deg", "thrust_N": "N"}
PARAMETER_LAM = {"C_W": "sqrt(C_W)", "da_deg": "da_deg / 10", "de_deg": "de_deg / 10",
                 "dr_deg": "dr_deg / 10", "thrust_N": "thrust_N / T_max_N"}
CONTROL_LAM_DEG = 10.0      # a control's continuation variable is δ / (10 deg): O(1) per step
#: Scales of z = (α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) in the arclength norm.
Z_SCALE = np.array([0.1, 0.1, 0.01, 0.01, 0.01, 10.0, 10.0, 0.5, 0.5])
X_SCALE = np.concatenate([[0.1], Z_SCALE])   # thrust continuation: v first


def _default_core() -> ContinuationSettings:
    return ContinuationSettings(ds=0.02, ds_max=0.05, newton_tol=1e-11, max_steps=400)


@dataclass(frozen=True)
class EquilibriumContinuationSettings:
    """Continuation of the aircraft's equilibria in one parameter (see the module docstring).

    The lam bounds of ``continuation`` are replaced by those derived here: the parameter
    bounds ``param_min``/``param_max`` in the parameter's units (a control: the C_W of the
    start is held) and, for C_W, V_e ≥ V_min as a bound on √C_W. A point is
    *feasible* when V_min ≤ V_e ≤ V_max and T_min ≤ T ≤ T_max (T window as fractions of
    ``Aircraft.T_max_N``). With ``stop_on_leaving`` the branch ends at the first point that
    leaves the feasible set after having been in it (a C_W branch starts at V_e = ∞, T = ±∞).
    """

    parameter: str = setting("C_W", choices=PARAMETERS, doc="continuation parameter")
    param_min: float = setting(0.0, doc="lower bound of the parameter (its units)")
    param_max: float = setting(2.0, doc="upper bound of the parameter (its units)")
    V_min_mps: float = setting(60.0, lo=1.0, unit="m/s", doc="lowest speed (C_W: a bound)")
    V_max_mps: float = setting(204.0, lo=1.0, unit="m/s", doc="highest feasible speed (M 0.6)")
    T_min_frac: float = setting(0.0, lo=-10.0, hi=10.0, doc="lowest feasible T / T_max")
    T_max_frac: float = setting(1.0, lo=-10.0, hi=10.0, doc="highest feasible T / T_max")
    stop_on_leaving: bool = setting(True, doc="end when the branch leaves the feasible set")
    reference_speed_mps: float = setting(0.0, lo=0.0, unit="m/s",
                                         doc="thrust continuation: V_ref (0: the start's V_e)")
    arclength: ContinuationSettings = field(default_factory=_default_core)

    def __post_init__(self) -> None:
        check_settings(self, "equilibrium.")
        if not self.param_min < self.param_max:
            raise ConfigError(f"equilibrium.param_min = {self.param_min!r}: must be below "
                              f"param_max = {self.param_max!r}")
        if self.parameter == "C_W" and self.param_min < 0:
            raise ConfigError(f"equilibrium.param_min = {self.param_min!r}: C_W must be >= 0")
        if not self.V_min_mps < self.V_max_mps:
            raise ConfigError(f"equilibrium.V_min_mps = {self.V_min_mps!r}: must be below "
                              f"V_max_mps = {self.V_max_mps!r}")
        if not self.T_min_frac < self.T_max_frac:
            raise ConfigError(f"equilibrium.T_min_frac = {self.T_min_frac!r}: must be below "
                              f"T_max_frac = {self.T_max_frac!r}")


# ------------------------------------------------------------------ jitted model functions
@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class _Ctx9:
    """Traced data of the 9-unknown problem (C_W or a control as lam).

    sigma = cw_weight lam + (1 − cw_weight) sigma_fixed, C_W = σ², h = h(C_W=1) σ;
    controls u = u_deg + lam u_dir.
    """

    aero: AeroModel
    P1: NondimParams            # groups at C_W = 1
    lef_s: jax.Array            # (k1, k3, k6) in s
    inv_t1: jax.Array           # c̄ / (2 V_e(C_W = 1)), s
    u_deg: jax.Array            # (3,)
    u_dir: jax.Array            # (3,)
    cw_weight: jax.Array
    sigma_fixed: jax.Array


def _groups9(c: _Ctx9, lam):
    sigma = c.cw_weight * lam + (1.0 - c.cw_weight) * c.sigma_fixed
    u = c.u_deg + lam * c.u_dir
    P = dataclasses.replace(c.P1, h=c.P1.h * sigma, C_W=sigma**2)
    return P, sigma, Controls(u[0], u[1], u[2])


def _residual9(z, lam, c: _Ctx9):
    """Rows 1..9 of the speed-balanced complete model at v = 1 (module docstring)."""
    P, _, u = _groups9(c, lam)
    f, _ = rhs_speed_balanced(c.aero, static_lef(P), jnp.concatenate([jnp.ones(1), z]), u)
    return f[1:]


def _thrust_coefficient9(z, lam, c: _Ctx9):
    P, _, u = _groups9(c, lam)
    return rhs_speed_balanced(c.aero, static_lef(P), jnp.concatenate([jnp.ones(1), z]), u)[1]


def _lef_rows(P: NondimParams, lef_s, inv_t, d_alpha_dot):
    """Eq. (7) linearised in rate form: 1/k̂ = inv_t / k (inv_t = c̄/2V_e), k̂1/k̂3 = k1/k3."""
    e = jnp.eye(10)
    k1, k3, k6 = lef_s[0], lef_s[1], lef_s[2]
    cmd = (k1 / k3) * jnp.rad2deg(d_alpha_dot) + (inv_t / k3) * (P.k2 * jnp.rad2deg(e[1]) - e[6])
    flap = (inv_t / k6) * (e[6] - e[7])
    return cmd, flap


def _complete_eigenvalues(aero, P, lef_s, inv_t, x, u, C_T):
    """Eigenvalues of the complete model at x (10,) with C_T fixed, real LEF times."""
    jac = jax.jacfwd(lambda y: rhs(aero, static_lef(P), y, u, C_T))(x)
    cmd, flap = _lef_rows(P, lef_s, inv_t, jac[1])
    return jnp.linalg.eigvals(jac.at[6].set(cmd).at[7].set(flap))


def _eigenvalues9(z, lam, c: _Ctx9):
    P, sigma, u = _groups9(c, lam)
    x = jnp.concatenate([jnp.ones(1), z])
    C_T = rhs_speed_balanced(c.aero, static_lef(P), x, u)[1]
    return _complete_eigenvalues(c.aero, P, c.lef_s, c.inv_t1 * sigma, x, u, C_T)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class _CtxT:
    """Traced data of the thrust problem: groups at V_ref, C_T = lam · CT_per_lam."""

    aero: AeroModel
    P_ref: NondimParams
    lef_s: jax.Array
    inv_t_ref: jax.Array
    u_deg: jax.Array
    CT_per_lam: jax.Array


def _residualT(x, lam, c: _CtxT):
    u = Controls(c.u_deg[0], c.u_deg[1], c.u_deg[2])
    return rhs(c.aero, static_lef(c.P_ref), x, u, lam * c.CT_per_lam)


def _eigenvaluesT(x, lam, c: _CtxT):
    """In units of t̂ at the point's own speed v V_ref: the V_ref ones divided by v."""
    u = Controls(c.u_deg[0], c.u_deg[1], c.u_deg[2])
    ev = _complete_eigenvalues(c.aero, c.P_ref, c.lef_s, c.inv_t_ref, x, u, lam * c.CT_per_lam)
    return ev / x[0]


_thrust_coefficient9_jit = jax.jit(_thrust_coefficient9)


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class EquilibriumSpecialPoint:
    """A special point of an aircraft branch in physical terms (state at its own V_e, v = 1).

    ``kind``: start, end, bound, fold, hopf, branch_point (from the core) or thrust_fold.
    Interval kinds lie between points ``index`` and ``index + 1``.
    """

    kind: str
    index: int
    parameter: float
    C_W: float
    V_e_mps: float
    T_N: float
    C_T: float
    state: np.ndarray
    status: str
    residual: float
    detail: dict = field(default_factory=dict)


@dataclass(frozen=True)
class EquilibriumBranch:
    """One continued branch: the core :class:`Branch` (in lam, see ``PARAMETER_LAM``) and columns.

    ``state`` (N, 10) is (v = 1, α rad, β rad, p̂, q̂, r̂, δ_lc deg, δ_l deg, θ rad, φ rad) at
    each point's own V_e; ``controls_deg`` (N, 3); ``parameter_value`` in
    ``PARAMETER_UNITS[parameter]``; eigenvalues and stability are ``branch.eigenvalues``,
    ``branch.n_unstable``, ``branch.stable``. ``T_max_N`` is the aircraft's maximum thrust
    (the feasible window is relative to it). ``gamma_rad`` is the flight-path angle (> 0
    climbing: an ascending helix). ``reference_speed_mps`` is V_ref of a thrust
    continuation (NaN otherwise).
    """

    label: str
    seed_index: int
    parameter: str
    branch: Branch
    parameter_value: np.ndarray
    state: np.ndarray
    controls_deg: np.ndarray
    C_W: np.ndarray
    C_T: np.ndarray
    T_N: np.ndarray
    V_e_mps: np.ndarray
    gamma_rad: np.ndarray
    feasible: np.ndarray
    special: tuple[EquilibriumSpecialPoint, ...]
    end_reason: str
    T_max_N: float
    reference_speed_mps: float = math.nan

    def __len__(self) -> int:
        return len(self.branch)

    @property
    def eigenvalues(self) -> np.ndarray:
        """(N, 10) complete-model eigenvalues, units of t̂ = t·2V_e/c̄."""
        return self.branch.eigenvalues

    @property
    def stable(self) -> np.ndarray:
        return self.branch.stable

    def special_of(self, kind: str) -> tuple[EquilibriumSpecialPoint, ...]:
        return tuple(p for p in self.special if p.kind == kind)


# ------------------------------------------------------------------ host side
@dataclass(frozen=True)
class EquilibriumProblem:
    """Static data of one (aero, aircraft). The jitted kernels are module functions, shared."""

    aero: AeroModel
    aircraft: Aircraft
    P1: NondimParams        # groups at C_W = 1
    V1_mps: float           # V_e at C_W = 1

    @property
    def weight_N(self) -> float:
        return self.aircraft.weight_N

    def speed_mps(self, C_W: float) -> float:
        return math.inf if C_W == 0 else self.V1_mps / math.sqrt(C_W)

    def thrust_N(self, C_T: float, C_W: float) -> float:
        """T = m g C_T / C_W; at C_W = 0 its limit sign(C_T)·∞ (NaN when C_T = 0)."""
        if C_W == 0:
            return math.copysign(math.inf, C_T) if C_T != 0 else math.nan
        return self.weight_N * C_T / C_W

    def lef_s(self) -> jax.Array:
        ac = self.aircraft
        return jnp.array([ac.lef_k1_s, ac.lef_k3_s, ac.lef_k6_s])


def make_problem(aero: AeroModel, aircraft: Aircraft) -> EquilibriumProblem:
    """The static data of the continuation for one aerodynamic model and aircraft."""
    return EquilibriumProblem(aero, aircraft, aircraft.nondim(1.0),
                              float(aircraft.speed_from_CW(1.0)))


def zero_gravity_state(aircraft: Aircraft, y7, flip: bool = False) -> np.ndarray:
    """(v = 1, y7, θ, φ) from a zero-gravity equilibrium y7 = (α, β, p̂, q̂, r̂, δ_lc, δ_l).

    (θ, φ) make Eqs. (8) vanish (ω along the vertical), :func:`vertical_axis_attitude`.
    """
    y7 = np.asarray(y7, dtype=float)
    theta, phi = vertical_axis_attitude(aircraft.b_m / aircraft.cbar_m, *y7[2:5], flip=flip)
    return np.concatenate([[1.0], y7, [float(theta), float(phi)]])


def flight_path_rad(state) -> np.ndarray:
    """γ = asin(−g_b · e_V) of states (..., 10): the climb angle of the velocity (rad)."""
    x = np.asarray(state, dtype=float)
    a, b, th, ph = x[..., 1], x[..., 2], x[..., 8], x[..., 9]
    down = (-np.sin(th) * np.cos(a) * np.cos(b) + np.cos(th) * np.sin(ph) * np.sin(b)
            + np.cos(th) * np.cos(ph) * np.sin(a) * np.cos(b))
    return -np.arcsin(np.clip(down, -1.0, 1.0))


def _f64(value) -> jax.Array:
    return jnp.asarray(value, dtype=jnp.float64)


def _feasibility(settings: EquilibriumContinuationSettings, T_max_N: float):
    lo_T, hi_T = settings.T_min_frac * T_max_N, settings.T_max_frac * T_max_N

    def feasible(V_e: float, T: float) -> bool:
        return bool(settings.V_min_mps <= V_e <= settings.V_max_mps and lo_T <= T <= hi_T)

    def why_not(V_e: float, T: float) -> str:
        return (f"left the feasible set at V_e = {V_e:.6g} m/s, T = {T:.6g} N "
                f"(V_e in [{settings.V_min_mps:g}, {settings.V_max_mps:g}] m/s, "
                f"T in [{lo_T:.6g}, {hi_T:.6g}] N)")
    return feasible, why_not


def _stop_fn(settings, T_max_N, describe, entered: bool):
    """Host-side stop: the first point outside the feasible set after one inside it."""
    feasible, why_not = _feasibility(settings, T_max_N)
    seen = [entered]

    def stop(x, lam):
        d = describe(x, lam)
        ok = feasible(d["V_e_mps"], d["T_N"])
        if seen[0] and not ok and settings.stop_on_leaving:
            return why_not(d["V_e_mps"], d["T_N"])
        seen[0] = seen[0] or ok
        return None
    return stop


# ------------------------------------------------------------------ formulations
@dataclass(frozen=True)
class _Formulation:
    """One parameter's unknowns, kernels, start, lam bounds and host-side columns."""

    f: object
    eig_fn: object
    ctx: object
    x_scale: np.ndarray
    x0: np.ndarray
    lam0: float
    lam_min: float
    lam_max: float
    lam_max_note: str
    describe: object            # (x, lam) -> dict of the columns of one point
    kind: str                   # "C_W", "control" or "thrust"
    reference_speed_mps: float = math.nan


def _ctx9(pb: EquilibriumProblem, u, u_dir, weight: float, sigma_fixed: float) -> _Ctx9:
    return _Ctx9(pb.aero, pb.P1, pb.lef_s(), _f64(pb.aircraft.cbar_m / (2 * pb.V1_mps)),
                 _f64(u), _f64(u_dir), _f64(weight), _f64(sigma_fixed))


def _thrust_at(pb: EquilibriumProblem, state, C_W: float, u_deg) -> float:
    """T (N) that holds v̇ = 0 at the state (10,), v = 1, at C_W > 0."""
    ctx = _ctx9(pb, u_deg, np.zeros(3), 0.0, math.sqrt(C_W))
    C_T = float(_thrust_coefficient9_jit(_f64(state[1:]), _f64(0.0), ctx))
    return pb.thrust_N(C_T, C_W)


def _formulation9(pb: EquilibriumProblem, state, C_W: float, u_deg, s) -> _Formulation:
    """C_W (lam = √C_W) or a control (lam = deg / 10, C_W fixed): z = state[1:], v = 1."""
    u = np.array(u_deg, dtype=float)
    u_dir = np.zeros(3)
    if s.parameter == "C_W":
        weight, sigma_fixed, lam0 = 1.0, 0.0, math.sqrt(C_W)
        sigma_v = pb.V1_mps / s.V_min_mps
        lam_min, lam_max = math.sqrt(s.param_min), min(math.sqrt(s.param_max), sigma_v)
        note = f"V_e = V_min = {s.V_min_mps:g} m/s" if sigma_v < math.sqrt(s.param_max) else ""
    else:
        i = ("da_deg", "de_deg", "dr_deg").index(s.parameter)
        weight, sigma_fixed, lam0 = 0.0, math.sqrt(C_W), float(u[i]) / CONTROL_LAM_DEG
        u[i], u_dir[i] = 0.0, CONTROL_LAM_DEG
        lam_min, lam_max = s.param_min / CONTROL_LAM_DEG, s.param_max / CONTROL_LAM_DEG
        note = ""
    ctx = _ctx9(pb, u, u_dir, weight, sigma_fixed)

    def describe(z, lam):
        C_T = float(_thrust_coefficient9_jit(_f64(z), _f64(lam), ctx))
        C_W_pt = (weight * lam + (1 - weight) * sigma_fixed) ** 2
        param = lam**2 if weight else lam * CONTROL_LAM_DEG
        return dict(parameter=param, state=np.concatenate([[1.0], z]),
                    controls=u + lam * u_dir, C_W=C_W_pt, C_T=C_T,
                    T_N=pb.thrust_N(C_T, C_W_pt), V_e_mps=pb.speed_mps(C_W_pt))
    return _Formulation(_residual9, _eigenvalues9, ctx, Z_SCALE, np.asarray(state[1:], float),
                        lam0, lam_min, lam_max, note, describe,
                        "C_W" if s.parameter == "C_W" else "control")


def _formulation_thrust(pb: EquilibriumProblem, state, C_W: float, u_deg, s) -> _Formulation:
    """lam = T / T_max, x = (v, α, …, φ) nondimensional with V_ref (module docstring)."""
    if not C_W > 0:
        raise ValueError(f"C_W = {C_W!r}: a thrust continuation needs a start with C_W > 0")
    ac, T_max = pb.aircraft, pb.aircraft.T_max_N
    T0 = _thrust_at(pb, state, C_W, u_deg)
    V_e = pb.speed_mps(C_W)
    V_ref = s.reference_speed_mps or V_e
    ratio = V_e / V_ref
    x0 = np.array(state, dtype=float)
    x0[0] *= ratio
    x0[3:6] *= ratio
    C_W_ref = float(ac.CW_from_speed(V_ref))
    CT_per_lam = T_max * C_W_ref / ac.weight_N           # T_max / (½ρV_ref²S)
    ctx = _CtxT(pb.aero, ac.nondim(C_W_ref), pb.lef_s(), _f64(ac.cbar_m / (2 * V_ref)),
                _f64(u_deg), _f64(CT_per_lam))
    u = np.asarray(u_deg, dtype=float)

    def describe(x, lam):
        v = float(x[0])
        own = np.concatenate([[1.0], x[1:3], np.asarray(x[3:6]) / v, x[6:]])
        return dict(parameter=lam * T_max, state=own, controls=u, C_W=C_W_ref / v**2,
                    C_T=CT_per_lam * lam / v**2, T_N=lam * T_max, V_e_mps=v * V_ref)
    return _Formulation(_residualT, _eigenvaluesT, ctx, X_SCALE, x0, T0 / T_max,
                        s.param_min / T_max, s.param_max / T_max, "", describe, "thrust", V_ref)


# ------------------------------------------------------------------ running
_INTERVAL = ("fold", "hopf", "branch_point", "thrust_fold")


def _physical_special(form: _Formulation, p) -> EquilibriumSpecialPoint:
    d = form.describe(np.asarray(p.x), float(p.lam))
    return EquilibriumSpecialPoint(p.kind, int(p.index), float(d["parameter"]), float(d["C_W"]),
                                   float(d["V_e_mps"]), float(d["T_N"]), float(d["C_T"]),
                                   d["state"], p.status, float(p.residual), dict(p.detail))


def _thrust_folds(form: _Formulation, b: Branch, cfg: ContinuationSettings):
    """Real eigenvalues of the complete model through 0 between points (estimates, linear)."""
    out = []
    for i in range(len(b) - 1):
        _, real_pairs = eigen_crossings(b.eigenvalues[i], b.eigenvalues[i + 1],
                                        cfg.unstable_tol, cfg.imag_tol)
        for mu_a, mu_b in real_pairs:
            t = float(mu_a.real / (mu_a.real - mu_b.real))
            x = (1 - t) * b.x[i] + t * b.x[i + 1]
            lam = (1 - t) * b.lam[i] + t * b.lam[i + 1]
            d = form.describe(x, lam)
            out.append(EquilibriumSpecialPoint(
                "thrust_fold", i, float(d["parameter"]), float(d["C_W"]), float(d["V_e_mps"]),
                float(d["T_N"]), float(d["C_T"]), d["state"], "not located", math.nan,
                {"s": t * float(b.ds[i + 1]), "eig_a": float(mu_a.real),
                 "eig_b": float(mu_b.real)}))
    return out


def _neutral_zero_gravity_crossings(b: Branch, special: list, cfg: ContinuationSettings) -> list:
    """Drop crossings next to a C_W = 0 end by that end's eigenvalues on the imaginary axis.

    At C_W = 0 the attitude pair ±i|ω̂| (precession about the vertical, no gravity) is exactly
    neutral; at C_W > 0 it moves left or right at once. The core sees that as a Hopf point on
    the first (or last) interval; it is the singular end of the branch, not a bifurcation,
    so it is recorded on the end point instead (``detail["neutral_omega"]``).
    """
    ends = [(0, 0, 0)] if b.lam[0] == 0.0 else []
    if len(b) > 1 and b.lam[-1] == 0.0:
        ends.append((len(b) - 1, len(b) - 2, len(b) - 1))
    for point, interval, index in ends:
        ev = b.eigenvalues[point]
        neutral = ev[(np.abs(ev.real) <= cfg.unstable_tol) & (ev.imag > cfg.imag_tol)].imag
        if not neutral.size:
            continue

        def is_neutral(p) -> bool:
            omega = p.detail.get("omega")
            return (p.kind == "hopf" and p.index == interval and omega is not None
                    and np.min(np.abs(neutral - omega)) <= 0.05 * omega)
        kept = [p for p in special if not is_neutral(p)]
        if len(kept) < len(special):
            mark = {"neutral_omega": float(neutral.max())}
            special = [dataclasses.replace(p, detail={**p.detail, **mark})
                       if p.kind in ("start", "end", "bound") and p.index == index else p
                       for p in kept]
    return special


def _order(p: EquilibriumSpecialPoint) -> tuple:
    return (p.index + (0.5 if p.kind in _INTERVAL else 0.0), p.detail.get("s", 0.0))


def _run(pb: EquilibriumProblem, form: _Formulation, s: EquilibriumContinuationSettings,
         label: str, seed_index: int) -> EquilibriumBranch:
    core = dataclasses.replace(
        s.arclength, lam_min=form.lam_min, lam_max=form.lam_max,
        detect_branch_points=s.arclength.detect_branch_points and form.kind == "thrust")
    if not form.lam_min <= form.lam0 <= form.lam_max:
        raise ValueError(f"start {s.parameter} = {form.describe(form.x0, form.lam0)['parameter']!r}"
                         f" outside its bounds [{s.param_min!r}, {s.param_max!r}] "
                         f"(or beyond V_e = V_min)")
    d0 = form.describe(form.x0, form.lam0)
    feasible, _ = _feasibility(s, pb.aircraft.T_max_N)
    stop = _stop_fn(s, pb.aircraft.T_max_N, form.describe, feasible(d0["V_e_mps"], d0["T_N"]))
    b = continue_branch(form.f, form.x0, form.lam0, core, args=(form.ctx,), eig_fn=form.eig_fn,
                        stop_fn=stop, x_scale=form.x_scale)
    rows = [form.describe(x, lam) for x, lam in zip(b.x, b.lam)]
    col = lambda key, shape=(): np.array([r[key] for r in rows], dtype=float).reshape(-1, *shape)
    special = [_physical_special(form, p) for p in b.special]
    if form.kind == "C_W" and len(b):
        special = _neutral_zero_gravity_crossings(b, special, core)
    if form.kind != "thrust" and s.arclength.detect_branch_points:
        special += _thrust_folds(form, b, core)
    reason = b.end_reason
    if b.end_status == EndStatus.LAM_MAX and form.lam_max_note:
        reason += f" ({form.lam_max_note})"
    V_e, T, state = col("V_e_mps"), col("T_N"), col("state", (10,))
    return EquilibriumBranch(
        label=label, seed_index=int(seed_index), parameter=s.parameter, branch=b,
        parameter_value=col("parameter"), state=state,
        controls_deg=col("controls", (3,)), C_W=col("C_W"), C_T=col("C_T"), T_N=T, V_e_mps=V_e,
        gamma_rad=flight_path_rad(state),
        feasible=np.array([feasible(v, t) for v, t in zip(V_e, T)], dtype=bool),
        special=tuple(sorted(special, key=_order)), end_reason=reason,
        T_max_N=pb.aircraft.T_max_N, reference_speed_mps=form.reference_speed_mps)


def continue_equilibrium(problem: EquilibriumProblem, state, C_W: float, u_deg,
                         settings: EquilibriumContinuationSettings, *, label: str = "",
                         seed_index: int = -1) -> EquilibriumBranch:
    """Continue the equilibrium ``state`` (10,) at ``C_W`` and controls ``u_deg`` (3,) in
    ``settings.parameter``.

    ``state`` = (v = 1, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) at its own V_e (an approximate
    equilibrium: it is corrected at the start value of the parameter first).
    """
    if settings.parameter == "thrust_N":
        form = _formulation_thrust(problem, state, C_W, u_deg, settings)
    else:
        form = _formulation9(problem, np.asarray(state, float), C_W, u_deg, settings)
    return _run(problem, form, settings, label, seed_index)


def continue_from_zero_gravity(problem: EquilibriumProblem, y7, u_deg,
                               settings: EquilibriumContinuationSettings, *, flip: bool = False,
                               label: str = "", seed_index: int = -1) -> EquilibriumBranch:
    """The paper's continuation in C_W from a zero-gravity equilibrium y7 at C_W = 0 exactly."""
    if settings.parameter != "C_W":
        raise ValueError(f"parameter = {settings.parameter!r}: the zero-gravity start is a C_W "
                         f"continuation")
    state = zero_gravity_state(problem.aircraft, y7, flip)
    return continue_equilibrium(problem, state, 0.0, u_deg, settings, label=label,
                                seed_index=seed_index)


def continue_seeds(problem: EquilibriumProblem, y7s, controls_deg,
                   settings: EquilibriumContinuationSettings,
                   flips: tuple[bool, ...] = (False, True), labels=None,
                   cases=None) -> list[EquilibriumBranch]:
    """C_W branches from the zero-gravity equilibria y7s (N, 7) at controls (N, 3), both attitudes.

    Labels follow :mod:`eqscan.scan.labels`, as in the files the CLI writes: ``labels``
    (N,) are the seeds' equilibrium labels (for a scan: ``eq["label"]``; default: letters
    in seed order), ``cases`` (N,) their control index when the scan has several (prefix
    ``c<case>-``). ``seed_index`` is the seed's row. For a scan result: ``y7s = eq["y"]``,
    ``controls_deg = controls[eq["control_index"]]``.
    """
    y7s = np.atleast_2d(np.asarray(y7s, dtype=float))
    n = y7s.shape[0]
    u = np.broadcast_to(np.asarray(controls_deg, dtype=float), (n, 3))
    labels = [letters(k) for k in range(n)] if labels is None else list(labels)
    cases = [None] * n if cases is None else list(cases)
    return [continue_from_zero_gravity(problem, y, uk, settings, flip=flip,
                                       label=branch_label(lab, flip, case), seed_index=k)
            for k, (y, uk, lab, case) in enumerate(zip(y7s, u, labels, cases))
            for flip in flips]
