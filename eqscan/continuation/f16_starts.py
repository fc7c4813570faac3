"""Start equilibria of an F-16 continuation: zero-gravity seeds, multistart clusters, branch
points and user states, each as an :class:`~eqscan.continuation.equilibrium.EquilibriumStart`
(state at its own V_e with v = 1, C_W, controls, description).

A zero-gravity seed of the scan is first brought to the complete model by the paper's C_W
continuation: to a chosen speed V_e (the C_W branch ends exactly on C_W(V_e)), or to a
chosen thrust T* (the C_W branch is followed to its first crossing of T*, then a short
continuation in thrust from the point before the crossing ends exactly on T*).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from eqscan.continuation.branch import EndStatus
from eqscan.continuation.equilibrium import (EquilibriumBranch, EquilibriumContinuationSettings,
                                             EquilibriumProblem, EquilibriumStart,
                                             continue_equilibrium, continue_from_zero_gravity)
from eqscan.model.aircraft import Aircraft
from eqscan.model.eom import STATE_NAMES, lef_equilibrium_deg


def start_from_branch(b: EquilibriumBranch, i: int, description: str = "",
                      label: str = "") -> EquilibriumStart:
    """Point ``i`` of a branch computed in this process."""
    return EquilibriumStart(b.state[i].copy(), float(b.C_W[i]), b.controls_deg[i].copy(),
                            description, label, b.seed_index)


def start_from_zero_gravity(problem: EquilibriumProblem, y7, u_deg,
                            settings: EquilibriumContinuationSettings, *, flip: bool = False,
                            label: str = "", seed_index: int = -1):
    """``(start, None)`` on the complete model at ``settings.start_V_e_mps`` (> 0) or at
    T = ``start_thrust_frac`` × T_max, from the zero-gravity equilibrium ``y7``; ``(None,
    reason)`` when its C_W branch does not get there."""
    base = dataclasses.replace(
        settings, parameter="C_W", param_min=None, param_max=None, hold="speed",
        both_directions=False, stop_on_leaving=False, runs=(), start="scan",
        arclength=dataclasses.replace(settings.arclength, direction=1))
    V_target = settings.start_V_e_mps
    if V_target > 0:
        C_W = float(problem.aircraft.CW_from_speed(V_target))
        s = dataclasses.replace(base, param_max=C_W, V_min_mps=min(base.V_min_mps, V_target / 2))
        b = continue_from_zero_gravity(problem, y7, u_deg, s, flip=flip, seed_index=seed_index)
        if b.branch.end_status != EndStatus.LAM_MAX or not math.isclose(b.C_W[-1], C_W,
                                                                        rel_tol=1e-12):
            return None, f"its C_W branch does not reach V_e = {V_target:g} m/s ({b.end_reason})"
        return start_from_branch(b, -1, f"seed {label} at V_e = {V_target:g} m/s", label), None
    return _at_thrust(problem, y7, u_deg, base, flip, label, seed_index)


def _at_thrust(problem, y7, u_deg, base, flip, label, seed_index):
    T_target = base.start_thrust_frac * problem.aircraft.T_max_N
    b = continue_from_zero_gravity(problem, y7, u_deg, base, flip=flip, seed_index=seed_index)
    gap = b.T_N - T_target
    ok = np.isfinite(gap[:-1]) & np.isfinite(gap[1:]) & (gap[:-1] * gap[1:] <= 0)
    if not ok.any():
        return None, (f"its C_W branch does not cross T = {T_target:.6g} N "
                      f"({base.start_thrust_frac:g} T_max; {b.end_reason})")
    i = int(np.flatnonzero(ok)[0])
    where = f"seed {label} at T = {T_target:.6g} N ({base.start_thrust_frac:g} T_max)"
    if gap[i] == 0:
        return start_from_branch(b, i, where, label), None
    lo, hi = sorted((float(b.T_N[i]), T_target))
    s = dataclasses.replace(base, parameter="thrust_N", param_min=lo, param_max=hi,
                            arclength=dataclasses.replace(base.arclength,
                                                          direction=1 if gap[i] < 0 else -1))
    bt = continue_equilibrium(problem, b.state[i], b.C_W[i], b.controls_deg[i], s)
    if bt.branch.end_status not in (EndStatus.LAM_MIN, EndStatus.LAM_MAX) or not math.isclose(
            bt.T_N[-1], T_target, rel_tol=1e-12, abs_tol=1e-9):
        return None, f"the thrust continuation to T = {T_target:.6g} N failed ({bt.end_reason})"
    return start_from_branch(bt, -1, where, label), None


def start_from_cluster(aircraft: Aircraft, x8, V_ref_mps: float, u_deg, *,
                       description: str = "", label: str = "") -> EquilibriumStart:
    """A multistart equilibrium X = (v, α, β, p̂, q̂, r̂, θ, φ) at V_ref: at its own speed
    V_e = v V_ref (rates / v), the flap at its equilibrium (δ_lc = k2 α, δ_l = δ_lc + k5)."""
    x = np.asarray(x8, dtype=float)
    v = x[0]
    lef_cmd, lef = lef_equilibrium_deg(aircraft.nondim(1.0), x[1])
    state = np.concatenate([[1.0], x[1:3], x[3:6] / v, [float(lef_cmd), float(lef)], x[6:8]])
    C_W = float(aircraft.CW_from_speed(v * V_ref_mps))
    return EquilibriumStart(state, C_W, np.asarray(u_deg, dtype=float), description, label)


def start_from_columns(columns: dict, index: int, *, description: str = "",
                       label: str = "") -> EquilibriumStart:
    """Point ``index`` of a branch given by its file columns (:func:`read_branches`)."""
    state = np.array([columns[name][index] for name in STATE_NAMES], dtype=float)
    u = np.array([columns[n][index] for n in ("da_deg", "de_deg", "dr_deg")], dtype=float)
    return EquilibriumStart(state, float(columns["C_W"][index]), u, description, label)


def start_from_state(aircraft: Aircraft, values, V_e_mps: float, u_deg, *,
                     description: str = "", label: str = "state") -> EquilibriumStart:
    """A user state: 10 values (v = 1, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) or 8 without the flap
    (v, α, β, p̂, q̂, r̂, θ, φ; flap at equilibrium) at speed ``V_e_mps``."""
    x = np.asarray(values, dtype=float).reshape(-1)
    if x.size == 8:
        return start_from_cluster(aircraft, x, V_e_mps, u_deg, description=description,
                                  label=label)
    if x.size != 10:
        raise ValueError(f"a state has 10 values (or 8 without the flap), got {x.size}")
    C_W = float(aircraft.CW_from_speed(V_e_mps))
    return EquilibriumStart(x, C_W, np.asarray(u_deg, dtype=float), description, label)
