"""Branch census: which equilibria at one setting lie on one branch, and what joins them.

At fixed controls the equilibria of the complete model form curves in (state, V_e, T); the
multistart's equilibria at thrust T* are the points where these curves cross T = T*. The
census continues every multistart equilibrium along its curve in two parametrisations,
thrust (0 … T_max: passes the folds in speed) and C_W or V_e (passes the folds in thrust,
and reaches C_W → 0, the paper's zero-gravity limit), both ways, and records where each
branch crosses T* again. The core here is generic (:func:`census_connectivity`): a branch
is any sequence of points x (N, n) with a *census value* v (N,) (T for the aircraft) and
its folds; :func:`aircraft_census` makes the F-16 branches.

Rules:

* **crossings**: every segment [i, i+1] with v_i ≤ v* ≤ v_{i+1} (either order) holds a
  crossing, the state interpolated linearly in v (``eqscan.multistart.crosscheck.crossings``),
  optionally corrected by ``refine`` at v* (the multistart's solver);
* **matching**: a crossing is equilibrium k when its distance to k is the smallest and
  ≤ ``tol`` (distance: the multistart's, Chebyshev in X / X_SCALE, angles wrapped);
* **edges**: a branch started at equilibrium a that crosses at equilibrium b ≠ a joins them;
  the folds of the branch between the two crossings (by position i + w along the branch;
  a fold between points i and i+1 sits at i + 1/2) label the edge: ``thrust_fold`` where
  the curve turns in T (only these separate two equilibria at the same T*), ``C_W_fold``
  or ``V_e_mps_fold`` where it turns in the speed;
* **components**: equilibria joined by edges (union–find); a component that holds a
  branch ending at C_W = 0 *reaches zero gravity*: the paper's method (C_W continuation
  from the zero-gravity scan) can find its equilibria, the others it cannot.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from eqscan._settings import ConfigError, check_settings, setting
from eqscan.continuation.equilibrium import EquilibriumContinuationSettings, continue_from
from eqscan.continuation.f16_starts import start_from_cluster
from eqscan.multistart import equilibrium as eq
from eqscan.multistart.crosscheck import TOL_REFINED, crossings, distances

FOLD_KINDS = ("fold", "thrust_fold")


@dataclass(frozen=True)
class CensusSettings:
    """Settings of the branch census (TOML table ``[census]``, ``eqscan census``)."""

    speed_parameter: str = setting("C_W", choices=("C_W", "V_e_mps"),
                                   doc="the second continuation parameter (thrust is the first)")
    thrust_min_frac: float = setting(0.0, lo=-1.0, hi=2.0, doc="thrust branches: lowest T / T_max")
    thrust_max_frac: float = setting(1.0, lo=-1.0, hi=2.0, doc="thrust branches: highest T / T_max")
    V_min_mps: float = setting(30.0, lo=1.0, unit="m/s",
                               doc="lowest speed of the C_W / V_e branches (their bound)")
    V_max_mps: float = setting(300.0, lo=1.0, unit="m/s", doc="V_e branches: highest speed")
    match_tol: float = setting(TOL_REFINED, lo=1e-12, hi=1.0,
                               doc="a refined crossing is an equilibrium within this distance")
    max_steps: int = setting(300, lo=1, hi=100_000, doc="most steps of each branch, each way")
    ds_max: float = setting(0.05, lo=1e-6, hi=1.0, doc="largest arclength step")

    def __post_init__(self):
        check_settings(self, "census.")
        if not self.thrust_min_frac < self.thrust_max_frac:
            raise ConfigError(f"census.thrust_min_frac = {self.thrust_min_frac!r}: must be "
                              f"below thrust_max_frac = {self.thrust_max_frac!r}")
        if not self.V_min_mps < self.V_max_mps:
            raise ConfigError(f"census.V_min_mps = {self.V_min_mps!r}: must be below "
                              f"V_max_mps = {self.V_max_mps!r}")


@dataclass(frozen=True)
class CensusBranch:
    """One continued branch in census form (module docstring).

    ``x`` (N, n) in the equilibria's unknowns, ``value`` (N,) the census value,
    ``folds`` ((kind, position, value, V_e_mps), ...) with position i + 1/2 between points
    i and i+1; ``zero_gravity`` when the branch ends at C_W = 0, ``zero_state`` its
    (α, β, p̂, q̂, r̂, δ_lc, δ_l) there (else empty).
    """

    label: str
    equilibrium: int
    parameter: str
    value: np.ndarray
    x: np.ndarray
    folds: tuple = ()
    zero_gravity: bool = False
    zero_state: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    end_reason: str = ""


@dataclass(frozen=True)
class Census:
    """The connectivity of equilibria ``x`` (K, n) at census value ``value_star``.

    ``component`` (K,) joined sets (0, 1, …); ``zero_gravity`` (K,) the component reaches
    C_W = 0; ``zero_seed`` (K,) the scan seed its zero-gravity end matches (−1: none or no
    scan given). ``crossings``: columns ``branch``, ``segment``, ``weight``, ``position``,
    ``x`` (M, n), ``refined``, ``equilibrium`` (−1: none), ``distance``. ``edges``:
    columns ``a``, ``b``, ``branch``, ``parameter``, ``n_folds``, ``folds`` (text).
    """

    value_star: float
    x: np.ndarray
    component: np.ndarray
    zero_gravity: np.ndarray
    zero_seed: np.ndarray
    branches: tuple[CensusBranch, ...]
    crossings: dict
    edges: dict
    tol: float

    @property
    def n_components(self) -> int:
        return int(self.component.max()) + 1 if self.component.size else 0


def _crossings_of(branches, value_star: float) -> dict:
    rows = [(bi, k, w) for bi, b in enumerate(branches) for k, w in crossings(b.value, value_star)]
    n = branches[0].x.shape[1] if branches else 0
    xs = [(1 - w) * branches[bi].x[k] + w * branches[bi].x[min(k + 1, len(branches[bi].x) - 1)]
          for bi, k, w in rows]
    return {"branch": np.array([r[0] for r in rows], np.int64),
            "segment": np.array([r[1] for r in rows], np.int64),
            "weight": np.array([r[2] for r in rows], float),
            "position": np.array([r[1] + r[2] for r in rows], float),
            "x": np.array(xs, float).reshape(-1, n)}


def _match(x_eq, cr: dict, distance, tol: float) -> None:
    """Nearest equilibrium of each crossing within tol (in place: equilibrium, distance)."""
    d = distance(x_eq, cr["x"]) if len(cr["x"]) and len(x_eq) else np.zeros((len(x_eq), 0))
    nearest = np.argmin(d, axis=0) if d.size else np.zeros(d.shape[1], np.int64)
    dist = d[nearest, np.arange(d.shape[1])] if d.size else np.full(d.shape[1], np.inf)
    cr["equilibrium"] = np.where(dist <= tol, nearest, -1).astype(np.int64)
    cr["distance"] = dist


def _edges(branches, cr: dict) -> dict:
    """Edges (home equilibrium of a branch, another equilibrium it crosses) with their folds."""
    rows = []
    for bi, b in enumerate(branches):
        mine = np.flatnonzero(cr["branch"] == bi)
        home = mine[cr["equilibrium"][mine] == b.equilibrium]
        if not home.size:
            continue
        for j in mine[(cr["equilibrium"][mine] >= 0) & (cr["equilibrium"][mine] != b.equilibrium)]:
            pos_j = cr["position"][j]
            h = home[np.argmin(np.abs(cr["position"][home] - pos_j))]
            lo, hi = sorted((cr["position"][h], pos_j))
            between = [f for f in b.folds if lo < f[1] < hi]
            rows.append((b.equilibrium, int(cr["equilibrium"][j]), bi, b.parameter, between))
    text = lambda fs: "; ".join(f"{k} at {v:.6g}" for k, _, v, *_ in fs)
    return {"a": np.array([r[0] for r in rows], np.int64), "b": np.array([r[1] for r in rows], np.int64),
            "branch": np.array([r[2] for r in rows], np.int64),
            "parameter": np.array([r[3] for r in rows], dtype=object),
            "n_folds": np.array([len(r[4]) for r in rows], np.int64),
            "folds": np.array([text(r[4]) for r in rows], dtype=object)}


def _components(k: int, edges: dict) -> np.ndarray:
    parent = list(range(k))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    for a, b in zip(edges["a"], edges["b"]):
        parent[root(int(a))] = root(int(b))
    roots = [root(i) for i in range(k)]
    first = {r: n for n, r in enumerate(dict.fromkeys(roots))}
    return np.array([first[r] for r in roots], np.int64)


def census_connectivity(x_eq, branches, value_star: float, *,
                        distance: Callable, tol: float,
                        refine: Callable | None = None, canonical: Callable | None = None,
                        seeds=None, seed_distance: Callable | None = None,
                        seed_tol: float = 1e-4) -> Census:
    """Crossings, edges, components and zero-gravity reach (module docstring).

    ``distance(x_eq (K, n), x (M, n)) -> (K, M)``; ``refine(x) -> (x, ok)`` corrects
    crossings at ``value_star``; ``canonical`` maps interpolated states (e.g. attitude
    ranges); ``seeds`` (S, m) zero-gravity equilibria to compare the branches' C_W = 0
    ends with (``seed_distance(a (m,), seeds) -> (S,)``, match within ``seed_tol``).
    """
    x_eq = np.asarray(x_eq, float)
    cr = _crossings_of(branches, value_star)
    if canonical is not None and len(cr["x"]):
        cr["x"] = canonical(cr["x"])
    cr["refined"] = np.zeros(len(cr["x"]), bool)
    if refine is not None and len(cr["x"]):
        x_new, ok = refine(cr["x"])
        x_new = canonical(x_new) if canonical is not None else x_new
        cr["x"] = np.where(np.asarray(ok)[:, None], x_new, cr["x"])
        cr["refined"] = np.asarray(ok, bool)
    _match(x_eq, cr, distance, tol)
    edges = _edges(branches, cr)
    comp = _components(len(x_eq), edges)
    reach = np.zeros(len(x_eq), bool)
    seed_of = np.full(len(x_eq), -1, np.int64)
    for b in branches:
        if b.zero_gravity:
            reach |= comp == comp[b.equilibrium]
            if seeds is not None and len(seeds):
                d = seed_distance(b.zero_state, seeds)
                if d.min() <= seed_tol:
                    seed_of[b.equilibrium] = int(np.argmin(d))
    return Census(float(value_star), x_eq, comp, reach, seed_of, tuple(branches), cr, edges,
                  float(tol))


# ------------------------------------------------------------------ the F-16
def _x8(state, V_e, V_ref: float) -> np.ndarray:
    """Branch states (N, 10) at own V_e → multistart unknowns X (N, 8) at V_ref (canonical)."""
    v = np.asarray(V_e, float) / V_ref
    x = np.concatenate([v[:, None], state[:, 1:3], state[:, 3:6] * v[:, None], state[:, 8:10]],
                       axis=1)
    finite = np.all(np.isfinite(x), axis=1)
    x[finite] = eq.canonical(x[finite])
    return x


def _fold_list(b) -> tuple:
    """Folds named by what turns: ``thrust_fold`` (the curve turns in T: a core fold of a
    thrust branch, or a real eigenvalue through 0 on a C_W/V_e branch) or
    ``<parameter>_fold`` (a core fold of a C_W/V_e branch)."""
    kind = lambda p: ("thrust_fold" if p.kind == "thrust_fold" or b.parameter == "thrust_N"
                      else f"{b.parameter}_fold")
    return tuple((kind(p), p.index + 0.5, float(p.T_N), float(p.V_e_mps)) for p in b.special
                 if p.kind in FOLD_KINDS)


def _run_settings(base: EquilibriumContinuationSettings, s: CensusSettings, parameter: str,
                  aircraft) -> EquilibriumContinuationSettings:
    arc = dataclasses.replace(base.arclength, max_steps=s.max_steps, ds_max=s.ds_max,
                              ds=min(base.arclength.ds, s.ds_max), direction=1)
    T_max_N = aircraft.T_max_N
    lo, hi = {"thrust_N": (s.thrust_min_frac * T_max_N, s.thrust_max_frac * T_max_N),
              "C_W": (0.0, float(aircraft.CW_from_speed(s.V_min_mps))),
              "V_e_mps": (s.V_min_mps, s.V_max_mps)}[parameter]
    return dataclasses.replace(base, parameter=parameter, param_min=lo, param_max=hi,
                               hold="speed", both_directions=True, stop_on_leaving=False,
                               V_min_mps=s.V_min_mps, V_max_mps=max(s.V_max_mps, s.V_min_mps + 1),
                               start="multistart", runs=(), arclength=arc)


def census_branch(problem, x8, k: int, V_ref: float, u_deg, parameter: str,
                  run: EquilibriumContinuationSettings) -> CensusBranch:
    """Continue multistart equilibrium k (X at V_ref) in ``parameter`` both ways."""
    start = start_from_cluster(problem.aircraft, x8, V_ref, u_deg, label=f"m{k}",
                               description=f"multistart equilibrium {k}")
    b = continue_from(problem, start, run, label=f"{parameter}@m{k}")
    ends = [i for i in (0, len(b) - 1) if len(b) and b.C_W[i] == 0.0]
    return CensusBranch(b.label, k, parameter, b.T_N, _x8(b.state, b.V_e_mps, V_ref),
                        _fold_list(b), bool(ends),
                        b.state[ends[0], 1:8].copy() if ends else np.zeros(0), b.end_reason)


def _seed_distance(y7, seeds) -> np.ndarray:
    scale = np.array([0.1, 0.1, 0.01, 0.01, 0.01])
    return np.max(np.abs((np.asarray(seeds)[:, :5] - np.asarray(y7)[:5]) / scale), axis=1)


def aircraft_census(problem, x8, V_ref: float, u_deg, thrust_N: float, settings: CensusSettings,
                    base: EquilibriumContinuationSettings, *, refine=None, seeds=None,
                    progress: Callable[[], None] | None = None) -> Census:
    """The census of the F-16's multistart equilibria X (K, 8) at V_ref, controls ``u_deg``
    and thrust ``thrust_N``: branches in thrust and in ``settings.speed_parameter`` from
    each (``base``: the arclength settings of ``[continuation]``), matched at T* with the
    multistart's distance (``refine``: :func:`eqscan.multistart.run.refiner`), C_W = 0
    ends compared with the scan's seeds y7 (S, 7) when given."""
    x8 = np.asarray(x8, float).reshape(-1, 8)
    branches = []
    for parameter in ("thrust_N", settings.speed_parameter):
        run = _run_settings(base, settings, parameter, problem.aircraft)
        for k in range(len(x8)):
            branches.append(census_branch(problem, x8[k], k, V_ref, u_deg, parameter, run))
            if progress is not None:
                progress()
    tol = settings.match_tol if refine is not None else 0.05
    return census_connectivity(x8, branches, thrust_N, distance=distances, tol=tol,
                               refine=refine, canonical=eq.canonical, seeds=seeds,
                               seed_distance=_seed_distance)
