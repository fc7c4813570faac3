"""The 6-D multistart: every equilibrium of the complete model at given controls and thrust.

Pipeline (one way): starts (grid or Sobol', :class:`~eqscan.multistart.starts.MultistartGrid`)
→ unknowns X → chunks of ``chunk_size`` starts through :func:`eqscan.solve.batched.solve_batch`
(a refilled pool of lanes)
→ per-start final X, status, iterations, residual → converged states in canonical attitude
→ symmetric ones (β = p = r = 0 within ``symmetric_tol``) flagged → clustered into unique
equilibria (:func:`eqscan.multistart.cluster.cluster_states`, Chebyshev distance in X /
X_SCALE ≤ ``cluster_tol``, angles wrapped) with basin counts → for the aircraft: SI
values, eigenvalues and stability of the complete 10th-order model.

The core (:class:`MultistartJob`, :func:`classify`) sees the problem only through a
:class:`System`, so a manufactured residual runs through the same code as the F-16.
A :class:`MultistartJob` is shaped like the scan's :class:`~eqscan.scan.driver.ScanJob`:
``compute_block(i)`` solves chunk i, ``finish(blocks)`` classifies; the orchestrator
(:mod:`eqscan.study`) checkpoints the blocks in between, so this package does no I/O.
Memory: the solver holds ``pool_size`` lanes; the per-start results take
(d + n + 3) · 8 bytes per start (≈ 140 B for the aircraft: 1.4 GB at 10⁷ starts).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._settings import ConfigError, check_settings, setting
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft
from eqscan.multistart import equilibrium as eq
from eqscan.multistart.cluster import cluster_states, is_symmetric
from eqscan.multistart.deflation import DeflationSettings
from eqscan.multistart.starts import MultistartGrid, StartChunks, grid_starts, sobol_starts
from eqscan.solve.batched import BatchSettings
from eqscan.solve.sharded import solve_batch_on_devices
from eqscan.solve.status import Status, status_counts


def _default_grid() -> MultistartGrid:
    # 6 speeds x 7 α x 5 β x 7 signed rates (0, ±0.5, ±1, ±1.5 rad/s) x 5 θ x 10 φ = 73,500
    return MultistartGrid(v_range_ft_s=(150.0, 650.0), omega_range_rad_s=(0.0, 1.5),
                          omega_count=4)


@dataclass(frozen=True)
class MultistartSettings:
    """Settings of :func:`run_multistart` (TOML table ``[multistart]``)."""

    thrust_fraction: float = setting(0.2, lo=-1.0, hi=2.0, doc="T / T_max (T_max: aircraft.T_max_N)")
    reference_speed_mps: float = setting(eq.REFERENCE_SPEED_MPS, lo=1.0, hi=1000.0, unit="m/s",
                                         doc="V_ref of the unknowns (results do not depend on it)")
    grid: MultistartGrid = field(default_factory=_default_grid)
    omega_sense: str = setting("both", choices=("both", "positive"),
                               doc="both: the rate axis runs over -hi..hi (2 count - 1 points "
                                   "when lo = 0, the mirror of the |omega| grid)")
    solve: BatchSettings = field(default_factory=BatchSettings)
    chunk_size: int = setting(65536, lo=1, hi=1 << 26,
                              doc="starts per checkpointed chunk (each chunk ends with the "
                                  "pool's tail: larger chunks keep more lanes busy)")
    cluster_tol: float = setting(1e-4, lo=1e-12, hi=1.0,
                                 doc="same equilibrium: max |dX / X_SCALE| <= this")
    symmetric_tol: float = setting(0.05, lo=0.0, hi=10.0,
                                   doc="symmetric: |beta|, |p_hat|, |r_hat| / X_SCALE <= this")
    unstable_tol: float = setting(1e-9, lo=0.0, hi=1.0, unit="1/t_hat",
                                  doc="unstable eigenvalue: Re > this")
    deflation: DeflationSettings = field(default_factory=DeflationSettings)

    def __post_init__(self):
        check_settings(self, "multistart.")
        if self.omega_sense == "both" and self.grid.omega_range_rad_s[1] <= 0:
            raise ConfigError(f"multistart.grid.omega_range_rad_s = "
                              f"{self.grid.omega_range_rad_s!r}: omega_sense = 'both' "
                              f"needs hi > 0")

    def start_ranges(self) -> dict[str, tuple[float, float, int]]:
        """The grid box, with the signed rate axis of ``omega_sense`` (see the field doc)."""
        r = dict(self.grid.ranges())
        lo, hi, m = r["omega_rad_s"]
        if self.omega_sense == "both":
            r["omega_rad_s"] = (-hi, hi, 2 * m - 1 if lo == 0 else 2 * m)
        return r

    @property
    def n_starts(self) -> int:
        if self.grid.kind == "sobol":
            return self.grid.n_sobol
        return int(np.prod([spec[2] for spec in self.start_ranges().values()]))

    def starts(self, chunk: int | None = None) -> np.ndarray | StartChunks:
        """(N, 6) starts in the columns ``MultistartGrid.NAMES`` (rate signed)."""
        if self.grid.kind == "grid":
            return grid_starts(self.start_ranges(), chunk=chunk)
        return sobol_starts(self.start_ranges(), self.grid.n_sobol, self.grid.seed, chunk=chunk)


# ------------------------------------------------------------------ the problem, abstractly
@dataclass(frozen=True)
class System:
    """What the multistart core needs to know about one square system f(X) = 0.

    ``residual(X, *args)`` is a pure JAX function (n,) -> (n,); keep the same object
    between calls to reuse the compiled solver. ``to_unknowns`` maps an (m, d) block of
    starts to (m, n) unknowns (host). ``canonical`` maps (m, n) converged states to one
    representative each (e.g. attitude ranges); ``periodic`` lists the 2π-periodic
    unknowns (wrapped distance when clustering); ``symmetric_index`` = (β, p, r) columns,
    or None. Units and names label the file. ``case_args`` (a tuple of PyTrees with a
    leading case axis) and ``case`` pick one case of a family: ``residual`` is then called
    as ``residual(X, *args, *case_args[case])`` (:func:`eqscan.solve.batched.solve_batch`),
    and the systems of one family, differing only in ``case``, share one lane pool.
    """

    residual: Callable
    args: tuple
    x_scale: np.ndarray
    to_unknowns: Callable[[np.ndarray], np.ndarray]
    in_range: Callable | None = None
    canonical: Callable[[np.ndarray], np.ndarray] = lambda x: np.asarray(x, dtype=float)
    periodic: tuple[int, ...] = ()
    symmetric_index: tuple[int, int, int] | None = None
    unknown_names: tuple[str, ...] = ()
    unknown_units: tuple[str, ...] = ()
    case_args: tuple = ()
    case: int = 0

    @property
    def case_residual_args(self) -> tuple:
        """The arguments after X of ``residual`` for this system's own case:
        ``residual(X, *system.case_residual_args)`` is its f(X)."""
        return (*self.args, *jax.tree.map(lambda a: a[self.case], self.case_args))

    def solve(self, x0, settings: BatchSettings, case=None, devices=()):
        """:func:`solve_batch` from unknowns ``x0`` (N, n); ``case`` (N,) defaults to this
        system's case for every start; split over ``devices`` when several are given
        (:func:`~eqscan.solve.sharded.solve_batch_on_devices`, the same bits)."""
        case = np.full(len(x0), self.case) if case is None else case
        return solve_batch_on_devices(self.residual, x0, self.args, devices=devices,
                                      settings=settings, in_range=self.in_range,
                                      x_scale=self.x_scale, case_args=self.case_args,
                                      case=case)


def aircraft_system(aero: AeroModel, aircraft: Aircraft, controls_deg,
                    settings: MultistartSettings) -> System:
    """The F-16 equilibrium problem of :mod:`eqscan.multistart.equilibrium` (one case)."""
    V_ref = settings.reference_speed_mps
    params = eq.case_params(aircraft, controls_deg, settings.thrust_fraction, V_ref)
    return aircraft_systems(aero, [aircraft], [params], V_ref)[0]


def aircraft_systems(aero: AeroModel, aircraft: list[Aircraft], params: list,
                     reference_speed_mps: float) -> list[System]:
    """One system per case (``aircraft[k]``, :class:`~eqscan.multistart.equilibrium.
    CaseParams` ``params[k]``), sharing the residual and the stacked case parameters."""
    stacked = (jax.tree.map(lambda *leaves: jnp.asarray(np.stack(leaves)), *params),)
    args = (aero,)
    return [System(eq.residual_case, args, eq.X_SCALE,
                   lambda s, a=a: eq.starts_to_unknowns(s, a, reference_speed_mps),
                   eq.in_range, eq.canonical, periodic=(6, 7), symmetric_index=(2, 3, 5),
                   unknown_names=eq.UNKNOWN_NAMES, unknown_units=eq.UNKNOWN_UNITS,
                   case_args=stacked, case=k) for k, a in enumerate(aircraft)]


# ------------------------------------------------------------------ solving
def _as_chunks(starts, chunk_size: int) -> StartChunks:
    if isinstance(starts, StartChunks):
        return starts
    arr = np.asarray(starts, dtype=float)
    return StartChunks(lambda lo, hi: arr[lo:hi], arr.shape[0], chunk_size,
                       tuple(f"c{j}" for j in range(arr.shape[1])))


def warm_up(system: System, solve: BatchSettings, start) -> float:
    """Compile the solver for ``system`` (one start); returns the wall time (s)."""
    t0 = time.perf_counter()
    system.solve(system.to_unknowns(np.asarray(start, dtype=float).reshape(1, -1)), solve)
    return time.perf_counter() - t0


class MultistartJob:
    """The chunks of one multistart, computable one by one (the orchestrator checkpoints
    them), then finished: ``finish(blocks)`` classifies all starts (:func:`classify`).

    ``starts`` is an (N, d) array or a :class:`StartChunks` in chunks of
    ``settings.chunk_size``. ``system`` is one :class:`System`, or a list of the systems of
    one family (same residual and case parameters, different ``case``): every case then
    runs from the same N starts, all of them in one lane pool, and the blocks are chunks of
    the case-major sequence of the C·N (case, start) pairs. Each block is one
    ``solve_batch`` call with ``starts``, ``x``, ``status``, ``iterations``, ``residual``
    and ``case`` (position in the list) per pair. ``describe(out, k)``, when given, adds
    model-specific columns to case k's finished result. With several ``devices`` each
    chunk is split over them, one pool each
    (:func:`eqscan.solve.sharded.solve_batch_on_devices`: the same bits as one device).
    """

    def __init__(self, system: System | list[System], starts, settings: MultistartSettings,
                 describe: Callable[[dict, int], None] | None = None, devices=()):
        self.systems = [system] if isinstance(system, System) else list(system)
        self.system, self.settings, self.describe = self.systems[0], settings, describe
        _check_family(self.systems)
        self.devices = list(devices)
        self.source = _as_chunks(starts, settings.chunk_size)
        if self.source.chunk != settings.chunk_size and isinstance(starts, StartChunks):
            raise ValueError(f"MultistartJob: starts come in chunks of {self.source.chunk}, "
                             f"settings.chunk_size = {settings.chunk_size}")
        self._total = self.source.n_total * len(self.systems)
        self._compile_s = 0.0
        self._t0: float | None = None

    @property
    def n_blocks(self) -> int:
        return -(-self._total // self.settings.chunk_size)

    def compute_block(self, i: int) -> dict[str, np.ndarray]:
        """Solve chunk i (the first call also compiles the solver, timed apart)."""
        if self._t0 is None:
            self._compile_s = warm_up(self.system, self.settings.solve,
                                      self.source.rows(0, 1)[0])
            self._t0 = time.perf_counter()
        n, m = self.source.n_total, self.settings.chunk_size
        lo, hi = i * m, min((i + 1) * m, self._total)
        starts, x0, case, pos = [], [], [], []
        for k in range(lo // n, (hi - 1) // n + 1):
            a, b = max(lo - k * n, 0), min(hi - k * n, n)
            starts.append(self.source.rows(a, b))
            x0.append(self.systems[k].to_unknowns(starts[-1]))
            case.append(np.full(b - a, self.systems[k].case))
            pos.append(np.full(b - a, k))
        r = self.system.solve(np.concatenate(x0), self.settings.solve, np.concatenate(case),
                              devices=self.devices)
        return {"starts": np.concatenate(starts), "x": r.x, "status": r.status,
                "iterations": r.iterations, "residual": r.residual_norm,
                "case": np.concatenate(pos)}

    def finish(self, blocks: list[dict]) -> dict:
        """The single case's ``{"per_start", "clusters", "status_counts", "timing"}``
        (plus ``describe``'s); :meth:`finish_cases` for a family."""
        if len(self.systems) != 1:
            raise ValueError(f"MultistartJob.finish: {len(self.systems)} cases, use "
                             f"finish_cases")
        return self.finish_cases(blocks)[0]

    def finish_cases(self, blocks: list[dict]) -> list[dict]:
        """:meth:`finish`'s dict for every case, in the order of the systems. Each case's
        ``timing`` holds the job's compile time, its share of the solve time (by its
        lane-iterations) and the job's rate ``solves_per_s``."""
        t_solved = time.perf_counter()
        solve_s = t_solved - self._t0 if self._t0 is not None else 0.0
        flat = {k: np.concatenate([np.asarray(b[k]) for b in blocks]) for k in blocks[0]}
        pos = flat.pop("case")
        work = np.bincount(pos, weights=flat["iterations"] + 1.0, minlength=len(self.systems))
        if np.any(np.diff(pos) < 0):
            raise ValueError("MultistartJob.finish_cases: blocks out of order")
        bounds = np.searchsorted(pos, np.arange(len(self.systems) + 1))   # case-major runs
        out = []
        for k, system in enumerate(self.systems):
            t0 = time.perf_counter()
            per_start = {key: v[bounds[k]:bounds[k + 1]] for key, v in flat.items()}
            per_start["status"] = per_start["status"].astype(np.int8)
            clusters = classify(system, per_start, self.settings)
            timing = {"compile_s": self._compile_s,
                      "solve_s": solve_s * work[k] / max(work.sum(), 1.0),
                      "classify_s": time.perf_counter() - t0,
                      "n_starts": per_start["x"].shape[0],
                      "solves_per_s": pos.size / solve_s if solve_s > 0 else 0.0}
            timing.update(vmapped_loop_cost(per_start["iterations"],
                                            self.settings.solve.pool_size))
            res = {"per_start": per_start, "clusters": clusters,
                   "status_counts": status_counts(per_start["status"]), "timing": timing,
                   "unknown_names": system.unknown_names,
                   "unknown_units": system.unknown_units}
            if self.describe is not None:
                self.describe(res, k)
            out.append(res)
        return out

    def run(self, progress=None) -> dict | list[dict]:
        """Every block in memory, then :meth:`finish` (one case) or :meth:`finish_cases`
        (no checkpoints). ``progress(done, total)`` counts blocks."""
        blocks = []
        for i in range(self.n_blocks):
            blocks.append(self.compute_block(i))
            if progress is not None:
                (progress.as_callback() if hasattr(progress, "as_callback") else progress)(
                    i + 1, self.n_blocks)
        return self.finish(blocks) if len(self.systems) == 1 else self.finish_cases(blocks)


def _check_family(systems: list[System]) -> None:
    """The systems of one job must differ in their case only (one compiled pool)."""
    first = systems[0]
    for s in systems[1:]:
        same = (s.residual is first.residual and s.args is first.args
                and s.case_args is first.case_args and s.in_range is first.in_range
                and np.array_equal(s.x_scale, first.x_scale))
        if not same:
            raise ValueError("MultistartJob: the systems of one job must share residual, "
                             "args, case_args, in_range and x_scale (only case differs)")

def solve_starts(system: System, starts, settings: MultistartSettings, *,
                 progress=None) -> dict:
    """Per start: ``x`` (N, n), ``status`` (N,) int8 ``Status``, ``iterations`` (N,),
    ``residual`` (N,) max |f|, ``starts`` (N, d), and ``solve_s`` (wall time, compilation
    excluded): the blocks of a :class:`MultistartJob`, unclassified."""
    job = MultistartJob(system, starts, settings)
    blocks = []
    for i in range(job.n_blocks):
        blocks.append(job.compute_block(i))
        if progress is not None:
            progress(i + 1, job.n_blocks)
    out = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    out["status"] = out["status"].astype(np.int8)
    del out["case"]
    out["solve_s"] = time.perf_counter() - job._t0
    return out


# ------------------------------------------------------------------ classification
def _scaled(system: System, x) -> np.ndarray:
    return np.asarray(x, dtype=float) / system.x_scale


def _wrapped_distance(system: System, a, b) -> np.ndarray:
    """Chebyshev distance in X / x_scale, periodic unknowns wrapped to (−π, π]."""
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    for j in system.periodic:
        d[..., j] = eq.wrap_angle(d[..., j])
    return np.max(np.abs(d / system.x_scale), axis=-1)


def _cluster_coords(system: System, x) -> tuple[np.ndarray, np.ndarray]:
    """Coordinates and scales to cluster in: each periodic unknown a (scale s) becomes
    (sin a, cos a) with scale s, so states either side of the ±π cut stay close (for a
    small difference δ the embedding moves by at most |δ|)."""
    x = np.asarray(x, dtype=float)
    keep = [j for j in range(x.shape[1]) if j not in system.periodic]
    cols = [x[:, keep]] + [f(x[:, [j]]) for j in system.periodic for f in (np.sin, np.cos)]
    scale = np.concatenate([system.x_scale[keep]] + [system.x_scale[[j, j]]
                                                      for j in system.periodic])
    return np.concatenate(cols, axis=1), scale


def classify(system: System, per_start: dict, settings: MultistartSettings) -> dict:
    """Unique equilibria of the converged starts; adds ``cluster`` (N,) (−1: none) and
    ``symmetric`` (N,) to ``per_start`` and returns the cluster table.

    Converged states are mapped by ``system.canonical`` and clustered (module docstring).
    Each cluster is represented by its member with the smallest residual (ties: lowest
    start index), so the reported state is a converged one. Columns: ``x`` (K, n),
    ``count`` (basin size), ``representative`` (start index), ``residual``, ``spread``
    (largest scaled distance of a member from the representative), ``symmetric``.
    Clusters are ordered by descending count, ties by the representative's state.
    """
    conv = np.flatnonzero(per_start["status"] == Status.CONVERGED)
    xc = system.canonical(per_start["x"][conv])
    n_starts, n = per_start["x"].shape
    per_start["cluster"] = np.full(n_starts, -1, np.int64)
    per_start["symmetric"] = np.zeros(n_starts, bool)
    if system.symmetric_index is not None and conv.size:
        per_start["symmetric"][conv] = is_symmetric(_scaled(system, xc), *system.symmetric_index,
                                                    settings.symmetric_tol)
    if conv.size == 0:
        return {"x": np.zeros((0, n)), "count": np.zeros(0, np.int64),
                "representative": np.zeros(0, np.int64), "residual": np.zeros(0),
                "spread": np.zeros(0), "symmetric": np.zeros(0, bool)}
    raw, _, _ = cluster_states(*_cluster_coords(system, xc), settings.cluster_tol)
    return _cluster_table(system, per_start, conv, xc, raw)


def _cluster_table(system, per_start, conv, xc, raw) -> dict:
    """Representatives, counts and order of the clusters ``raw`` (labels of ``conv``)."""
    res = per_start["residual"][conv]
    groups = [np.flatnonzero(raw == k) for k in np.unique(raw)]     # positions in conv
    reps = np.array([g[np.lexsort((conv[g], res[g]))[0]] for g in groups])
    counts = np.array([g.size for g in groups])
    order = np.lexsort(tuple(xc[reps, j] for j in reversed(range(xc.shape[1]))) + (-counts,))
    for new, k in enumerate(order):
        per_start["cluster"][conv[groups[k]]] = new
    spread = np.array([_wrapped_distance(system, xc[groups[k]], xc[reps[k]]).max()
                       for k in order])
    reps = reps[order]
    return {"x": xc[reps], "count": counts[order], "representative": conv[reps],
            "residual": res[reps], "spread": spread,
            "symmetric": per_start["symmetric"][conv[reps]]}


def run_core(system: System, starts, settings: MultistartSettings, *, progress=None) -> dict:
    """Solve and classify in memory (the model-independent multistart):
    :meth:`MultistartJob.finish`'s dict."""
    return MultistartJob(system, starts, settings).run(progress)


def vmapped_loop_cost(iterations, batch: int) -> dict:
    """Lane-iterations of a plain vmapped while-loop over batches of ``batch`` starts (each
    batch runs until its slowest start stops) against those the refilled pool spends
    (≈ one per iteration of each start, plus its first evaluation)."""
    it = np.asarray(iterations, dtype=np.int64) + 1
    pad = (-it.size) % batch
    per_batch = np.concatenate([it, np.zeros(pad, np.int64)]).reshape(-1, batch)
    vmapped = int(per_batch.max(axis=1).sum() * batch)
    useful = int(it.sum())
    return {"lane_iterations_pool": useful, "lane_iterations_vmapped": vmapped,
            "vmapped_waste_fraction": 1.0 - useful / vmapped if vmapped else 0.0}


# ------------------------------------------------------------------ the aircraft
def multistart_job(aero: AeroModel, aircraft: Aircraft, controls,
                   settings: MultistartSettings = MultistartSettings(),
                   devices=()) -> MultistartJob:
    """The F-16 multistart at ``controls`` (δa, δe, δr deg) and T = thrust_fraction · T_max,
    from ``settings.n_starts`` starts (module docstring), as blocks to compute.

    Its ``finish`` returns the core's dict plus ``clusters`` columns in SI (``V_mps``,
    ``p_radps``, ``q_radps``, ``r_radps``), the complete-model eigenvalues ``eig`` (K, 10)
    in 1/t̂ at each equilibrium's own speed and ``eig_per_s`` (1/s), ``n_unstable``,
    ``stable``, the residuals of ``eom.rhs`` (``residual_rhs``: max over the ten rows), and
    the run's constants (``thrust_N``, ``reference_speed_mps``, ``controls_deg``).
    ``devices``: local devices to split each chunk over (:class:`MultistartJob`).
    """
    from eqscan.multistart.cases import Cases, multistart_cases_job   # cases builds on run
    cases = Cases.single(controls, settings.thrust_fraction)
    return multistart_cases_job(aero, aircraft, cases, settings, devices).job


def describe_case(out: dict, aero, aircraft: Aircraft, controls_deg, settings:
                  MultistartSettings) -> None:
    """What :func:`multistart_job`'s ``finish`` adds to the core's dict of one case, whose
    settings (``settings.thrust_fraction`` included) and aircraft are given."""
    t0 = time.perf_counter()
    thrust_N = settings.thrust_fraction * aircraft.T_max_N
    describe_clusters(out["clusters"], aero, aircraft, controls_deg, thrust_N, settings)
    out["timing"]["eigen_s"] = time.perf_counter() - t0
    out.update(thrust_N=thrust_N, T_max_N=aircraft.T_max_N, controls_deg=controls_deg,
               reference_speed_mps=settings.reference_speed_mps, settings=settings,
               start_names=tuple(eq.START_NAMES), start_units=eq.START_UNITS)


def run_multistart(aero: AeroModel, aircraft: Aircraft, controls, settings: MultistartSettings
                   = MultistartSettings(), progress=None) -> dict:
    """Every equilibrium of the complete F-16 model, in memory: :func:`multistart_job` run
    block after block (:mod:`eqscan.study` checkpoints the same blocks instead)."""
    return multistart_job(aero, aircraft, controls, settings).run(progress)


def describe_clusters(clusters: dict, aero, aircraft, controls_deg, thrust_N,
                      settings: MultistartSettings) -> None:
    """Add SI columns, eigenvalues and stability, and the ``eom.rhs`` residual (in place)."""
    V_ref = settings.reference_speed_mps
    x = clusters["x"]
    clusters.update(eq.to_si(x, aircraft, V_ref))
    ev, per_s = eq.eigenvalues(aero, aircraft, x, controls_deg, thrust_N, V_ref)
    clusters["eig"], clusters["eig_per_s"] = ev, ev * per_s[:, None]
    clusters["n_unstable"] = np.sum(ev.real > settings.unstable_tol, axis=1).astype(np.int64)
    clusters["stable"] = clusters["n_unstable"] == 0
    pb = eq.make_problem(aero, aircraft, controls_deg, settings.thrust_fraction, V_ref)
    clusters["residual_rhs"] = np.max(np.abs(eq.complete_rhs_rows(x, pb)), axis=1)


def refiner(system: System, settings: MultistartSettings) -> Callable:
    """``x (M, n) -> (x, converged)``: the multistart's own solver (same compiled pool) from
    approximate states, e.g. branch points interpolated in thrust for the cross-check."""
    def refine(x):
        r = system.solve(np.asarray(x, dtype=float), settings.solve)
        return r.x, r.status == Status.CONVERGED
    return refine
