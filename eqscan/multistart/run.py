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

import numpy as np

from eqscan._settings import ConfigError, check_settings, setting
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import Aircraft
from eqscan.multistart import equilibrium as eq
from eqscan.multistart.cluster import cluster_states, is_symmetric
from eqscan.multistart.starts import MultistartGrid, StartChunks, grid_starts, sobol_starts
from eqscan.solve.batched import BatchSettings, solve_batch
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
    chunk_size: int = setting(16384, lo=1, hi=1 << 26, doc="starts per checkpointed chunk")
    cluster_tol: float = setting(1e-4, lo=1e-12, hi=1.0,
                                 doc="same equilibrium: max |dX / X_SCALE| <= this")
    symmetric_tol: float = setting(0.05, lo=0.0, hi=10.0,
                                   doc="symmetric: |beta|, |p_hat|, |r_hat| / X_SCALE <= this")
    unstable_tol: float = setting(1e-9, lo=0.0, hi=1.0, unit="1/t_hat",
                                  doc="unstable eigenvalue: Re > this")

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
    or None. Units and names label the file.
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


def aircraft_system(aero: AeroModel, aircraft: Aircraft, controls_deg,
                    settings: MultistartSettings) -> System:
    """The F-16 equilibrium problem of :mod:`eqscan.multistart.equilibrium`."""
    V_ref = settings.reference_speed_mps
    pb = eq.make_problem(aero, aircraft, controls_deg, settings.thrust_fraction, V_ref)
    return System(eq.residual, (pb,), eq.X_SCALE,
                  lambda s: eq.starts_to_unknowns(s, aircraft, V_ref), eq.in_range,
                  eq.canonical, periodic=(6, 7), symmetric_index=(2, 3, 5),
                  unknown_names=eq.UNKNOWN_NAMES, unknown_units=eq.UNKNOWN_UNITS)


# ------------------------------------------------------------------ solving
class _Cursor:
    """Chunks of a re-iterable start source, fetched in increasing order in one pass."""

    def __init__(self, source: StartChunks):
        self._source, self._it, self._next = source, iter(source), 0

    def get(self, i: int) -> np.ndarray:
        if i < self._next:
            self._it, self._next = iter(self._source), 0
        while self._next < i:
            next(self._it)
            self._next += 1
        self._next += 1
        return next(self._it)


def _as_chunks(starts, chunk_size: int) -> StartChunks:
    if isinstance(starts, StartChunks):
        return starts
    arr = np.asarray(starts, dtype=float)
    return StartChunks(lambda lo, hi: arr[lo:hi], arr.shape[0], chunk_size,
                       tuple(f"c{j}" for j in range(arr.shape[1])))


def warm_up(system: System, solve: BatchSettings, start) -> float:
    """Compile the solver for ``system`` (one start); returns the wall time (s)."""
    t0 = time.perf_counter()
    x0 = system.to_unknowns(np.asarray(start, dtype=float).reshape(1, -1))
    solve_batch(system.residual, x0, system.args, settings=solve, in_range=system.in_range,
                x_scale=system.x_scale)
    return time.perf_counter() - t0


class MultistartJob:
    """The chunks of one multistart, computable one by one (the orchestrator checkpoints
    them), then finished: ``finish(blocks)`` classifies all starts (:func:`classify`).

    ``starts`` is an (N, d) array or a :class:`StartChunks` in chunks of
    ``settings.chunk_size``; each block is one ``solve_batch`` call on the same compiled
    pool, with ``starts``, ``x``, ``status``, ``iterations`` and ``residual`` per start.
    ``describe(out)``, when given, adds model-specific columns to the finished result.
    With several ``devices`` each chunk is split over them, one pool each
    (:func:`eqscan.solve.sharded.solve_batch_on_devices`: the same bits as one device).
    """

    def __init__(self, system: System, starts, settings: MultistartSettings,
                 describe: Callable[[dict], None] | None = None, devices=()):
        self.system, self.settings, self.describe = system, settings, describe
        self.devices = list(devices)
        self.source = _as_chunks(starts, settings.chunk_size)
        if self.source.chunk != settings.chunk_size and isinstance(starts, StartChunks):
            raise ValueError(f"MultistartJob: starts come in chunks of {self.source.chunk}, "
                             f"settings.chunk_size = {settings.chunk_size}")
        self._cursor = _Cursor(self.source)
        self._compile_s = 0.0
        self._t0: float | None = None

    @property
    def n_blocks(self) -> int:
        return self.source.n_chunks

    def compute_block(self, i: int) -> dict[str, np.ndarray]:
        """Solve chunk i (the first call also compiles the solver, timed apart)."""
        if self._t0 is None:
            self._compile_s = warm_up(self.system, self.settings.solve,
                                      next(iter(_as_chunks(self.source, 1)))[0])
            self._t0 = time.perf_counter()
        s = self._cursor.get(i)
        r = solve_batch_on_devices(self.system.residual, self.system.to_unknowns(s),
                                   self.system.args, devices=self.devices,
                                   settings=self.settings.solve, in_range=self.system.in_range,
                                   x_scale=self.system.x_scale)
        return {"starts": s, "x": r.x, "status": r.status, "iterations": r.iterations,
                "residual": r.residual_norm}

    def finish(self, blocks: list[dict]) -> dict:
        """``{"per_start", "clusters", "status_counts", "timing"}`` (plus ``describe``'s)."""
        t_solved = time.perf_counter()
        per_start = {k: np.concatenate([np.asarray(b[k]) for b in blocks]) for k in blocks[0]}
        per_start["status"] = per_start["status"].astype(np.int8)
        clusters = classify(self.system, per_start, self.settings)
        n = per_start["x"].shape[0]
        solve_s = t_solved - self._t0 if self._t0 is not None else 0.0
        timing = {"compile_s": self._compile_s, "solve_s": solve_s,
                  "classify_s": time.perf_counter() - t_solved, "n_starts": n,
                  "solves_per_s": n / solve_s if solve_s > 0 else 0.0}
        timing.update(vmapped_loop_cost(per_start["iterations"], self.settings.solve.pool_size))
        out = {"per_start": per_start, "clusters": clusters,
               "status_counts": status_counts(per_start["status"]), "timing": timing,
               "unknown_names": self.system.unknown_names,
               "unknown_units": self.system.unknown_units}
        if self.describe is not None:
            self.describe(out)
        return out

    def run(self, progress=None) -> dict:
        """Every block in memory, then :meth:`finish` (no checkpoints).
        ``progress(done, total)`` counts blocks."""
        blocks = []
        for i in range(self.n_blocks):
            blocks.append(self.compute_block(i))
            if progress is not None:
                (progress.as_callback() if hasattr(progress, "as_callback") else progress)(
                    i + 1, self.n_blocks)
        return self.finish(blocks)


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
    controls_deg = np.asarray(controls, dtype=float).reshape(3)
    system = aircraft_system(aero, aircraft, controls_deg, settings)
    thrust_N = settings.thrust_fraction * aircraft.T_max_N

    def describe(out: dict) -> None:
        t0 = time.perf_counter()
        describe_clusters(out["clusters"], aero, aircraft, controls_deg, thrust_N, settings)
        out["timing"]["eigen_s"] = time.perf_counter() - t0
        out.update(thrust_N=thrust_N, T_max_N=aircraft.T_max_N, controls_deg=controls_deg,
                   reference_speed_mps=settings.reference_speed_mps, settings=settings,
                   start_names=tuple(eq.START_NAMES), start_units=eq.START_UNITS)

    return MultistartJob(system, settings.starts(chunk=settings.chunk_size), settings, describe,
                         devices)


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
        r = solve_batch(system.residual, np.asarray(x, dtype=float), system.args,
                        settings=settings.solve, in_range=system.in_range,
                        x_scale=system.x_scale)
        return r.x, r.status == Status.CONVERGED
    return refine
