"""The F-16 as an atlas family: one equilibrium problem per case, blended between cases.

Each case is a resolved configuration (its controls, ``multistart.thrust_fraction`` and
aircraft). Its multistarts run in one lane pool (:func:`eqscan.multistart.cases.
multistart_cases_job`: the cases of a pass are data of one compiled program). For the
tracking, each case is a :class:`~eqscan.multistart.run.System` on the multistart's residual
(:func:`eqscan.multistart.equilibrium.residual`: unknowns X = (v, α, β, p̂, q̂, r̂, θ, φ) at
V_ref, traced :class:`~eqscan.multistart.equilibrium.TrimProblem`), so every case and every
Newton or arclength step runs on kernels compiled once; the Newton solves of a tracking
chunk's target cases share one lane pool on the family form of the same residual
(:func:`~eqscan.multistart.run.aircraft_systems`: every case's data in one table). Between two cases the traced
controls, C_T and groups P are blended linearly, s ∈ [0, 1]; the controls and C_T enter them
affinely, as does x_cg, so there the segment is the parameter itself and a fold's s gives
its parameter value exactly; for other aircraft fields (mass, density, …) the segment is a
homotopy that meets the model at the grid points only.

Spin (docs/atlas.md): α above ``spin_alpha_deg`` (beyond the stall) and
|ω| = √(p² + q² + r²) above ``spin_omega_radps``.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from eqscan.atlas.core import AtlasFamily
from eqscan.atlas.settings import AtlasSettings
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft
from eqscan.multistart import equilibrium as eq
from eqscan.multistart.augment import augment
from eqscan.multistart.completeness import report_numbers
from eqscan.multistart.cases import Cases, multistart_cases_job
from eqscan.multistart.equilibrium import TrimProblem
from eqscan.multistart.run import (MultistartSettings, System, aircraft_systems,
                                   describe_clusters, multistart_job)

#: (name, units, long name) of the per-equilibrium columns :func:`describe` gives.
COLUMNS = (("alpha_deg", "deg", "angle of attack"), ("beta_deg", "deg", "sideslip"),
           ("V_mps", "m/s", "flight speed"), ("omega_radps", "rad/s", "|omega|, angular rate"),
           ("p_radps", "rad/s", "roll rate"), ("q_radps", "rad/s", "pitch rate"),
           ("r_radps", "rad/s", "yaw rate"), ("theta_deg", "deg", "pitch angle"),
           ("phi_deg", "deg", "roll angle"),
           ("max_re_eig_per_s", "1/s", "largest real part of the complete model's eigenvalues"),
           ("n_unstable", "1", "eigenvalues with Re > unstable_tol"),
           ("residual_rhs", "1", "max |eom.rhs| at the state"))
#: Tracking Newton: lanes of one chunk's solve (its target cases' neighbours' equilibria).
TRACK_POOL = 64


@dataclasses.dataclass(frozen=True)
class F16Case:
    """One case of the grid: what its multistart and its columns need."""

    aircraft: Aircraft
    controls_deg: np.ndarray          # (3,) δa, δe, δr
    multistart: MultistartSettings


def multistart_case(aero: AeroModel, case: F16Case) -> dict:
    """The finished multistart of one case on its own (:func:`~eqscan.multistart.run.
    multistart_job`), e.g. the full multistart that the benchmark checks the atlas with."""
    job = multistart_job(aero, case.aircraft, case.controls_deg, case.multistart)
    return job.finish([job.compute_block(i) for i in range(job.n_blocks)])


class CasesMultistart:
    """The multistarts of several cases in one lane pool (the atlas's multistart job):
    blocks of :func:`~eqscan.multistart.cases.multistart_cases_job`, finished to
    ``{"x", "count"}`` per case."""

    def __init__(self, aero: AeroModel, cases: list[F16Case]):
        base = cases[0].aircraft
        numeric = [f.name for f in dataclasses.fields(base) if f.type in (float, "float")]
        swept = {f: np.array([getattr(c.aircraft, f) for c in cases]) for f in numeric}
        swept = {f: v for f, v in swept.items() if np.any(v != v[0])}
        spec = Cases(np.array([c.controls_deg for c in cases]),
                     np.array([c.multistart.thrust_fraction for c in cases]), swept)
        self.job = multistart_cases_job(aero, base, spec, cases[0].multistart)

    @property
    def n_blocks(self) -> int:
        return self.job.n_blocks

    def compute_block(self, i: int) -> dict:
        return self.job.compute_block(i)

    def finish(self, blocks: list[dict]) -> list[dict]:
        """Each case's clusters, with deflation's roots when ``[multistart.deflation]`` is
        enabled (:func:`~eqscan.multistart.augment.augment`; their ``count`` is 0), and the
        numbers of its completeness report."""
        return [{"x": r["clusters"]["x"], "count": r["clusters"]["count"],
                 "completeness": report_numbers(r["completeness"])}
                for r in (augment(self.job.job, r, j)
                          for j, r in enumerate(self.job.finish(blocks)))]


def tracking_system(aero: AeroModel, case: F16Case) -> System:
    """One case's :class:`System` for the tracking (module docstring)."""
    V_ref = case.multistart.reference_speed_mps
    pb = eq.make_problem(aero, case.aircraft, case.controls_deg, case.multistart.thrust_fraction,
                         V_ref)
    return System(eq.residual, (pb,), eq.X_SCALE,
                  lambda s: eq.starts_to_unknowns(s, case.aircraft, V_ref), eq.in_range,
                  eq.canonical, periodic=(6, 7), symmetric_index=(2, 3, 5),
                  unknown_names=eq.UNKNOWN_NAMES, unknown_units=eq.UNKNOWN_UNITS)


def blend(args_i: tuple, args_j: tuple, s) -> tuple:
    """The traced :class:`TrimProblem` at s on the segment between two cases (module doc)."""
    a, b = args_i[0], args_j[0]
    lerp = lambda u, v: u + s * (v - u)
    return (TrimProblem(a.aero, jax.tree.map(lerp, a.P, b.P),
                        lerp(a.controls_deg, b.controls_deg), lerp(a.C_T, b.C_T)),)


def describe(aero: AeroModel, case: F16Case, x: np.ndarray, settings: AtlasSettings) -> dict:
    """:data:`COLUMNS` plus ``stable`` and ``spin`` of states x (K, 8) at one case."""
    if not len(x):
        cols = {name: np.zeros(0) for name, _, _ in COLUMNS}
        return {**cols, "stable": np.zeros(0, bool), "spin": np.zeros(0, bool)}
    c = {"x": np.asarray(x, float)}
    thrust_N = case.multistart.thrust_fraction * case.aircraft.T_max_N
    describe_clusters(c, aero, case.aircraft, case.controls_deg, thrust_N, case.multistart)
    omega = np.sqrt(c["p_radps"] ** 2 + c["q_radps"] ** 2 + c["r_radps"] ** 2)
    alpha_deg = np.rad2deg(c["alpha_rad"])
    return {"alpha_deg": alpha_deg, "beta_deg": np.rad2deg(c["beta_rad"]), "V_mps": c["V_mps"],
            "omega_radps": omega, "p_radps": c["p_radps"], "q_radps": c["q_radps"],
            "r_radps": c["r_radps"], "theta_deg": np.rad2deg(c["theta_rad"]),
            "phi_deg": np.rad2deg(c["phi_rad"]),
            "max_re_eig_per_s": np.max(c["eig_per_s"].real, axis=1),
            "n_unstable": c["n_unstable"].astype(float), "residual_rhs": c["residual_rhs"],
            "stable": np.asarray(c["stable"], bool),
            "spin": (alpha_deg > settings.spin_alpha_deg) & (omega > settings.spin_omega_radps)}


def f16_family(aero: AeroModel, cases: list[F16Case], settings: AtlasSettings) -> AtlasFamily:
    """The :class:`~eqscan.atlas.core.AtlasFamily` of the F-16 over ``cases`` (C order)."""
    @functools.lru_cache(maxsize=None)
    def system_at(j: int) -> System:
        return tracking_system(aero, cases[j])

    @functools.lru_cache(maxsize=None)
    def case_systems() -> list[System]:
        V_ref = cases[0].multistart.reference_speed_mps
        params = [eq.case_params(c.aircraft, c.controls_deg, c.multistart.thrust_fraction,
                                 V_ref) for c in cases]
        return aircraft_systems(aero, [c.aircraft for c in cases], params, V_ref)

    ms = cases[0].multistart
    solve = dataclasses.replace(ms.solve, pool_size=TRACK_POOL)
    return AtlasFamily(system_at, blend,
                       lambda picks: CasesMultistart(aero, [cases[j] for j in picks]),
                       lambda j, x: describe(aero, cases[j], x, settings), solve,
                       ms.cluster_tol, lambda j: case_systems()[j])
