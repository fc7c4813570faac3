"""The atlas core: every equilibrium at every case of a grid, multistart + neighbour tracking.

The problem is seen only through an :class:`AtlasFamily` (a :class:`~eqscan.multistart.run.System`
per case, a way to blend two cases' traced data, and a multistart), so a manufactured family
runs through the same code as the F-16 (:mod:`eqscan.atlas.f16`).

Algorithm (docs/atlas.md). Cases lie on a grid of named dimensions; two cases are
neighbours when their indices differ by one along one dimension. A *pass*:

1. a multistart at the pass's cases (:func:`eqscan.atlas.settings.multistart_cases`, then the
   cases where a continuation failed);
2. *rounds* until nothing is pending: for every case j and every equilibrium x of a
   neighbour i not yet tracked to j (none where x was itself reached by tracking an
   equilibrium of j to i: that pair is known), Newton at j's parameters from x (the batched solver:
   one call for the ``track_group`` targets of a chunk when the family gives its cases as
   one table of data, else one call per j). It is accepted when it converges within ``jump_tol`` (Chebyshev in
   X / x_scale) of x and no other equilibrium of i lands on the same one of j. Otherwise x
   is continued by pseudo-arclength (:func:`eqscan.continuation.arclength.continue_branch`)
   along the segment of the traced data from i (s = 0) to j (s = 1); on the grid's
   parameters, which enter those data affinely (controls, thrust, c.g.), the segment is the
   changing parameter itself. The branch either reaches s = 1 (the equilibrium is present at
   j), or turns at a *fold* (located; the branch comes back to s = 0 on the fold partner),
   or leaves the model's range (``System.in_range``: it does not exist in the model at j,
   as past a fold, so no multistart is asked for), or fails (*unresolved*, counted). A state reached at j, or a fold partner back at i, that
   is not yet in that case's list is added to it, marked as found by continuation.

Each step is a chunk computed from the state after the previous stage only (rounds are
Jacobi sweeps), so the orchestrator can checkpoint chunks and a resumed run is the same run:
:func:`atlas_plan` is a generator that yields :class:`Stage` objects and receives each
stage's chunks; :func:`run_in_memory` drives it without checkpoints.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Callable, Generator
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from eqscan.atlas.settings import AtlasSettings, multistart_cases
from eqscan.continuation.arclength import continue_branch
from eqscan.continuation.branch import EndStatus
from eqscan.continuation.settings import ContinuationSettings
from eqscan.multistart.run import System, _wrapped_distance
from eqscan.solve.batched import BatchSettings, solve_batch
from eqscan.solve.status import Status


class Found(enum.IntEnum):
    """How an equilibrium entered a case's list (stored as ``found_by``)."""

    MULTISTART = 0
    NEWTON = 1        # Newton from a neighbour's equilibrium (one natural-parameter step)
    ARCLENGTH = 2     # pseudo-arclength from a neighbour (or back from a fold)


FOUND_MEANING = {Found.MULTISTART: "multistart", Found.NEWTON: "newton from neighbour",
                 Found.ARCLENGTH: "arclength from neighbour"}


class Outcome(enum.IntEnum):
    """What became of one equilibrium of case i tracked to a neighbour j."""

    NEWTON = 0        # present at j: Newton converged near it
    ARRIVED = 1       # present at j: the arclength continuation reached j
    FOLD = 2          # the branch turns at a fold between i and j (located)
    UNRESOLVED = 3    # the continuation failed
    REVERSE = 4       # present at j: an equilibrium of j was already tracked to this one
    LEFT_RANGE = 5    # the branch leaves the model's range (in_range) between i and j


PRESENT = (Outcome.NEWTON, Outcome.ARRIVED, Outcome.REVERSE)


OUTCOME_MEANING = {Outcome.NEWTON: "present newton", Outcome.ARRIVED: "present arclength",
                   Outcome.FOLD: "ends at fold", Outcome.UNRESOLVED: "unresolved",
                   Outcome.REVERSE: "present reverse",
                   Outcome.LEFT_RANGE: "leaves model range"}


@dataclass(frozen=True)
class AtlasFamily:
    """What the atlas needs of a family of square systems indexed by case.

    ``system_at(j)`` is case j's :class:`~eqscan.multistart.run.System` (the same
    ``residual`` object for every case, its data in ``args``, so nothing recompiles);
    ``blend(args_i, args_j, s)`` (traced) the data at s ∈ [0, 1] on the segment between two
    cases; ``multistart(cases)`` a job over those cases (``n_blocks``, ``compute_block(i)``,
    ``finish(blocks)`` → per case ``{"x": (K, n), "count": (K,)}`` and optionally
    ``"completeness"``, a flat dict of numbers (the multistart's completeness report, carried
    to the file per case); see :class:`PerCaseMultistart`);
    ``describe(j, x)`` per-equilibrium columns of states x (K, n) at case j, at least
    ``stable`` and ``spin`` (bool); ``same_tol`` the distance (X / x_scale) within which
    two states are one equilibrium. ``case_system(j)`` (optional): case j's system in the
    family form of :func:`~eqscan.multistart.run.aircraft_systems` (one residual and one
    table of case data shared by every case, ``case = j``), so the tracking Newton solves
    of many target cases run in one ``solve_batch`` call; None: one call per case.
    """

    system_at: Callable[[int], System]
    blend: Callable
    multistart: Callable[[list[int]], Any]
    describe: Callable[[int, np.ndarray], dict]
    solve: BatchSettings
    same_tol: float
    case_system: Callable[[int], System] | None = None


class PerCaseMultistart:
    """A multistart job with one block per case: ``run_one(j) -> {"x", "count"}``."""

    def __init__(self, cases: list[int], run_one: Callable[[int], dict]):
        self.cases, self.run_one = list(cases), run_one

    @property
    def n_blocks(self) -> int:
        return len(self.cases)

    def compute_block(self, i: int) -> dict:
        return self.run_one(self.cases[i])

    def finish(self, blocks: list[dict]) -> list[dict]:
        return blocks


@dataclass(frozen=True)
class Stage:
    """``n_chunks`` chunks ``compute(i) -> dict of arrays`` named ``name`` (checkpointed).
    ``work`` says what they are as picklable data, so that another process holding the same
    family computes chunk i as :func:`compute_chunk` ``(family, settings, work, i)``:
    ``("multistart", cases)`` (block i of the multistart of those cases) or
    ``("track", groups)`` (:func:`track_group` of ``groups[i]``, a tuple of
    :class:`Target`)."""

    name: str
    n_chunks: int
    compute: Callable[[int], dict]
    unit: str = "cases"
    work: tuple = ()


def compute_chunk(family: AtlasFamily, settings: AtlasSettings, work: tuple, i: int) -> dict:
    """Chunk i of a stage whose ``work`` is given (:class:`Stage`), computed from the
    family: the same arrays as the stage's own ``compute(i)``."""
    kind, data = work
    if kind == "multistart":
        return _multistart_job(family, data).compute_block(i)
    return track_group(_tracker(family, settings), data[i])


def _stage(name: str, n_chunks: int, family: AtlasFamily, settings: AtlasSettings,
           work: tuple) -> Stage:
    """The stage of ``work`` whose chunks are :func:`compute_chunk`'s (here as on a worker)."""
    return Stage(name, n_chunks, functools.partial(compute_chunk, family, settings, work),
                 "chunks", work)


@functools.lru_cache(maxsize=4)
def _multistart_job(family: AtlasFamily, cases: tuple[int, ...]):
    return family.multistart(list(cases))


@functools.lru_cache(maxsize=4)
def _tracker(family: AtlasFamily, settings: AtlasSettings) -> "_Tracker":
    return _Tracker(family, settings)


# ------------------------------------------------------------------ the grid
def neighbours(shape: tuple[int, ...], j: int) -> list[tuple[int, int]]:
    """``[(i, dimension)]`` of case j's grid neighbours, in a fixed order."""
    if not shape:
        return []
    idx = np.unravel_index(j, shape)
    out = []
    for d, n in enumerate(shape):
        for step in (-1, 1):
            k = idx[d] + step
            if 0 <= k < n:
                out.append((int(np.ravel_multi_index(idx[:d] + (k,) + idx[d + 1:], shape)), d))
    return out


class _State:
    """The lists of equilibria per case and the bookkeeping of what was tracked where."""

    def __init__(self, n_cases: int, n: int):
        self.n = n
        self.x = [np.zeros((0, n)) for _ in range(n_cases)]
        self.found = [[] for _ in range(n_cases)]       # Found per equilibrium
        self.source = [[] for _ in range(n_cases)]      # case it was found from (-1)
        self.multistarted: list[int] = []
        self.completeness: dict[int, dict] = {}     # the multistart's report, per case
        self.processed: dict[tuple[int, int], int] = {}
        self.claimed: dict[tuple[int, int], set] = {}
        self.reached: dict[tuple[int, int], dict[int, int]] = {}   # (i, j): {k at j: e at i}
        self.tracks: list[tuple] = []     # (i, e, j, outcome, k or -1)
        self.folds: list[tuple] = []      # (i, e, j, s, x, residual)

    def add(self, j: int, x, found: int, source: int, dist: Callable) -> int:
        """Index of x in case j's list, appended when no equilibrium lies within the tol."""
        if len(self.x[j]):
            d = dist(self.x[j], x)
            k = int(np.argmin(d))
            if d[k] <= 0:
                return k
        self.x[j] = np.vstack([self.x[j], np.asarray(x, float)[None]])
        self.found[j].append(int(found))
        self.source[j].append(int(source))
        return len(self.x[j]) - 1

    def pending(self, shape) -> dict[int, list[tuple[int, int, int]]]:
        """``{j: [(i, first, stop)]}``: equilibria first..stop-1 of i not yet tracked to j."""
        out = {}
        for j in range(len(self.x)):
            todo = [(i, self.processed.get((i, j), 0), len(self.x[i]))
                    for i, _ in neighbours(shape, j)]
            todo = [t for t in todo if t[1] < t[2]]
            if todo:
                out[j] = todo
        return out


# ------------------------------------------------------------------ one chunk: track into j
def _arclength_settings(s: AtlasSettings, tol: float) -> ContinuationSettings:
    return ContinuationSettings(ds=s.arclength_ds, ds_max=s.arclength_ds_max, ds_min=1e-7,
                                max_steps=s.arclength_max_steps, lam_min=0.0, lam_max=1.0,
                                newton_tol=tol, detect_hopf=False, detect_branch_points=False,
                                locate_tol=s.fold_tol)


@functools.lru_cache(maxsize=None)
def _segment_residual(residual: Callable, blend: Callable) -> Callable:
    """``f(x, s, args_i, args_j)``: the residual on the segment between two cases; one object
    per (residual, blend), so the continuation kernel compiles once per process."""
    def f(x, s, args_i, args_j):
        return residual(x, *blend(args_i, args_j, s))
    return f


class _Tracker:
    """Tracks equilibria of neighbours into one case (the chunk computation)."""

    def __init__(self, family: AtlasFamily, settings: AtlasSettings):
        self.family, self.settings = family, settings
        self.segment = _segment_residual(family.system_at(0).residual, family.blend)
        self.arc = _arclength_settings(settings, family.solve.tol)

    def newton(self, requests: list[tuple[int, np.ndarray]]) -> list[tuple]:
        """Newton at case j from each state of x0, for every ``(j, x0)``: ``[(y, ok)]``,
        ``y`` the canonical converged states, ``ok`` converged within ``jump_tol`` of x0.
        With the family's ``case_system`` all requests share one solve (each start reads
        its case's data), else one solve per request."""
        requests = [(j, x0) for j, x0 in requests if len(x0)]
        if not requests:
            return []
        if self.family.case_system is None:
            finals = []
            for j, x0 in requests:
                sysj = self.family.system_at(j)
                r = solve_batch(sysj.residual, x0, sysj.args, settings=self.family.solve,
                                in_range=sysj.in_range, x_scale=sysj.x_scale)
                finals.append((r.x, r.status))
        else:
            systems = [self.family.case_system(j) for j, _ in requests]
            case = np.concatenate([np.full(len(x0), s.case) for s, (_, x0) in
                                   zip(systems, requests)])
            r = systems[0].solve(np.concatenate([x0 for _, x0 in requests]), self.family.solve,
                                 case=case)
            cuts = np.cumsum([len(x0) for _, x0 in requests])[:-1]
            finals = list(zip(np.split(r.x, cuts), np.split(r.status, cuts)))
        out = []
        for (j, x0), (x, status) in zip(requests, finals):
            sysj = self.family.system_at(j)
            y = sysj.canonical(x)
            out.append((y, (status == Status.CONVERGED)
                        & (_wrapped_distance(sysj, y, x0) <= self.settings.jump_tol)))
        return out

    def arclength(self, i: int, j: int, x0: np.ndarray):
        """The branch from x0 at case i along the segment to j."""
        si, sj = self.family.system_at(i), self.family.system_at(j)
        in_range = si.in_range

        def stop(x, lam):
            return None if in_range is None or bool(in_range(x)) else "left the model's range"
        return continue_branch(self.segment, x0, 0.0, self.arc, args=(si.args, sj.args),
                               stop_fn=stop, x_scale=si.x_scale)


class Target(NamedTuple):
    """What tracking into case ``j`` reads of the state after the previous stage (so a
    chunk is computable anywhere from its targets alone): the pending equilibria ``src``
    ((i, e) pairs) of j's neighbours and their states ``x0``; ``known`` {m: k}: source m
    was itself reached by tracking j's equilibrium k to i; j's list ``x_j``; ``claimed``
    {i: equilibria of j already reached from i}."""

    j: int
    src: tuple
    x0: np.ndarray
    known: dict
    x_j: np.ndarray
    claimed: dict


def _target(state: _State, j: int, todo: list[tuple[int, int, int]]) -> Target:
    src = tuple((i, e) for i, lo, hi in todo for e in range(lo, hi))
    known = {m: state.reached[(j, i)][e] for m, (i, e) in enumerate(src)
             if e in state.reached.get((j, i), {})}
    claimed = {i: frozenset(state.claimed.get((i, j), ())) for i, _, _ in todo}
    return Target(j, src, np.stack([state.x[i][e] for i, e in src]), known,
                  np.array(state.x[j]), claimed)


def track_group(tracker: _Tracker, targets: tuple[Target, ...]) -> dict:
    """Every pending equilibrium of each target's neighbours tracked to that target
    (module docstring); the Newton solves of all targets in one batch.

    Returns the chunk: per tracked equilibrium (``dst_case``, ``src_case``, ``src_eq``,
    ``outcome``, ``hit``: index into the new states ``new_x`` of cases ``new_case``), the
    new states with how they were found, and the located folds (``fold_dst``: the target).
    """
    newton = [[m for m in range(len(t.src)) if m not in t.known] for t in targets]
    solved = iter(tracker.newton([(t.j, t.x0[ms]) for t, ms in zip(targets, newton) if ms]))
    rows = _Rows(tracker.family.system_at(0).x_scale.size)
    for t, ms in zip(targets, newton):
        y, ok = np.array(t.x0), np.zeros(len(t.src), bool)
        if ms:
            y[ms], ok[ms] = next(solved)
        _track_into(tracker, t, y, ok, rows)
    return rows.arrays()


def _track_into(tracker: _Tracker, t: Target, y: np.ndarray, ok: np.ndarray,
                rows: "_Rows") -> None:
    """The outcomes at t.j of the sources ``t.src`` (Newton results y, ok; arclength where
    Newton was not accepted), appended to ``rows``."""
    j, src, known, x0 = t.j, t.src, t.known, t.x0
    system = tracker.family.system_at(j)
    tol, fresh = tracker.family.same_tol, []        # fresh: (m, y) of states new to j
    claims: dict[tuple[int, int], list[int]] = {}
    for m, k in known.items():
        claims.setdefault((src[m][0], k), []).append(m)
    for m, (i, e) in enumerate(src):
        if ok[m]:
            k = _nearest(system, t.x_j, y[m], tol)
            if k is None:
                first = _nearest(system, np.array([f[1] for f in fresh]).reshape(-1, y.shape[1]),
                                 y[m], tol)
                k = -2 - (fresh[first][0] if first is not None else m)
                fresh.append((m, y[m]))
            claims.setdefault((i, k), []).append(m)
    for (i, k), ms in claims.items():
        if len(ms) > 1 or (k >= 0 and k in t.claimed.get(i, ())):
            ok[ms] = False                  # not one-to-one: continue those by arclength
    for m, (i, e) in enumerate(src):
        if m in known:                      # present: j's equilibrium known[m] reached e
            rows.track(j, i, e, Outcome.REVERSE, rows.state(j, t.x_j[known[m]],
                                                            Found.NEWTON, i))
            continue
        if ok[m]:
            rows.track(j, i, e, Outcome.NEWTON, rows.state(j, y[m], Found.NEWTON, i))
            continue
        b = tracker.arclength(i, j, x0[m])
        for p in b.special_of("fold"):
            rows.fold(j, i, e, p.lam, p.x, p.residual)
        if b.end_status == EndStatus.LAM_MAX:
            end = system.canonical(b.x[-1:])[0]
            rows.track(j, i, e, Outcome.ARRIVED, rows.state(j, end, Found.ARCLENGTH, i))
        elif b.end_status == EndStatus.LAM_MIN and b.special_of("fold"):
            back = tracker.family.system_at(i).canonical(b.x[-1:])[0]
            rows.state(i, back, Found.ARCLENGTH, j)   # the fold partner, back at i
            rows.track(j, i, e, Outcome.FOLD, -1)
        elif b.end_status == EndStatus.STOP_FN:     # the tracker's stop: out of in_range
            rows.track(j, i, e, Outcome.LEFT_RANGE, -1)
        else:
            rows.track(j, i, e, Outcome.UNRESOLVED, -1)


def _nearest(system: System, xs: np.ndarray, x, tol: float) -> int | None:
    if not len(xs):
        return None
    d = _wrapped_distance(system, xs, x)
    k = int(np.argmin(d))
    return k if d[k] <= tol else None


class _Rows:
    """The columns of one tracking chunk, filled row by row."""

    def __init__(self, n: int):
        self.n = n
        self.t: list[tuple] = []
        self.s: list[tuple] = []
        self.f: list[tuple] = []

    def state(self, case: int, x, found: Found, source: int) -> int:
        self.s.append((case, np.asarray(x, float), int(found), source))
        return len(self.s) - 1

    def track(self, j: int, i: int, e: int, outcome: Outcome, hit: int) -> None:
        self.t.append((j, i, e, int(outcome), hit))

    def fold(self, j: int, i: int, e: int, s: float, x, residual: float) -> None:
        self.f.append((j, i, e, float(s), np.asarray(x, float), float(residual)))

    def arrays(self) -> dict:
        def col(rows, k, dtype):
            return np.array([r[k] for r in rows], dtype=dtype)

        def states(rows, k):
            return np.array([r[k] for r in rows]).reshape(-1, self.n)
        return {"dst_case": col(self.t, 0, np.int64), "src_case": col(self.t, 1, np.int64),
                "src_eq": col(self.t, 2, np.int64), "outcome": col(self.t, 3, np.int8),
                "hit": col(self.t, 4, np.int64),
                "new_case": col(self.s, 0, np.int64), "new_x": states(self.s, 1),
                "new_found": col(self.s, 2, np.int8), "new_source": col(self.s, 3, np.int64),
                "fold_dst": col(self.f, 0, np.int64), "fold_case": col(self.f, 1, np.int64),
                "fold_eq": col(self.f, 2, np.int64), "fold_s": col(self.f, 3, float),
                "fold_x": states(self.f, 4), "fold_residual": col(self.f, 5, float)}


# ------------------------------------------------------------------ merging chunks
def _distance_to(family: AtlasFamily, j: int) -> Callable:
    system = family.system_at(j)
    return lambda xs, x: _wrapped_distance(system, xs, x) - family.same_tol


def _merge_multistart(family, state: _State, cases: list[int], blocks: list[dict]) -> None:
    for j, b in zip(cases, blocks):
        for x in np.asarray(b["x"]).reshape(-1, state.n):
            state.add(j, x, Found.MULTISTART, -1, _distance_to(family, j))
        state.multistarted.append(j)
        state.completeness[j] = dict(b.get("completeness", {}))


def _completeness_grid(state: _State) -> dict[str, np.ndarray]:
    """Each number of the multistarts' completeness reports as an (n_cases,) array, NaN at
    the cases without a multistart (the last report of a case counts)."""
    keys = sorted({k for rep in state.completeness.values() for k in rep})
    out = {k: np.full(len(state.x), np.nan) for k in keys}
    for j, rep in state.completeness.items():
        for k, v in rep.items():
            out[k][j] = float(v)
    return out


def _merge_round(family, state: _State, targets: list[int], todos: list, blocks) -> bool:
    """Apply one round's chunks in order; True when a new equilibrium was added."""
    before = sum(len(x) for x in state.x)
    for b in blocks:
        index = [state.add(int(c), x, f, int(src), _distance_to(family, int(c)))
                 for c, x, f, src in zip(b["new_case"], b["new_x"], b["new_found"],
                                         b["new_source"])]
        for j, i, e, outcome, hit in zip(b["dst_case"], b["src_case"], b["src_eq"],
                                         b["outcome"], b["hit"]):
            j, k = int(j), index[hit] if hit >= 0 else -1
            if k >= 0:
                state.claimed.setdefault((int(i), j), set()).add(k)
                state.reached.setdefault((int(i), j), {})[k] = int(e)
            state.tracks.append((int(i), int(e), j, int(outcome), k))
        for j, i, e, s, x, res in zip(b["fold_dst"], b["fold_case"], b["fold_eq"], b["fold_s"],
                                      b["fold_x"], b["fold_residual"]):
            state.folds.append((int(i), int(e), int(j), float(s), x, float(res)))
    for j, todo in zip(targets, todos):
        for i, _, stop in todo:
            state.processed[(i, j)] = stop
    return sum(len(x) for x in state.x) > before


# ------------------------------------------------------------------ the plan
def atlas_plan(family: AtlasFamily, axes: tuple[np.ndarray, ...], settings: AtlasSettings,
               ) -> Generator[Stage, list, dict]:
    """The atlas as stages (module docstring): ``send`` each stage's chunks; the generator's
    return value is :func:`finish`'s dict."""
    shape = tuple(len(a) for a in axes)
    n_cases = int(np.prod(shape)) if shape else 1
    state = _State(n_cases, family.system_at(0).x_scale.size)
    todo_ms = multistart_cases(shape, settings.multistart_stride)
    rounds = 0
    for p in range(settings.max_passes):
        job = _multistart_job(family, tuple(todo_ms))
        blocks = yield _stage(f"atlas-ms{p}", job.n_blocks, family, settings,
                              ("multistart", tuple(todo_ms)))
        _merge_multistart(family, state, todo_ms, job.finish(blocks))
        for r in range(settings.max_rounds):
            work = state.pending(shape)
            if not work:
                break
            targets = sorted(work)
            todos = [work[j] for j in targets]
            inputs = tuple(_target(state, j, w) for j, w in zip(targets, todos))
            g = settings.track_group
            groups = tuple(inputs[a:a + g] for a in range(0, len(inputs), g))
            blocks = yield _stage(f"atlas-p{p}-r{r:03d}", len(groups), family, settings,
                                  ("track", groups))
            _merge_round(family, state, targets, todos, blocks)
            rounds += 1
        todo_ms = sorted({j for _, _, j, o, _ in state.tracks if o == Outcome.UNRESOLVED}
                         - set(state.multistarted))
        if not todo_ms:
            break
    return finish(family, axes, state, rounds, len(state.pending(shape)))


def drive(plan: Generator[Stage, list, dict], run_stage: Callable[[Stage], list] | None = None
          ) -> dict:
    """Run every stage of ``plan`` with ``run_stage(stage) -> chunks`` (default: compute
    them in memory, in order) and return the plan's result."""
    run_stage = run_stage or (lambda st: [st.compute(i) for i in range(st.n_chunks)])
    try:
        stage = next(plan)
        while True:
            stage = plan.send(run_stage(stage))
    except StopIteration as done:
        return done.value


def run_in_memory(family: AtlasFamily, axes, settings: AtlasSettings) -> dict:
    """:func:`atlas_plan` driven without checkpoints."""
    return drive(atlas_plan(family, axes, settings))


# ------------------------------------------------------------------ the result
def finish(family: AtlasFamily, axes, state: _State, rounds: int, left: int) -> dict:
    """The atlas as arrays: per case (C order, shape of the grid) the equilibria padded to
    the largest count with ``present``, how each was found, the family's columns; the
    tracking outcomes and the folds as tables (module docstring)."""
    shape = tuple(len(a) for a in axes)
    n_cases, n = len(state.x), state.n
    K = max([len(x) for x in state.x] + [1])
    x = np.full((n_cases, K, n), np.nan)
    present = np.zeros((n_cases, K), bool)
    found = np.full((n_cases, K), -1, np.int8)
    source = np.full((n_cases, K), -1, np.int64)
    columns: dict[str, np.ndarray] = {}
    for j in range(n_cases):
        m = len(state.x[j])
        x[j, :m], present[j, :m] = state.x[j], True
        found[j, :m], source[j, :m] = state.found[j], state.source[j]
        for name, col in family.describe(j, state.x[j]).items():
            col = np.asarray(col)
            if name not in columns:
                fill = False if col.dtype.kind == "b" else np.nan
                columns[name] = np.full((n_cases, K) + col.shape[1:], fill,
                                        dtype=bool if col.dtype.kind == "b" else float)
            columns[name][j, :m] = col
    counts = {"n_equilibria": present.sum(1),
              "n_stable": (columns.get("stable", present & False) & present).sum(1),
              "n_spin": (columns.get("spin", present & False) & present).sum(1),
              "n_multistart": ((found == Found.MULTISTART) & present).sum(1),
              "n_continuation": ((found > Found.MULTISTART) & present).sum(1)}
    multistarted = np.zeros(n_cases, bool)
    multistarted[state.multistarted] = True
    grid = lambda a: a.reshape(shape + a.shape[1:])
    tracks = np.array([t for t in state.tracks], dtype=np.int64).reshape(-1, 5)
    folds = state.folds
    fold_dim, fold_value = _fold_parameters(axes, folds)
    names = family.system_at(0).unknown_names or tuple(f"x{k}" for k in range(n))
    return {
        "shape": shape, "unknown_names": tuple(names),
        "sheet": grid(_sheets(state, K)), "x": grid(x), "present": grid(present), "found_by": grid(found),
        "source_case": grid(source), "columns": {k: grid(v) for k, v in columns.items()},
        "counts": {k: grid(v.astype(np.int64)) for k, v in counts.items()},
        "multistarted": grid(multistarted),
        "completeness": {k: grid(v) for k, v in _completeness_grid(state).items()},
        "tracks": {"src_case": tracks[:, 0], "src_eq": tracks[:, 1], "dst_case": tracks[:, 2],
                   "outcome": tracks[:, 3].astype(np.int8), "dst_eq": tracks[:, 4]},
        "folds": {"src_case": np.array([f[0] for f in folds], np.int64),
                  "src_eq": np.array([f[1] for f in folds], np.int64),
                  "dst_case": np.array([f[2] for f in folds], np.int64),
                  "s": np.array([f[3] for f in folds], float),
                  "x": np.array([f[4] for f in folds], float).reshape(-1, n),
                  "residual": np.array([f[5] for f in folds], float),
                  "dimension": fold_dim, "value": fold_value},
        "rounds": rounds, "left_pending": left,
    }


def _fold_parameters(axes, folds) -> tuple[np.ndarray, np.ndarray]:
    """The dimension along which each fold lies and its parameter value
    a_i + s (a_j - a_i) (exact where the parameter enters the traced data affinely)."""
    shape = tuple(len(a) for a in axes)
    dims, values = [], []
    for i, _, j, s, _, _ in folds:
        a, b = np.unravel_index(i, shape), np.unravel_index(j, shape)
        d = int(np.flatnonzero(np.array(a) != np.array(b))[0])
        dims.append(d)
        values.append(axes[d][a[d]] + s * (axes[d][b[d]] - axes[d][a[d]]))
    return np.array(dims, np.int64), np.array(values, float)


def _sheets(state: _State, K: int) -> np.ndarray:
    """(cases, K) label of the connected set of equilibria joined by tracks that reached the
    neighbour (Newton or arclength): one smooth sheet of equilibria over the grid, ordered
    by size (largest first; ties by the first (case, index)); −1 for padding."""
    parent = {(j, k): (j, k) for j in range(len(state.x)) for k in range(len(state.x[j]))}

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a
    for i, e, j, outcome, k in state.tracks:
        if outcome in PRESENT and k >= 0:
            a, b = root((i, e)), root((j, k))
            parent[max(a, b)] = min(a, b)
    members: dict[tuple, list] = {}
    for node in sorted(parent):
        members.setdefault(root(node), []).append(node)
    order = sorted(members, key=lambda r: (-len(members[r]), r))
    out = np.full((len(state.x), K), -1, np.int64)
    for label, r in enumerate(order):
        for j, k in members[r]:
            out[j, k] = label
    return out
