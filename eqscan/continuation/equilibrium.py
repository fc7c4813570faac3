"""Continuation of the F-16 equilibria in any parameter, on the general core :func:`continue_branch`.

Every parameter lives in the traced vector θ of :mod:`eqscan.continuation.aircraft_parameters`
(aircraft fields, controls, thrust, 1/V_e); a continuation moves along θ₀ + lam·dθ, so one
compilation per *family* serves every parameter, start and value. Two families:

**Speed family** (C_W, V_e, or a control/aircraft setting with ``hold = "speed"``). Unknowns
z = (α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) (rad, 1, deg, rad), v = 1, C_T eliminated through
v̇ = 0 with gravity included; the residual is rows 1..9 of
:func:`eqscan.model.eom.rhs_speed_balanced` with the groups of θ at √C_W = σ, i.e.
Eqs. (2)–(8) with h = 4H σ / (b² √(2ρSmg)). σ = lam for C_W (see below), σ = V₁/V_e with
V_e = 20 m/s · lam for V_e, otherwise σ = V₁/V_e at the start's fixed V_e (V₁ = √(2mg/(ρS)):
a mass or density change at fixed speed changes C_W). The thrust needed follows.

Because h ∝ √C_W, ∂f/∂C_W is infinite at C_W = 0 and the branch leaves it with
dz/dC_W ~ C_W^(-1/2). The C_W continuation variable is therefore ``lam = σ = √C_W`` (f is
smooth in σ); columns and special points report C_W = σ². For σ > 0 folds in σ and in C_W
coincide. The paper's C_W branch starts at C_W = 0 exactly, from a zero-gravity equilibrium
with the attitude of :func:`eqscan.model.eom.vertical_axis_attitude` (or its flip).

**Thrust family** (the thrust, or a control/aircraft setting with ``hold = "thrust"``): the
speed is free. Unknowns x = (v, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) of the complete model made
nondimensional with a reference speed V_ref (C_W,ref = mg/(½ρV_ref²S), h and k̂ at V_ref),
residual ``eom.rhs(groups(θ, V_ref), x, C_T = T/(½ρV_ref²S))``.

Every point is reported at its own speed V_e (v = 1): state (N, 10), C_W, C_T = T/(½ρV_e²S),
T = m g C_T / C_W (N; at C_W = 0 the limit, ±inf, or NaN when C_T = 0), V_e = √(mg/(½ρSC_W))
(+inf at C_W = 0), |ω| (rad/s). Eigenvalues are those of the complete 10th-order model,
Eqs. (1)–(8), linearised at fixed C_T with the real LEF times k̂ = k·2V_e/c̄, in units of
t̂ = t·2V_e/c̄ and in 1/s (NaN at V_e = ∞). The Eq. (7) rows are linearised in the rate form
k̂1/k̂3 = k1/k3, 1/k̂ = c̄/(2V_e k), which is the same for C_W > 0 and has the finite limit
(frozen flap) at C_W = 0.

A zero eigenvalue of that model on a speed-family branch is a fold in *thrust* (the
physical curve of equilibria turns in T), not a singularity of the continuation system, so
the core's branch-point test (which assumes eigenvalues of ∂f/∂z) is switched off there;
such crossings are reported as ``thrust_fold`` between points, "not located" (state and
parameter interpolated linearly on Re μ; detail: Re μ at both ends). On thrust-family
branches they are the core's folds and branch points. Hopf points are those of the
complete model, located by the core.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._settings import ConfigError, check_settings, setting
from eqscan._traced import jit_of, persistent_jit
from eqscan.continuation.aircraft_parameters import (CONTROLS, PARAMETERS, THETA_INDEX,
                                                     V_E_SCALE_MPS, ParameterSpec, air,
                                                     check_range, controls_of, parameter_spec,
                                                     static_groups, theta_vector)
from eqscan.continuation.arclength import continue_branch
from eqscan.continuation.branch import INTERVAL_KINDS, Branch, EndStatus
from eqscan.continuation.settings import ContinuationSettings
from eqscan.continuation.special import eigen_crossings
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft, NondimParams
from eqscan.model.eom import Controls, rhs, rhs_speed_balanced, static_lef, vertical_axis_attitude
from eqscan.scan.labels import branch_label, letters

START_KINDS = ("scan", "multistart", "branch", "state")
HOLDS = ("speed", "thrust")
#: Scales of z = (α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) in the arclength norm.
Z_SCALE = np.array([0.1, 0.1, 0.01, 0.01, 0.01, 10.0, 10.0, 0.5, 0.5])
X_SCALE = np.concatenate([[0.1], Z_SCALE])   # thrust family: v first
_THRUST, _INV_V = THETA_INDEX["thrust_N"], THETA_INDEX["inv_V_spm"]


def _default_core() -> ContinuationSettings:
    return ContinuationSettings(ds=0.02, ds_max=0.05, newton_tol=1e-11, max_steps=400)


@dataclass(frozen=True)
class EquilibriumContinuationSettings:
    """Continuation of the aircraft's equilibria in one parameter (see the module docstring).

    The lam bounds of ``continuation`` are replaced by those derived here: the parameter
    bounds ``param_min``/``param_max`` in the parameter's units (unset: the parameter's
    default range, :func:`parameter_spec`) and, for C_W, V_e ≥ V_min as a bound on √C_W. A
    point is *feasible* when V_min ≤ V_e ≤ V_max and T_min ≤ T ≤ T_max (T window as
    fractions of ``Aircraft.T_max_N``). With ``stop_on_leaving`` the branch ends at the first
    point that leaves the feasible set after having been in it (a C_W branch starts at
    V_e = ∞, T = ±∞). The ``start*`` keys say where the study takes the start equilibria
    from (:mod:`eqscan.continuation.f16_starts`); ``runs`` lists further continuations, each
    a table of these same keys.
    """

    parameter: str = setting("C_W", choices=PARAMETERS, doc="continuation parameter")
    param_min: float | None = setting(None, doc="lower bound of the parameter (its units); "
                                                "none: the parameter's default range")
    param_max: float | None = setting(None, doc="upper bound of the parameter (its units)")
    hold: str = setting("speed", choices=HOLDS,
                        doc="a control or aircraft parameter at fixed speed or at fixed thrust")
    both_directions: bool = setting(True, doc="continue both ways from the start")
    V_min_mps: float = setting(60.0, lo=1.0, unit="m/s", doc="lowest speed (C_W: a bound)")
    V_max_mps: float = setting(204.0, lo=1.0, unit="m/s", doc="highest feasible speed (M 0.6)")
    T_min_frac: float = setting(0.0, lo=-10.0, hi=10.0, doc="lowest feasible T / T_max")
    T_max_frac: float = setting(1.0, lo=-10.0, hi=10.0, doc="highest feasible T / T_max")
    stop_on_leaving: bool = setting(True, doc="end when the branch leaves the feasible set")
    reference_speed_mps: float = setting(0.0, lo=0.0, unit="m/s",
                                         doc="thrust family: V_ref (0: the start's V_e)")
    start: str = setting("scan", choices=START_KINDS, doc="where the start equilibria come from")
    start_V_e_mps: float = setting(0.0, lo=0.0, unit="m/s",
                                   doc="scan: complete model at this V_e (0: at start_thrust_frac);"
                                       " state: the state's V_e")
    start_thrust_frac: float = setting(0.2, lo=-10.0, hi=10.0,
                                       doc="scan (start_V_e_mps = 0): at T = this x T_max")
    start_file: str = setting("", doc="multistart/branch/state: file ('': this run's results)")
    start_label: str = setting("", doc="branch: its label; scan: one seed ('': every seed)")
    start_point: int = setting(-1, doc="branch: point index (negative: from the end)")
    start_cluster: int = setting(-1, lo=-1, doc="multistart: cluster index (-1: every one)")
    start_state: tuple[float, ...] = setting((), doc="state: (v=1, alpha, beta rad, p, q, r hat, "
                                                     "lef_cmd, lef deg, theta, phi rad); 8 "
                                                     "values: without the flap (at equilibrium)")
    start_residual_max: float = setting(1e-6, lo=0.0, doc="max |f| of a start (else an error)")
    name: str = setting("", doc="label prefix of the branches (default: the parameter)")
    arclength: ContinuationSettings = field(default_factory=_default_core)
    runs: tuple[EquilibriumContinuationSettings, ...] = setting(
        (), doc="further continuations ([[continuation.runs]] tables of these keys)")

    def __post_init__(self) -> None:
        check_settings(self, "continuation.")
        lo, hi = self.param_min, self.param_max
        if lo is not None and hi is not None and not lo < hi:
            raise ConfigError(f"continuation.param_min = {lo!r}: must be below "
                              f"param_max = {hi!r}")
        if self.parameter == "C_W" and lo is not None and lo < 0:
            raise ConfigError(f"continuation.param_min = {lo!r}: C_W must be >= 0")
        check_range(self.parameter, lo, hi, "continuation")
        if not self.V_min_mps < self.V_max_mps:
            raise ConfigError(f"continuation.V_min_mps = {self.V_min_mps!r}: must be below "
                              f"V_max_mps = {self.V_max_mps!r}")
        if not self.T_min_frac < self.T_max_frac:
            raise ConfigError(f"continuation.T_min_frac = {self.T_min_frac!r}: must be below "
                              f"T_max_frac = {self.T_max_frac!r}")
        self._check_start()
        if any(r.runs for r in self.runs):
            raise ConfigError("continuation.runs: a run cannot hold runs of its own")

    def _check_start(self) -> None:
        if len(self.start_state) not in (0, 8, 10):
            raise ConfigError(f"continuation.start_state = {list(self.start_state)!r}: expected "
                              f"10 values (or 8 without the flap), got {len(self.start_state)}")
        if self.start == "state" and not self.start_file and not (
                self.start_state and self.start_V_e_mps > 0):
            raise ConfigError("continuation.start = 'state': give start_state and start_V_e_mps "
                              "> 0, or start_file")
        if self.start == "branch" and not self.start_label:
            raise ConfigError("continuation.start = 'branch': start_label (the branch) is empty")
        if self.parameter == "C_W" and self.start == "scan" and self.hold != "speed":
            raise ConfigError("continuation.hold = 'thrust': C_W is a speed parameter")

    def spec(self, aircraft: Aircraft) -> ParameterSpec:
        return parameter_spec(self.parameter, aircraft)

    def range(self, aircraft: Aircraft) -> tuple[float, float]:
        """(param_min, param_max) with unset ends from the parameter's default range."""
        lo, hi = self.spec(aircraft).default_range
        lo = lo if self.param_min is None else self.param_min
        hi = hi if self.param_max is None else self.param_max
        if not lo < hi:
            raise ConfigError(f"continuation.param_min/param_max: the range of {self.parameter} "
                              f"resolves to [{lo!r}, {hi!r}]; set both ends")
        return lo, hi

    @property
    def is_paper_stage(self) -> bool:
        """The paper's C_W continuation from the zero-gravity seeds of the scan."""
        return self.parameter == "C_W" and self.start == "scan"


# ------------------------------------------------------------------ jitted model functions
@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class _Ctx:
    """Traced data: θ = θ₀ + lam·dθ and the family's switches (0./1.).

    ``cw_mode``: lam = √C_W; ``v_mode``: lam = V_e / 20 m/s; else (speed family) V_e is
    1/θ[inv_V]. ``isa``: density from ISA at θ[altitude_m]. ``V_ref_mps``: thrust family.
    """

    aero: AeroModel
    theta0: jax.Array
    dtheta: jax.Array
    isa: jax.Array
    cw_mode: jax.Array
    v_mode: jax.Array
    V_ref_mps: jax.Array


def _sigma(lam, theta, c: _Ctx, V1, xp):
    """√C_W of the speed family (module docstring); ``xp`` is numpy or jax.numpy."""
    by_speed = V1 / xp.where(c.v_mode > 0, lam * V_E_SCALE_MPS, 1.0)
    return xp.where(c.cw_mode > 0, lam, xp.where(c.v_mode > 0, by_speed, V1 * theta[_INV_V]))


def _speed_point(lam, c: _Ctx):
    theta = c.theta0 + lam * c.dtheta
    V1 = air(theta, c.isa)[3]
    P, inv_t, lef_s = static_groups(theta, _sigma(lam, theta, c, V1, jnp), c.isa)
    return P, inv_t, lef_s, Controls(*controls_of(theta))


def _residual_speed(z, lam, c: _Ctx):
    """Rows 1..9 of the speed-balanced complete model at v = 1 (module docstring)."""
    P, _, _, u = _speed_point(lam, c)
    return rhs_speed_balanced(c.aero, P, jnp.concatenate([jnp.ones(1), z]), u)[0][1:]


def _thrust_coefficient_speed(z, lam, c: _Ctx):
    P, _, _, u = _speed_point(lam, c)
    return rhs_speed_balanced(c.aero, P, jnp.concatenate([jnp.ones(1), z]), u)[1]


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


def _eigenvalues_speed(z, lam, c: _Ctx):
    P, inv_t, lef_s, u = _speed_point(lam, c)
    x = jnp.concatenate([jnp.ones(1), z])
    C_T = rhs_speed_balanced(c.aero, P, x, u)[1]
    return _complete_eigenvalues(c.aero, P, lef_s, inv_t, x, u, C_T)


def _thrust_point(lam, c: _Ctx):
    """Groups at V_ref and C_T = T / (½ρV_ref²S) of the thrust family."""
    theta = c.theta0 + lam * c.dtheta
    rho, S, _, V1 = air(theta, c.isa)
    P, inv_t, lef_s = static_groups(theta, V1 / c.V_ref_mps, c.isa)
    C_T = theta[_THRUST] / (0.5 * rho * c.V_ref_mps**2 * S)
    return P, inv_t, lef_s, Controls(*controls_of(theta)), C_T


def _residual_thrust(x, lam, c: _Ctx):
    P, _, _, u, C_T = _thrust_point(lam, c)
    return rhs(c.aero, P, x, u, C_T)


def _eigenvalues_thrust(x, lam, c: _Ctx):
    """In units of t̂ at the point's own speed v V_ref: the V_ref ones divided by v."""
    P, inv_t, lef_s, u, C_T = _thrust_point(lam, c)
    return _complete_eigenvalues(c.aero, P, lef_s, inv_t, x, u, C_T) / x[0]


_thrust_coefficient_jit = persistent_jit(_thrust_coefficient_speed,
                                         "continuation_thrust_coefficient", ())


def _max_residual(f, x, lam, c):
    return jnp.max(jnp.abs(f(x, lam, c)))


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
    """One continued branch: the core :class:`Branch` (in lam, see ``lam_definition``) and columns.

    ``state`` (N, 10) is (v = 1, α rad, β rad, p̂, q̂, r̂, δ_lc deg, δ_l deg, θ rad, φ rad) at
    each point's own V_e; ``controls_deg`` (N, 3); ``parameter_value`` in
    ``parameter_units``; eigenvalues and stability are ``branch.eigenvalues`` (1/t̂),
    ``eigenvalues_per_s`` (1/s), ``branch.n_unstable``, ``branch.stable``. ``T_max_N`` is
    the aircraft's maximum thrust (the feasible window is relative to it). ``gamma_rad`` is
    the flight-path angle (> 0 climbing: an ascending helix), ``omega_radps`` the rotation
    rate |ω|. ``reference_speed_mps`` is V_ref of a thrust-family continuation (NaN
    otherwise); ``hold`` what stayed fixed ("speed", "thrust"); ``start`` a description of
    the start equilibrium.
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
    parameter_units: str = "1"
    lam_definition: str = ""
    hold: str = "speed"
    start: str = ""
    omega_radps: np.ndarray | None = None
    eigenvalues_per_s: np.ndarray | None = None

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


@dataclass(frozen=True)
class EquilibriumStart:
    """An equilibrium to continue from: ``state`` (10,) at its own V_e (v = 1) at ``C_W``
    (0: zero gravity), controls ``u_deg`` (3,), and where it came from (``description``)."""

    state: np.ndarray
    C_W: float
    u_deg: np.ndarray
    description: str = ""
    label: str = ""
    seed_index: int = -1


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
        return _thrust_N(self.weight_N, C_T, C_W)


def _thrust_N(weight_N: float, C_T: float, C_W: float) -> float:
    if C_W == 0:
        return math.copysign(math.inf, C_T) if C_T != 0 else math.nan
    return weight_N * C_T / C_W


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
    ctx: _Ctx
    x_scale: np.ndarray
    x0: np.ndarray
    lam0: float
    lam_min: float
    lam_max: float
    lam_max_note: str
    describe: object            # (x, lam) -> dict of the columns of one point
    kind: str                   # "C_W", "speed" or "thrust"
    spec: ParameterSpec
    reference_speed_mps: float = math.nan


def _ctx(aero, theta0, dtheta, isa=0.0, cw=0.0, vm=0.0, V_ref=1.0) -> _Ctx:
    return _Ctx(aero, _f64(theta0), _f64(dtheta), _f64(isa), _f64(cw), _f64(vm), _f64(V_ref))


def _host(c: _Ctx) -> _Ctx:
    """The same context with numpy leaves (host-side columns, :func:`_sigma` with numpy)."""
    return dataclasses.replace(c, **{k: np.asarray(getattr(c, k)) for k in
                                     ("theta0", "dtheta", "isa", "cw_mode", "v_mode", "V_ref_mps")})


def _own_columns(theta, state, V_e: float) -> dict:
    """|ω| (rad/s) and 2V_e/c̄ (1/s per 1/t̂) of a state at its own speed V_e."""
    b, c = theta[THETA_INDEX["b_m"]], theta[THETA_INDEX["cbar_m"]]
    rates = np.array([state[3] / b, state[4] / c, state[5] / b])
    omega = 2 * V_e * float(np.linalg.norm(rates)) if math.isfinite(V_e) else (
        math.inf if np.any(rates) else 0.0)
    return {"omega_radps": omega, "per_s": 2 * V_e / c if math.isfinite(V_e) else math.nan}


def _remembered(describe):
    """``describe`` that computes each point once: the stop test and the branch's columns
    describe the same accepted points (keyed by lam and the bytes of x; in the speed
    family each is a kernel call, ≈ 1 ms)."""
    seen: dict[tuple, dict] = {}

    def remembered(x, lam):
        key = (float(lam), np.asarray(x, dtype=float).tobytes())
        if key not in seen:
            seen[key] = describe(x, lam)
        return seen[key]
    return remembered


def _speed_describe(c: _Ctx, spec: ParameterSpec):
    hc = _host(c)

    def describe(z, lam):
        theta = hc.theta0 + lam * hc.dtheta
        _, _, W, V1 = air(theta, hc.isa)
        sigma = float(_sigma(lam, theta, hc, V1, np))
        C_W = sigma**2
        V_e = math.inf if sigma == 0 else float(V1) / sigma
        C_T = float(_thrust_coefficient_jit(_f64(z), _f64(lam), c))
        state = np.concatenate([[1.0], z])
        return dict(parameter=spec.value(lam), state=state, controls=theta[[THETA_INDEX[n]
                    for n in CONTROLS]], C_W=C_W, C_T=C_T, T_N=_thrust_N(float(W), C_T, C_W),
                    V_e_mps=V_e, **_own_columns(theta, state, V_e))
    return describe


def _thrust_describe(c: _Ctx, spec: ParameterSpec):
    hc = _host(c)
    V_ref = float(hc.V_ref_mps)

    def describe(x, lam):
        theta = hc.theta0 + lam * hc.dtheta
        rho, S, _, V1 = air(theta, hc.isa)
        v = float(x[0])
        own = np.concatenate([[1.0], x[1:3], np.asarray(x[3:6]) / v, x[6:]])
        T = float(theta[_THRUST])
        return dict(parameter=spec.value(lam), state=own,
                    controls=theta[[THETA_INDEX[n] for n in CONTROLS]],
                    C_W=float((V1 / V_ref) ** 2) / v**2,
                    C_T=T / (0.5 * rho * V_ref**2 * S) / v**2, T_N=T, V_e_mps=v * V_ref,
                    **_own_columns(theta, own, v * V_ref))
    return describe


def _theta_start(pb: EquilibriumProblem, start: EquilibriumStart, spec: ParameterSpec):
    """θ₀, dθ, lam₀ and isa of the start; the parameter's own entry moves with lam."""
    theta0 = np.array(theta_vector(pb.aircraft, start.u_deg, 0.0, pb.speed_mps(start.C_W)))
    dtheta = np.zeros_like(theta0)
    isa = 0.0
    if spec.name == "altitude_m":
        if pb.aircraft.density_kgm3 > 0:
            raise ConfigError(f"continuation.parameter = 'altitude_m' needs aircraft."
                              f"density_kgm3 = 0 (ISA), got {pb.aircraft.density_kgm3!r}")
        isa = 1.0
    lam0 = spec.lam(start.C_W) if spec.name == "C_W" else math.nan
    if spec.name == "V_e_mps":
        lam0 = spec.lam(pb.speed_mps(start.C_W))
    if spec.name in THETA_INDEX:
        i = THETA_INDEX[spec.name]
        if spec.name == "thrust_N":
            theta0[i] = _start_thrust(pb, start)
        lam0, theta0[i], dtheta[i] = spec.lam(theta0[i]), 0.0, spec.lam_scale
    return theta0, dtheta, lam0, isa


def _start_thrust(pb: EquilibriumProblem, start: EquilibriumStart) -> float:
    """T (N) that holds v̇ = 0 at the start (speed family at dθ = 0)."""
    theta0 = theta_vector(pb.aircraft, start.u_deg, 0.0, pb.speed_mps(start.C_W))
    c = _ctx(pb.aero, theta0, np.zeros(len(theta0)))
    C_T = float(_thrust_coefficient_jit(_f64(start.state[1:]), _f64(0.0), c))
    return pb.thrust_N(C_T, start.C_W)


def _lam_bounds(pb, spec: ParameterSpec, s: EquilibriumContinuationSettings):
    lo, hi = s.range(pb.aircraft)
    lam_min, lam_max, note = spec.lam(lo), spec.lam(hi), ""
    if spec.name == "C_W":
        sigma_v = pb.V1_mps / s.V_min_mps
        if sigma_v < lam_max:
            lam_max, note = sigma_v, f"V_e = V_min = {s.V_min_mps:g} m/s"
    return lam_min, lam_max, note


def _is_thrust_family(spec: ParameterSpec, s: EquilibriumContinuationSettings) -> bool:
    return spec.kind == "thrust" or (spec.kind in ("control", "aircraft") and s.hold == "thrust")


def _formulation(pb: EquilibriumProblem, start: EquilibriumStart,
                 s: EquilibriumContinuationSettings) -> _Formulation:
    """The family, kernels, θ and start of ``s.parameter`` from ``start`` (module docstring)."""
    spec = s.spec(pb.aircraft)
    if _is_thrust_family(spec, s) and not start.C_W > 0:
        raise ConfigError(f"C_W = {start.C_W!r}: a continuation at fixed thrust needs a start "
                          f"with C_W > 0 (finite speed)")
    theta0, dtheta, lam0, isa = _theta_start(pb, start, spec)
    lam_min, lam_max, note = _lam_bounds(pb, spec, s)
    state = np.asarray(start.state, dtype=float)
    if not _is_thrust_family(spec, s):
        c = _ctx(pb.aero, theta0, dtheta, isa, float(spec.name == "C_W"),
                 float(spec.name == "V_e_mps"))
        return _Formulation(_residual_speed, _eigenvalues_speed, c, Z_SCALE, state[1:], lam0,
                            lam_min, lam_max, note, _remembered(_speed_describe(c, spec)),
                            "C_W" if spec.name == "C_W" else "speed", spec)
    if spec.name != "thrust_N":
        theta0[_THRUST] = _start_thrust(pb, start)
    V_e = pb.speed_mps(start.C_W)
    V_ref = s.reference_speed_mps or V_e
    x0 = state.copy()
    x0[0] *= V_e / V_ref
    x0[3:6] *= V_e / V_ref
    c = _ctx(pb.aero, theta0, dtheta, isa, V_ref=V_ref)
    return _Formulation(_residual_thrust, _eigenvalues_thrust, c, X_SCALE, x0, lam0, lam_min,
                        lam_max, "", _remembered(_thrust_describe(c, spec)), "thrust", spec,
                        V_ref)


def check_start(form: _Formulation, s: EquilibriumContinuationSettings, what: str) -> float:
    """max |f| at the start; a ConfigError naming it when above ``start_residual_max``."""
    r = float(jit_of(_max_residual, "continuation_max_residual", form.f)(
        _f64(form.x0), _f64(form.lam0), form.ctx))
    if not r <= s.start_residual_max:
        raise ConfigError(f"{what}: not an equilibrium, max |f| = {r:.3g} > "
                          f"continuation.start_residual_max = {s.start_residual_max:g} "
                          f"(at {s.parameter} = {form.spec.value(form.lam0):.6g})")
    if not form.lam_min <= form.lam0 <= form.lam_max:
        lo, hi = form.spec.value(form.lam_min), form.spec.value(form.lam_max)
        raise ConfigError(f"{what}: start {s.parameter} = {float(form.spec.value(form.lam0))!r}"
                          f" outside continuation.param_min/param_max = [{float(lo)!r}, "
                          f"{float(hi)!r}]"
                          + (f" ({form.lam_max_note})" if form.lam_max_note else ""))
    return r


def checked_formulation(problem: EquilibriumProblem, start: EquilibriumStart,
                        settings: EquilibriumContinuationSettings, what: str) -> _Formulation:
    """The formulation of ``settings.parameter`` at ``start``, after :func:`check_start`
    (cheap: one residual evaluation; call it to reject bad starts before long work)."""
    form = _formulation(problem, start, settings)
    check_start(form, settings, what)
    return form


# ------------------------------------------------------------------ running
_INTERVAL = (*INTERVAL_KINDS, "thrust_fold")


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


def _core_settings(form: _Formulation, s: EquilibriumContinuationSettings, direction: int):
    return dataclasses.replace(
        s.arclength, lam_min=form.lam_min, lam_max=form.lam_max, direction=direction,
        detect_branch_points=s.arclength.detect_branch_points and form.kind == "thrust")


def _march(pb, form: _Formulation, s: EquilibriumContinuationSettings, direction: int) -> Branch:
    """The core branch from the start in one direction (sign of dlam/ds)."""
    d0 = form.describe(form.x0, form.lam0)
    feasible, _ = _feasibility(s, pb.aircraft.T_max_N)
    stop = _stop_fn(s, pb.aircraft.T_max_N, form.describe, feasible(d0["V_e_mps"], d0["T_N"]))
    b = continue_branch(form.f, form.x0, form.lam0, _core_settings(form, s, direction),
                        args=(form.ctx,), eig_fn=form.eig_fn, stop_fn=stop, x_scale=form.x_scale)
    if b.end_status in (EndStatus.LAM_MIN, EndStatus.LAM_MAX):
        which = "param_min" if b.end_status == EndStatus.LAM_MIN else "param_max"
        b = dataclasses.replace(b, end_reason=f"reached {s.parameter} = "
                                              f"{form.spec.value(b.lam[-1]):.6g} ({which})")
    return b


def _join(back: Branch, fwd: Branch) -> Branch:
    """One branch from the far end of ``back`` through the common start to the end of ``fwd``.

    ``back`` is reversed (:meth:`Branch.reversed`); its former start (now its last point)
    is ``fwd``'s start, which keeps its "start" special point; its far end becomes "end"
    (or stays "bound"). ``end_status`` is the forward one; the reason names both.
    """
    rb, n = back.reversed(), len(back)
    cat = lambda a, b: np.concatenate([a, b[1:]])
    kept = [p for p in rb.special if not (p.kind == "end" and p.index == n - 1)]
    kept = [dataclasses.replace(p, kind="end") if p.kind == "start" else p for p in kept]
    shifted = [dataclasses.replace(p, index=p.index + n - 1) for p in fwd.special]
    columns = {k: cat(getattr(rb, k), getattr(fwd, k)) for k in
               ("lam", "x", "tangent", "ds", "newton_iters", "residual", "step_status",
                "n_unstable", "stable", "eigenvalues")}
    return Branch(**columns, special=tuple(kept + shifted), end_status=fwd.end_status,
                  end_reason=f"backward: {back.end_reason}; forward: {fwd.end_reason}")


def _directions(form: _Formulation, s: EquilibriumContinuationSettings) -> list[int]:
    """arclength.direction, then (both_directions) the other, unless the start is on its bound."""
    first = s.arclength.direction
    if not s.both_directions:
        return [first]
    leaves = {1: form.lam0 >= form.lam_max, -1: form.lam0 <= form.lam_min}
    return [d for d in (first, -first) if not leaves[d]] or [first]


def _assemble(pb, form: _Formulation, s: EquilibriumContinuationSettings, b: Branch,
              label: str, seed_index: int, start: str) -> EquilibriumBranch:
    """Physical columns and special points of the core branch ``b``."""
    core = _core_settings(form, s, 1)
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
    feasible, _ = _feasibility(s, pb.aircraft.T_max_N)
    return EquilibriumBranch(
        label=label, seed_index=int(seed_index), parameter=s.parameter, branch=b,
        parameter_value=col("parameter"), state=state,
        controls_deg=col("controls", (3,)), C_W=col("C_W"), C_T=col("C_T"), T_N=T, V_e_mps=V_e,
        gamma_rad=flight_path_rad(state),
        feasible=np.array([feasible(v, t) for v, t in zip(V_e, T)], dtype=bool),
        special=tuple(sorted(special, key=_order)), end_reason=reason,
        T_max_N=pb.aircraft.T_max_N, reference_speed_mps=form.reference_speed_mps,
        parameter_units=form.spec.units, lam_definition=form.spec.lam_definition,
        hold="thrust" if form.kind == "thrust" else "speed", start=start,
        omega_radps=col("omega_radps"),
        eigenvalues_per_s=b.eigenvalues * col("per_s")[:, None])


def continue_from(problem: EquilibriumProblem, start: EquilibriumStart,
                  settings: EquilibriumContinuationSettings, *, label: str = "",
                  seed_index: int | None = None) -> EquilibriumBranch:
    """Continue the equilibrium ``start`` in ``settings.parameter``, both ways when
    ``settings.both_directions`` (one branch through the start).

    The start is checked first (:func:`check_start`: a ConfigError when max |f| exceeds
    ``start_residual_max`` or its parameter value lies outside the range), then corrected by
    Newton at its parameter value and continued.
    """
    form = checked_formulation(problem, start, settings, start.description or label or "start")
    dirs = _directions(form, settings)
    b = _march(problem, form, settings, dirs[0])
    if len(dirs) == 2 and len(b):
        b = _join(_march(problem, form, settings, dirs[1]), b)
    return _assemble(problem, form, settings, b, label or start.label,
                     start.seed_index if seed_index is None else seed_index, start.description)


def continue_equilibrium(problem: EquilibriumProblem, state, C_W: float, u_deg,
                         settings: EquilibriumContinuationSettings, *, label: str = "",
                         seed_index: int = -1) -> EquilibriumBranch:
    """Continue the equilibrium ``state`` (10,) at ``C_W`` and controls ``u_deg`` (3,) in
    ``settings.parameter``, in one direction (``settings.arclength.direction``).

    ``state`` = (v = 1, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) at its own V_e (an equilibrium to
    ``start_residual_max``: it is corrected at the start value of the parameter first).
    """
    start = EquilibriumStart(np.asarray(state, float), float(C_W), np.asarray(u_deg, float),
                             label=label, seed_index=seed_index)
    one_way = dataclasses.replace(settings, both_directions=False)
    return continue_from(problem, start, one_way, label=label, seed_index=seed_index)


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
