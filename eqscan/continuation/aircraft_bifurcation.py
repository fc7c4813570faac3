"""Bifurcation analysis of the F-16 equilibria in the controls: diagrams and fold/Hopf curves.

The generic core (:func:`bifurcation_diagram`, :func:`continue_fold`, :func:`continue_hopf`)
applied to the aircraft at **fixed thrust** (the speed free): the thrust family of
:mod:`eqscan.continuation.equilibrium` (its :func:`checked_formulation` with
``hold = "thrust"``: unknowns x = (v, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) at V_ref = the
start's speed, θ₀, dθ of the control).

**The continued system is the complete 10th-order model, Eqs. (1)–(8), with the real LEF
times** (:func:`complete_model`: k̂ = k·2V_ref/c̄, the groups of the formulation's θ).
Its zero set is that of the formulation's residual (Eq. 7 vanishes at δ_lc = k2 α,
δ_l = δ_lc + k5 for any time constants), and its Jacobian ∂f/∂x is the linearisation whose
eigenvalues the formulation's ``eig_fn`` returns (there in units of t̂ at the point's own
speed, here at V_ref: a factor v). So the core runs with ``eig_fn = None``: folds, branch
points (detected from the eigenvalues of ∂f/∂x of the continued system, as branch
switching needs) and Hopf points are those of the aircraft, and ``hopf_l1`` gives the first
Lyapunov coefficient of the 10th-order model (:func:`first_lyapunov`, Kuznetsov's
normalisation; < 0 supercritical: a stable oscillatory spin is born).

The parameter is the control in **degrees** (lam = δ/deg; the formulation's lam is δ/10°):
its ``dθ`` divided by 10 and ``x_scale`` by 10, which scales the arclength space uniformly
(``ds`` here is 10× the formulation's). Two-parameter curves continue
``g(x, (p1, p2)) = complete_model(x, p1)`` with θ₀ moved by ``p2`` along the second
control (:func:`two_parameter_model`): p1 = δe, p2 = δr or δa, at the same fixed thrust.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from eqscan._compile import jit
from eqscan._settings import ConfigError, check_settings, setting
from eqscan.continuation.aircraft_parameters import CONTROLS, THETA_INDEX, parameter_spec
from eqscan.continuation.curves import Curve, continue_fold, continue_hopf
from eqscan.continuation.diagram import Diagram, bifurcation_diagram
from eqscan.continuation.equilibrium import (EquilibriumContinuationSettings, EquilibriumProblem,
                                             EquilibriumStart, _thrust_point, checked_formulation)
from eqscan.continuation.settings import ContinuationSettings
from eqscan.model.eom import rhs

#: (name, units, long name) of the thrust-family unknowns (at V_ref: v = V/V_ref, rates at V_ref).
STATE_VARIABLES = (("v", "1", "speed / V_ref"), ("alpha", "rad", "angle of attack"),
                   ("beta", "rad", "sideslip angle"), ("p_hat", "1", "roll rate p b/(2 V_ref)"),
                   ("q_hat", "1", "pitch rate q cbar/(2 V_ref)"),
                   ("r_hat", "1", "yaw rate r b/(2 V_ref)"),
                   ("lef_cmd", "deg", "leading-edge flap command"),
                   ("lef", "deg", "leading-edge flap deflection"), ("theta", "rad", "pitch angle"),
                   ("phi", "rad", "bank angle"))


def complete_model(x, lam_deg, c):
    """Eqs. (1)–(8) at fixed thrust, real LEF times k̂ = k/(c̄/2V_ref), θ = θ₀ + lam·dθ.

    ``c`` is the thrust family's context with dθ per degree of the control.
    """
    P, inv_t, lef_s, u, C_T = _thrust_point(lam_deg, c)
    P = dataclasses.replace(P, k1=lef_s[0] / inv_t, k3=lef_s[1] / inv_t, k6=lef_s[2] / inv_t)
    return rhs(c.aero, P, x, u, C_T)


def two_parameter_model(x, p, c, d2):
    """:func:`complete_model` at p1 = ``p[0]`` with θ₀ + p2·``d2`` (p2 = ``p[1]``, deg)."""
    return complete_model(x, p[0], dataclasses.replace(c, theta0=c.theta0 + p[1] * d2))


@dataclass(frozen=True)
class AircraftBifurcationSettings:
    """``[bifurcation]``: one-parameter diagrams in the controls and two-parameter curves.

    Starts: ``start_states`` holds 10 values per start, (v = 1, α, β rad, p̂, q̂, r̂ at the
    start's own speed, δ_lc, δ_l deg, θ, φ rad), ``start_V_e_mps`` one speed per start,
    controls ``start_u_deg``; the thrust is the one that holds each start (its T is fixed).
    Steps are in the scaled space of the module docstring (control in degrees).
    """

    parameters: tuple[str, ...] = setting(CONTROLS, doc="controls of the one-parameter diagrams")
    depth: int = setting(2, lo=0, hi=10, doc="levels of branch switching")
    curve_from: str = setting("de_deg", choices=CONTROLS,
                              doc="p1: fold/Hopf curves start from this diagram's LP/HB points")
    curve_parameters: tuple[str, ...] = setting(("dr_deg", "da_deg"), doc="p2 of the two-parameter curves")
    hopf_curves: bool = setting(True, doc="also continue the Hopf points (HB curves)")
    start_states: tuple[float, ...] = setting((), doc="10 values per start (see the class doc)")
    start_V_e_mps: tuple[float, ...] = setting((), lo=1.0, unit="m/s", doc="one speed per start")
    start_labels: tuple[str, ...] = setting((), doc="one name per start (default: S0, S1, ...)")
    start_u_deg: tuple[float, ...] = setting((0.0, 0.0, 0.0), unit="deg",
                                             doc="(da, de, dr) of the starts")
    start_residual_max: float = setting(1e-6, lo=0.0, doc="max |f| of a start (else an error)")
    ds: float = setting(0.2, lo=1e-6, hi=10.0, doc="initial arclength step")
    ds_max: float = setting(0.5, lo=1e-6, hi=10.0, doc="largest arclength step")
    max_steps: int = setting(400, lo=1, hi=100_000, doc="most steps per branch half")
    curve_ds_max: float = setting(0.5, lo=1e-6, hi=10.0, doc="largest step on fold/Hopf curves")
    curve_max_steps: int = setting(300, lo=1, hi=100_000, doc="most steps per curve half")
    switch_ds: float = setting(0.2, lo=1e-6, hi=10.0, doc="first step of a switched branch")
    same_point_tol: float = setting(1e-3, lo=0.0, hi=1.0, doc="branch points closer are one site")

    def __post_init__(self) -> None:
        check_settings(self, "bifurcation.")
        for key in ("parameters", "curve_parameters"):
            bad = [p for p in getattr(self, key) if p not in CONTROLS]
            if bad:
                raise ConfigError(f"bifurcation.{key} = {list(getattr(self, key))!r}: "
                                  f"{bad} not a control; expected some of {list(CONTROLS)}")
        n = len(self.start_V_e_mps)
        if len(self.start_states) != 10 * n:
            raise ConfigError(f"bifurcation.start_states: {len(self.start_states)} values for "
                              f"{n} start_V_e_mps; expected 10 per start ({10 * n})")
        if self.start_labels and len(self.start_labels) != n:
            raise ConfigError(f"bifurcation.start_labels = {list(self.start_labels)!r}: "
                              f"expected {n} names (one per start) or none")
        if len(self.start_u_deg) != 3:
            raise ConfigError(f"bifurcation.start_u_deg = {list(self.start_u_deg)!r}: expected "
                              f"(da, de, dr), 3 values")
        if self.curve_from in self.curve_parameters:
            raise ConfigError(f"bifurcation.curve_parameters = {list(self.curve_parameters)!r}: "
                              f"must not contain curve_from = {self.curve_from!r}")
        if not self.ds <= self.ds_max:
            raise ConfigError(f"bifurcation.ds = {self.ds!r}: must be <= ds_max = {self.ds_max!r}")

    def core(self, lo: float, hi: float) -> ContinuationSettings:
        """Core settings for a control in [lo, hi] deg."""
        return ContinuationSettings(ds=self.ds, ds_max=self.ds_max, max_steps=self.max_steps,
                                    lam_min=lo, lam_max=hi, newton_tol=1e-11, hopf_l1=True,
                                    switch_ds=self.switch_ds)


def make_starts(settings: AircraftBifurcationSettings, aircraft) -> list[EquilibriumStart]:
    """The configured starts as :class:`EquilibriumStart` (C_W from each V_e)."""
    states = np.asarray(settings.start_states, dtype=float).reshape(-1, 10)
    labels = settings.start_labels or tuple(f"S{k}" for k in range(len(states)))
    return [EquilibriumStart(x, float(aircraft.CW_from_speed(V)), np.array(settings.start_u_deg),
                             f"{name} at V_e = {V:g} m/s", name, k)
            for k, (x, V, name) in enumerate(zip(states, settings.start_V_e_mps, labels))]


# ------------------------------------------------------------------ one control
@dataclass(frozen=True)
class ControlProblem:
    """The fixed-thrust problem of one control at one start (module docstring).

    ``ctx``: the formulation's context with dθ per degree; ``x0``, ``lam0`` (deg): the
    start; ``x_scale`` the formulation's / 10; ``bounds_deg`` the control's table range;
    ``V_ref_mps`` the speed of v = 1; ``thrust_N`` the fixed thrust; ``form`` the
    formulation (its ``f``, ``eig_fn`` in its own lam = δ/10°).
    """

    parameter: str
    form: object
    ctx: object
    x0: np.ndarray
    lam0: float
    x_scale: np.ndarray
    bounds_deg: tuple[float, float]
    V_ref_mps: float
    thrust_N: float

    @property
    def seconds_per_time_unit(self) -> float:
        """t̂ = t·2V_ref/c̄: one time unit of :func:`complete_model` in seconds."""
        return float(self.ctx.theta0[THETA_INDEX["cbar_m"]]) / (2.0 * self.V_ref_mps)

    def complete_eigenvalues(self, x, lam_deg) -> np.ndarray:
        """The formulation's ``eig_fn`` (complete model, units of t̂ at the own speed)."""
        f = self.form
        return np.asarray(_eig_jit(f.eig_fn, jnp.asarray(x), jnp.asarray(lam_deg / f.spec.lam_scale),
                                   f.ctx))


def _eig_jit_impl(eig_fn, x, lam, c):
    return eig_fn(x, lam, c)


_eig_jit = jit(_eig_jit_impl, static_argnums=0)


def control_problem(problem: EquilibriumProblem, start: EquilibriumStart, parameter: str,
                    residual_max: float = 1e-6) -> ControlProblem:
    """:class:`ControlProblem` of ``parameter`` at ``start`` (a ConfigError if it is not an
    equilibrium: :func:`checked_formulation`)."""
    spec = parameter_spec(parameter, problem.aircraft)
    s = EquilibriumContinuationSettings(parameter=parameter, hold="thrust",
                                        start_residual_max=residual_max)
    form = checked_formulation(problem, start, s, f"bifurcation start {start.label or 'state'}")
    ctx = dataclasses.replace(form.ctx, dtheta=form.ctx.dtheta / spec.lam_scale)
    return ControlProblem(parameter, form, ctx, np.asarray(form.x0, float),
                          float(spec.value(form.lam0)), np.asarray(form.x_scale) / spec.lam_scale,
                          (spec.lo, spec.hi), float(form.reference_speed_mps),
                          float(form.ctx.theta0[THETA_INDEX["thrust_N"]]))


def residual_max(cp: ControlProblem, x, lam_deg) -> float:
    """max |Eqs. (1)–(8)| of the formulation's residual (unit LEF times) at (x, δ)."""
    f = cp.form
    return float(jnp.max(jnp.abs(f.f(jnp.asarray(x), jnp.asarray(lam_deg / f.spec.lam_scale),
                                      f.ctx))))


def control_diagram(cp: ControlProblem, settings: AircraftBifurcationSettings) -> Diagram:
    """The one-parameter diagram in ``cp.parameter`` (deg) with branch switching to
    ``settings.depth``, over the control's table range; eigenvalues those of ∂f/∂x of
    :func:`complete_model` (``eig_fn = None``), l1 at each Hopf point."""
    return bifurcation_diagram(complete_model, cp.x0, cp.lam0, settings.core(*cp.bounds_deg),
                               depth=settings.depth, args=(cp.ctx,), x_scale=cp.x_scale,
                               same_point_tol=settings.same_point_tol)


# ------------------------------------------------------------------ two parameters
def _second(cp: ControlProblem, p2_name: str):
    """(context with θ₀[p2] = 0, d2 = e_p2, p2 at the start) for :func:`two_parameter_model`."""
    i = THETA_INDEX[p2_name]
    theta0 = np.asarray(cp.ctx.theta0).copy()
    p2_0 = float(theta0[i])
    theta0[i] = 0.0
    d2 = np.zeros_like(theta0)
    d2[i] = 1.0
    return dataclasses.replace(cp.ctx, theta0=jnp.asarray(theta0)), jnp.asarray(d2), p2_0


def _curve_settings(settings: AircraftBifurcationSettings, lo: float, hi: float):
    return ContinuationSettings(ds=min(settings.ds, settings.curve_ds_max),
                                ds_max=settings.curve_ds_max, max_steps=settings.curve_max_steps,
                                lam_min=lo, lam_max=hi, newton_tol=1e-11)


def control_curve(cp: ControlProblem, kind: str, x, p1_deg: float, p2_name: str,
                  settings: AircraftBifurcationSettings, *, omega=None,
                  both_ways: bool = True) -> Curve:
    """The fold (``kind = "fold"``) or Hopf curve in (``cp.parameter``, ``p2_name``) through
    the point (x, p1) of a diagram in ``cp.parameter``, at the start's value of p2."""
    c2, d2, p2_0 = _second(cp, p2_name)
    spec = parameter_spec(p2_name)
    s = _curve_settings(settings, spec.lo, spec.hi)
    kw = dict(args=(c2, d2), x_scale=cp.x_scale, p1_bounds=cp.bounds_deg, both_ways=both_ways)
    if kind == "fold":
        return continue_fold(two_parameter_model, x, (p1_deg, p2_0), s, **kw)
    if kind == "hopf":
        return continue_hopf(two_parameter_model, x, (p1_deg, p2_0), s, omega=omega, **kw)
    raise ValueError(f"kind = {kind!r}: expected 'fold' or 'hopf'")


def _near_curve(curve: Curve, x, p, x_scale, tol: float) -> bool:
    pts = np.column_stack([curve.x / x_scale, curve.p])
    z = np.concatenate([np.asarray(x) / x_scale, p])
    return bool(len(pts) and np.min(np.linalg.norm(pts - z, axis=1)) <= tol)


def located_points(d: Diagram, kind: str) -> list[tuple[int, object]]:
    """(branch, special point) of every located ``kind`` point of a diagram."""
    return [(k, p) for k, b in enumerate(d.branches) for p in b.special
            if p.kind == kind and p.status == "located"]


def diagram_curves(cp: ControlProblem, d: Diagram, p2_name: str,
                   settings: AircraftBifurcationSettings) -> tuple[list, list]:
    """``([(name, Curve)], [(name, reason)])``: fold curves from every located LP of ``d``
    (and Hopf curves from every HB with ``hopf_curves``), skipping points that lie on a
    curve already traced; the second list names the points no curve could start from."""
    _, _, p2_0 = _second(cp, p2_name)
    kinds = ("fold", "hopf") if settings.hopf_curves else ("fold",)
    curves, failed = [], []
    for kind in kinds:
        for k, p in located_points(d, kind):
            if any(c.kind == kind and _near_curve(c, p.x, (p.lam, p2_0), cp.x_scale,
                                                  4 * settings.curve_ds_max) for _, c in curves):
                continue
            name = f"{kind}_b{k}_{p.index}"
            try:
                curves.append((name, control_curve(cp, kind, p.x, p.lam, p2_name, settings,
                                                   omega=p.detail.get("omega"))))
            except ValueError as err:        # the extended system did not start there
                failed.append((name, str(err)))
    return curves, failed
