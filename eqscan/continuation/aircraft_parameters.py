"""The F-16's continuation parameters as traced data: controls, thrust, speed and the aircraft.

Every parameter of an aircraft equilibrium lives in one vector θ (``THETA_NAMES``): the
numeric fields of :class:`eqscan.model.aircraft.Aircraft` (``density_kgm3`` holding the
resolved density), the controls δa, δe, δr (deg), the thrust T (N) and the inverse speed
1/V_e (s/m; 0 at zero gravity). A continuation moves along θ = θ₀ + lam·dθ, so a new value
of any parameter is new *data* for the compiled kernels, never a recompilation. The
nondimensional groups of Eqs. (1)–(8) are computed from θ inside the kernel
(:func:`static_groups`), exactly as :meth:`Aircraft.nondim` does on the host.

A parameter's continuation variable is ``lam = value / lam_scale`` (C_W: lam = √C_W; V_e:
lam = V_e / 20 m/s), chosen so that one unit of arclength is a large but not huge change.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import jax.numpy as jnp

from eqscan._settings import ConfigError
from eqscan.model.aero import AILERON_REF_DEG, RUDDER_REF_DEG
from eqscan.model.aircraft import ISA_EXP, ISA_LAPSE, ISA_RHO0, ISA_T0, Aircraft, NondimParams

AIRCRAFT_FIELDS = tuple(f.name for f in dataclasses.fields(Aircraft))
CONTROLS = ("da_deg", "de_deg", "dr_deg")
THETA_NAMES = AIRCRAFT_FIELDS + CONTROLS + ("thrust_N", "inv_V_spm")
THETA_INDEX = {name: i for i, name in enumerate(THETA_NAMES)}
#: Aircraft fields that do not enter the equations of motion (no continuation in them).
NOT_IN_EQUATIONS = {"T_max_N": "the maximum thrust only sets the feasible window"}
PARAMETERS = (("C_W", "V_e_mps") + CONTROLS + ("thrust_N",)
              + tuple(f for f in AIRCRAFT_FIELDS if f not in NOT_IN_EQUATIONS))
#: TP-1538's measured deflections (the tables' control axes), deg.
CONTROL_RANGE_DEG = {"da_deg": (-AILERON_REF_DEG, AILERON_REF_DEG), "de_deg": (-25.0, 25.0),
                     "dr_deg": (-RUDDER_REF_DEG, RUDDER_REF_DEG)}
_FIXED_SCALE = {"x_cg": 0.1, "altitude_m": 1000.0, "density_kgm3": 0.1, "V_e_mps": 20.0}
V_E_SCALE_MPS = _FIXED_SCALE["V_e_mps"]


@dataclass(frozen=True)
class ParameterSpec:
    """One continuation parameter: units, kind, lam = value / lam_scale, allowed range.

    ``kind``: "speed" (C_W, V_e: the thrust follows), "thrust" (the speed follows), "control"
    or "aircraft" (either, see ``hold``). ``lo``/``hi`` are hard limits (the tables' control
    axes, the settings' ranges, ISA troposphere); ``default_range`` is used when the user
    gives no ``param_min``/``param_max``.
    """

    name: str
    units: str
    kind: str
    lam_scale: float
    lo: float
    hi: float
    default_range: tuple[float, float]

    @property
    def lam_definition(self) -> str:
        if self.name == "C_W":
            return "sqrt(C_W)"
        return f"{self.name} / {self.lam_scale:.6g}"

    def value(self, lam: float) -> float:
        return lam * lam if self.name == "C_W" else lam * self.lam_scale

    def lam(self, value: float) -> float:
        return math.sqrt(value) if self.name == "C_W" else value / self.lam_scale


def _field_meta(name: str) -> dict:
    return dict(next(f for f in dataclasses.fields(Aircraft) if f.name == name).metadata)


def parameter_spec(name: str, aircraft: Aircraft | None = None) -> ParameterSpec:
    """The :class:`ParameterSpec` of ``name`` (``aircraft``: scales and default ranges of
    the aircraft fields relative to their values; default :class:`Aircraft`)."""
    ac = Aircraft() if aircraft is None else aircraft
    if name in NOT_IN_EQUATIONS:
        raise ConfigError(f"continuation.parameter = {name!r}: {NOT_IN_EQUATIONS[name]}; the "
                          f"equilibria do not depend on it")
    if name not in PARAMETERS:
        raise ConfigError(f"continuation.parameter = {name!r}: expected one of "
                          f"{', '.join(PARAMETERS)}")
    if name == "C_W":
        return ParameterSpec(name, "1", "speed", 1.0, 0.0, math.inf, (0.0, 2.0))
    if name == "V_e_mps":
        return ParameterSpec(name, "m/s", "speed", V_E_SCALE_MPS, 1.0, math.inf, (60.0, 204.0))
    if name in CONTROLS:
        lo, hi = CONTROL_RANGE_DEG[name]
        return ParameterSpec(name, "deg", "control", 10.0, lo, hi, (lo, hi))
    if name == "thrust_N":
        T = ac.T_max_N
        return ParameterSpec(name, "N", "thrust", T, -10 * T, 10 * T, (0.0, T))
    meta = _field_meta(name)
    lo = -math.inf if meta.get("lo") is None else float(meta["lo"])
    hi = math.inf if meta.get("hi") is None else float(meta["hi"])
    value = ac.rho_kgm3 if name == "density_kgm3" else float(getattr(ac, name))
    if name == "density_kgm3":
        lo = max(lo, 1e-3)
    scale = _FIXED_SCALE.get(name, abs(value) or 1.0)
    half = 5 * scale if name in _FIXED_SCALE else 0.5 * abs(value) or 1.0
    default = (max(lo, value - half), min(hi, value + half))
    return ParameterSpec(name, meta.get("unit") or "1", "aircraft", scale, lo, hi, default)


def check_range(name: str, param_min: float | None, param_max: float | None,
                key: str = "continuation") -> None:
    """One ConfigError naming the key and value when the range leaves the parameter's limits."""
    spec = parameter_spec(name)
    for which, v in (("param_min", param_min), ("param_max", param_max)):
        if v is not None and not spec.lo <= v <= spec.hi:
            raise ConfigError(f"{key}.{which} = {v!r}: outside the range of {name}, "
                              f"[{spec.lo:g}, {spec.hi:g}] {spec.units}"
                              + (" (the tables' control axis)" if name in CONTROLS else ""))


# ------------------------------------------------------------------ θ and the groups
def theta_vector(aircraft: Aircraft, u_deg, thrust_N: float, V_e_mps: float) -> list[float]:
    """θ of an aircraft, controls (3,), thrust and speed (V_e = inf: inv_V = 0)."""
    values = {f: float(getattr(aircraft, f)) for f in AIRCRAFT_FIELDS}
    values["density_kgm3"] = float(aircraft.rho_kgm3)
    values.update(zip(CONTROLS, map(float, u_deg)))
    values["thrust_N"] = float(thrust_N) if math.isfinite(thrust_N) else 0.0
    values["inv_V_spm"] = 1.0 / V_e_mps
    return [values[n] for n in THETA_NAMES]


def air(theta, isa):
    """(ρ kg/m³, S m², m g N, V₁ m/s) of θ; V₁ = √(2mg/(ρS)) is V_e at C_W = 1.

    ``isa`` (0 or 1) blends in the ISA density at ``altitude_m`` (an altitude continuation).
    Plain arithmetic, so it runs on numpy values (host) and on tracers alike.
    """
    t = lambda name: theta[THETA_INDEX[name]]
    rho_isa = ISA_RHO0 * (1.0 - ISA_LAPSE * t("altitude_m") / ISA_T0) ** ISA_EXP
    rho = isa * rho_isa + (1.0 - isa) * t("density_kgm3")
    S, W = t("S_m2"), t("mass_kg") * t("g_mps2")
    return rho, S, W, (2.0 * W / (rho * S)) ** 0.5


def static_groups(theta, sigma, isa):
    """(groups of Eqs. 1–8 at C_W = σ², unit LEF times; c̄/(2V_e) in s; lef times (3,) s).

    As :meth:`Aircraft.nondim` followed by :func:`eqscan.model.eom.static_lef`:
    h = 4Hσ/(b²√(2ρSmg)), μ = 2m/(ρSc̄), I over ρS(b/2)³ or ρS(c̄/2)³; c̄/(2V_e) = c̄σ/(2V₁).
    """
    t = lambda name: theta[THETA_INDEX[name]]
    rho, S, W, V1 = air(theta, isa)
    b, c = t("b_m"), t("cbar_m")
    lat, lon = rho * S * (b / 2) ** 3, rho * S * (c / 2) ** 3
    zero, one = jnp.zeros_like(sigma), jnp.ones_like(sigma)
    P = NondimParams(
        A=b / c, mu=2 * t("mass_kg") / (rho * S * c), Ix=t("Ix_kgm2") / lat,
        Iy=t("Iy_kgm2") / lon, Iz=t("Iz_kgm2") / lat, Ixz=t("Ixz_kgm2") / lat,
        h=4 * t("H_engine_kgm2s") * sigma / (b**2 * jnp.sqrt(2 * rho * S * W)), C_W=sigma**2,
        k1=zero, k2=t("lef_k2") * one, k3=one, k5=t("lef_k5_deg") * one, k6=one,
        x_cg=t("x_cg") * one)
    lef_s = jnp.stack([t("lef_k1_s"), t("lef_k3_s"), t("lef_k6_s")])
    return P, c * sigma / (2 * V1), lef_s


def controls_of(theta):
    """(δa, δe, δr) deg of θ."""
    return tuple(theta[THETA_INDEX[n]] for n in CONTROLS)
