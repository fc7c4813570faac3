"""One study end to end: configuration → stages → one HDF5 file (+ figures).

Each stage computes into memory, checkpointing its chunks beside the output
(``<out>.partial/``) so that ``resume=True`` continues an interrupted run; the result
file is written once, atomically (temporary file + rename), at the end. Figures are then
drawn from the file alone. The multistart, which needs the branches only for its
cross-check, is computed in a second host thread beside the scan and continuation
(``[execution] overlap``, :mod:`eqscan.background`); the file is the same either way.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

from eqscan._cache import cached, fit_key
from eqscan.background import Background
from eqscan._devices import ExecutionSettings, local_devices
from eqscan._settings import settings_to_dict
from eqscan.config.loader import _field_at, build_config, config_to_toml, sweep_points
from eqscan.config.schema import AeroSettings, StudyConfig
from eqscan.io.checkpoint import ChunkStore, partial_path, run_chunks
from eqscan.io.executor import Execution, LocalExecutor
from eqscan.io.hdf5 import atomic_h5, write_config
from eqscan.io.lock import OutputError, OutputLock, check_output_target, remove_stale_temporaries
from eqscan.io.result_check import check_result_file, reading
from eqscan.io.signals import deferred_interrupts, raise_if_signalled
from eqscan.limits import MAX_CASES, Limits, check_resources, estimate
from eqscan.io.provenance import provenance, write_provenance
from eqscan.continuation.equilibrium import continue_from_zero_gravity, make_problem
from eqscan.continuation_runs import needs_this_run, parameter_runs, preflight, run_continuations
from eqscan.io.branches import read_branches
from eqscan.certify_stage import run_certify_stage, scan_equilibria, write_certify_stage
from eqscan.multistart.augment import augment, note_continuation
from eqscan.multistart.crosscheck import crosscheck
from eqscan.multistart.run import aircraft_system, refiner
from eqscan.multistart_stage import multistart_groups, stacked_dims
from eqscan.io.multistart_cases_file import write_multistart_cases
from eqscan.io.scan_file import read_seeds
from eqscan.io.timings_file import write_timings
from eqscan.scan.labels import branch_label, equilibrium_labels
from eqscan.model.aero import build_aero
from eqscan.model.tables import load_tables
from eqscan.progress import Progress
from eqscan.results import Branches, Multistart, ScanEquilibria
from eqscan.scan.driver import ScanJob
from eqscan.timings import COLUMNS as TIMING_COLUMNS
from eqscan.timings import Timings
from eqscan.units import MultistartUnits, ScanUnits


@dataclasses.dataclass
class Case:
    """One sweep point: its resolved configuration and its swept values."""

    config: StudyConfig
    sweep_values: dict[str, float]


def expand_sweeps(config: StudyConfig, sweeps: list[tuple[str, tuple]],
                  base_tree: dict, origin: str) -> list[Case]:
    """The sweep points (first sweep outermost), each a full configuration."""
    if not sweeps:
        return [Case(config, {})]
    cases = []
    for overrides in sweep_points(sweeps):
        cfg = build_config(StudyConfig, base_tree, origin=origin, overrides=list(overrides),
                           override_label="--sweep")
        values = {o.split("=", 1)[0]: float(o.split("=", 1)[1]) for o in overrides}
        cases.append(Case(cfg, values))
    return cases


def load_aero(settings: AeroSettings):
    """(tables, fitted model) for ``settings``, from the process-wide cache
    (:mod:`eqscan._cache`: keyed by table hash and fit), so that every study in one process
    reuses the same fit and compiled functions."""
    tables = load_tables(settings.data_dir or None)
    key = (tables.sha256, settings.method, float(settings.lef_blend_deg))
    return tables, cached("aero", key, lambda: build_aero(tables, settings.method,
                                                          settings.lef_blend_deg))



def key_unit(key: str) -> str:
    """Units of a configuration key, from its ``setting(unit=...)``; "1" when it has none
    (a dimensionless number)."""
    return _field_at(StudyConfig, key)[1].get("unit") or "1"


log = logging.getLogger(__name__)


def _aero_for(config: StudyConfig, cache: dict):
    key = (config.aero.data_dir, config.aero.method, config.aero.lef_blend_deg)
    if key not in cache:
        cache[key] = load_aero(config.aero)
    return cache[key]


@dataclasses.dataclass(frozen=True)
class Seeds:
    """Zero-gravity equilibria the continuation starts from: ``controls_deg`` (cases, 3)
    and the ``/scan/equilibria`` columns with ``y`` (N, 7) and ``label``, as read from a
    scan file (a :class:`~eqscan.results.ScanEquilibria` has the same two attributes)."""

    controls_deg: np.ndarray
    equilibria: dict


class CaseMultistart(NamedTuple):
    """The multistart of one case: its flat case index, the finished job's result and the
    cross-check against the branches (None without branches)."""

    index: int
    result: dict
    crosscheck: dict | None

    def typed(self) -> Multistart:
        """As the public :class:`~eqscan.results.Multistart`."""
        return Multistart(self.result, self.crosscheck)


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """What the stages of one run computed, each as its typed result (None or empty when
    the stage did not run): what the result file is written from."""

    scan: ScanEquilibria | None = None
    branches: Branches | None = None
    multistart: tuple[CaseMultistart, ...] = ()
    certify: tuple | None = None        # run_certify_stage's (results, matches, settings)

    def write(self, f, sweeps=()) -> None:
        """The stages' groups through the writers of :mod:`eqscan.results`; with several
        multistart cases each goes under ``/cases/caseNNNN`` and all of them, stacked along
        the sweep dimensions, into ``/multistart_cases``."""
        if self.scan is not None:
            self.scan.write(f)
        if self.branches is not None:
            self.branches.write(f)
        for case in self.multistart:
            parent = f if len(self.multistart) == 1 else f.require_group(
                f"cases/case{case.index:04d}")
            case.typed().write(parent)
        if len(self.multistart) > 1:
            write_multistart_cases(f, [case.result for case in self.multistart],
                                   *stacked_dims(sweeps, len(self.multistart), key_unit))
        if self.certify is not None:
            write_certify_stage(f, self.certify)


def run_scan_stage(cases: list[Case], store: ChunkStore, resume: bool, quiet: bool,
                   aero_cache: dict, sweeps=(), timings: Timings | None = None, *,
                   execution: Execution | None = None) -> ScanEquilibria | None:
    """Scan every case (checkpointed per α-block, then refined with the eigenvalues of each
    equilibrium); stacked over the cases, labelled as in the file. ``execution`` computes
    the blocks (default: here, one after another); a ``--shard`` run computes its share of
    them and returns None."""
    timings, execution = timings or Timings(), execution or Execution()
    results = []
    for n, case in enumerate(cases):
        tables, aero = _aero_for(case.config, aero_cache)
        job = ScanJob(aero, case.config.aircraft, case.config.controls.vectors(),
                      case.config.scan, local_devices(case.config.execution.devices))
        label = "scan" if len(cases) == 1 else f"scan {n + 1}/{len(cases)}"
        with timings.phase("scan"):
            prog = Progress(job.n_blocks, label, quiet=quiet, unit="blocks")
            stage = f"scan{n:04d}"
            units = ScanUnits(case.config, _tables_dir(tables), tables.sha256, job)
            blocks = run_chunks(stage, job.n_blocks, units, store, resume, prog,
                                executor=execution.executor,
                                only=execution.take(stage, job.n_blocks))
            prog.close()
        if execution.share is None:
            with timings.phase("scan refinement + stability"):
                results.append(job.finish([_unflatten_block(b) for b in blocks]))
    return None if execution.share is not None else _stack_cases(cases, results, sweeps)


def _tables_dir(tables) -> str:
    return str(Path(tables.directory).resolve())


def _unflatten_block(flat: dict) -> dict:
    return {"candidates": {k[5:]: v for k, v in flat.items() if k.startswith("cand_")},
            "fields": {k[6:]: v for k, v in flat.items() if k.startswith("field_")}}


def _stack_cases(cases: list[Case], results: list, sweeps=()) -> ScanEquilibria:
    """Concatenate the cases along the control axis (case-major) with their sweep values
    (``sweeps``: the (key, values) pairs the cases were expanded from)."""
    K = results[0].controls.shape[0]
    controls = np.concatenate([r.controls for r in results])
    sweep = {key: np.repeat([c.sweep_values[key] for c in cases], K)
             for key in cases[0].sweep_values}
    fields = {}
    if results[0].fields:
        fields = {k: np.concatenate([r.fields[k] for r in results]) for k in results[0].fields}
    eq = {}
    for k in results[0].equilibria:
        if k == "n_candidates":
            eq[k] = np.array(sum(int(r.equilibria[k]) for r in results))
        elif k == "control_index":
            eq[k] = np.concatenate([r.equilibria[k] + n * K for n, r in enumerate(results)])
        else:
            eq[k] = np.concatenate([r.equilibria[k] for r in results])
    eq["label"] = equilibrium_labels(eq)
    axes = dict(sweeps)
    return ScanEquilibria(results[0].alpha_deg, results[0].beta_deg, controls, fields, eq,
                          cases[0].config.scan.grid.step_deg, int(eq["n_candidates"]),
                          sweep, axes, {k: key_unit(k) for k in axes})


def run_continuation_stage(cases: list[Case], seeds: Seeds | ScanEquilibria, quiet: bool,
                           aero_cache: dict) -> list:
    """C_W branches from every zero-gravity equilibrium of every case, both attitudes.

    Labels are the scan's (A, B, …; A' for the flipped attitude), prefixed with the case
    (``c2-A``) when there are several.
    """
    controls, eq = seeds.controls_deg, seeds.equilibria
    K = controls.shape[0] // len(cases)
    prog = Progress(2 * len(eq["y"]), "continuation", quiet=quiet, unit="branches")
    branches = []
    for i, (y, case, label) in enumerate(zip(eq["y"], eq["control_index"], eq["label"])):
        config = cases[int(case) // K].config
        problem = _problem_for(config, aero_cache)
        for flip in (False, True):
            branches.append(continue_from_zero_gravity(
                problem, y, controls[int(case)], config.continuation, flip=flip,
                label=branch_label(label, flip, int(case) if controls.shape[0] > 1 else None),
                seed_index=i))
            prog.update()
            raise_if_signalled()
    prog.close()
    return branches


def _seed_list(cases: list[Case], seeds: Seeds | ScanEquilibria) -> list[tuple]:
    """[(label, y7, controls, config, seed index)] of the scan's equilibria (labels as in
    :func:`run_continuation_stage`)."""
    controls, eq = seeds.controls_deg, seeds.equilibria
    K = controls.shape[0] // len(cases)
    return [((f"c{int(c)}-" if controls.shape[0] > 1 else "") + str(label), y,
             controls[int(c)], cases[int(c) // K].config, i)
            for i, (y, c, label) in enumerate(zip(eq["y"], eq["control_index"], eq["label"]))]


def run_parameter_stage(runs, preflighted, cases, seeds, branches, multistart, quiet,
                        aero_cache) -> list:
    """The continuations of ``runs`` (:mod:`eqscan.continuation_runs`) for the first case's
    configuration (scan starts: each seed's own case)."""
    if not runs:
        return []
    return run_continuations(runs, preflighted, seeds=seeds, base_config=cases[0].config,
                             problem_for=lambda config: _problem_for(config, aero_cache),
                             branches=branches, multistart=multistart, quiet=quiet)


def run_multistart_stage(cases: list[Case], branches: list | dict | None, store: ChunkStore,
                         resume: bool, quiet: bool, aero_cache: dict,
                         timings: Timings | None = None, *, execution: Execution | None = None
                         ) -> tuple[CaseMultistart, ...] | None:
    """The 6-D multistart for every case (control vector of every sweep point):
    :func:`compute_multistart_stage`, then :func:`crosscheck_multistart` against this run's
    branches of the same case. A ``--shard`` run computes its share of the chunks and
    returns None."""
    computed = compute_multistart_stage(cases, store, resume, quiet, aero_cache, timings,
                                        execution=execution)
    return None if computed is None else crosscheck_multistart(cases, computed, branches,
                                                               timings)


def compute_multistart_stage(cases: list[Case], store: ChunkStore, resume: bool, quiet: bool,
                             aero_cache: dict, timings: Timings | None = None, *,
                             execution: Execution | None = None, stop=None
                             ) -> list[tuple] | None:
    """The multistart's chunks and their classification, ``[(group, finished results)]``:
    all cases that can share one lane pool in one job (:mod:`eqscan.multistart_stage`),
    checkpointed per chunk of starts, classified and completed (deflation when enabled,
    the completeness report: :func:`~eqscan.multistart.augment.augment`). A ``--shard`` run
    computes its share of the chunks and returns None; ``stop`` (an event) ends the run
    between chunks (:func:`~eqscan.io.checkpoint.run_chunks`)."""
    timings, execution = timings or Timings(), execution or Execution()
    several = _several_controls(cases)
    groups = multistart_groups([c.config for c in cases], lambda c: _aero_for(c, aero_cache)[1],
                               lambda c: local_devices(c.execution.devices))
    out = []
    for g, group in enumerate(groups):
        job = group.job
        tables, _ = _aero_for(group.configs[0], aero_cache)
        with timings.phase("multistart"):
            prog = Progress(job.n_blocks, f"multistart {len(group.indices)} cases" if several
                            else "multistart", quiet=quiet, unit="chunks")
            stage = f"multistart{g:04d}"
            units = MultistartUnits(tuple(group.members), _tables_dir(tables), tables.sha256,
                                    job)
            blocks = run_chunks(stage, job.n_blocks, units, store, resume, prog,
                                executor=execution.executor,
                                only=execution.take(stage, job.n_blocks), stop=stop)
            prog.close()
        if execution.share is not None:
            continue
        with timings.phase("multistart clustering + stability"):
            out.append((group, [augment(job.job, r, j) for j, r in enumerate(job.finish(blocks))]))
    return None if execution.share is not None else out


def crosscheck_multistart(cases: list[Case], computed: list[tuple], branches: list | dict | None,
                          timings: Timings | None = None) -> tuple[CaseMultistart, ...]:
    """Each case of :func:`compute_multistart_stage`'s groups cross-checked against the
    branches of the same case (none: no cross-check), with the continuation's equilibria
    noted in its completeness report."""
    timings, several, out = timings or Timings(), _several_controls(cases), []
    for group, finished in computed:
        for j, (index, config, u, result) in enumerate(zip(group.indices, group.configs,
                                                           group.controls, finished)):
            with timings.phase("multistart cross-check"):
                check = crosscheck_case(result, branches, index, several, group.aero, config, u)
            note_continuation(result, check, group.job.job.systems[j],
                              config.multistart.cluster_tol)
            out.append(CaseMultistart(index, result, check))
    return tuple(sorted(out, key=lambda c: c.index))


def _several_controls(cases: list[Case]) -> bool:
    """Whether the study has more than one control vector (labels then carry "c<i>-")."""
    return sum(len(c.config.controls.vectors()) for c in cases) > 1


def crosscheck_case(result, branches, index, prefixed, aero, config, u):
    """Cross-check against the branches of case ``index`` (labels ``c<index>-…`` when
    ``prefixed``): EquilibriumBranch objects or {label: columns}."""
    if not branches:
        return None
    if not isinstance(branches, dict):
        branches = {b.label: {"T_N": b.T_N, "V_e_mps": b.V_e_mps, "state": b.state}
                    for b in branches}
    prefix = f"c{index}-"
    mine = {label: b for label, b in branches.items() if not prefixed or label.startswith(prefix)}
    system = aircraft_system(aero, config.aircraft, u, config.multistart)
    return crosscheck(result["clusters"]["x"], mine, result["thrust_N"],
                      result["reference_speed_mps"], refine=refiner(system, config.multistart))


def branches_from_file(path) -> dict:
    """``{label: columns}`` of ``/continuation/branches`` in an HDF5 file (any writer of
    that layout, see :mod:`eqscan.io.branches`), for the multistart's cross-check."""
    return {label: b["columns"] for label, b in read_branches(path).items()}


def _problem_for(config: StudyConfig, aero_cache: dict):
    return cached_problem(_aero_for(config, aero_cache)[1], config.aircraft)


def cached_problem(aero, aircraft):
    """The continuation problem of (fit, aircraft), from the process-wide cache."""
    key = fit_key(aero)
    return cached("continuation.problem", None if key is None else (*key, aircraft),
                  lambda: make_problem(aero, aircraft))


def run_study(config: StudyConfig, out_path: str | Path, *, stages: tuple[str, ...] | None = None,
              sweeps: list[tuple[str, tuple]] = (), base_tree: dict | None = None,
              origin: str = "configuration", overwrite: bool = False, resume: bool = False,
              quiet: bool = False, seeds: str | Path | None = None,
              branches_file: str | Path | None = None, limits: Limits | None = None,
              execution: Execution | None = None, timings: Timings | None = None) -> Path:
    """Run ``stages`` (default: config.stages) and write ``out_path`` atomically.

    The continuation starts from this run's scan, or, without a scan stage, from the
    equilibria of the scan file ``seeds``. The multistart is cross-checked against this
    run's branches, or those of ``branches_file``. ``sweeps`` are ``(key, values)`` pairs
    (first outermost) applied to ``base_tree`` (the configuration as read from ``origin``);
    ``limits`` bound the estimated memory and disk (:mod:`eqscan.limits`); ``execution``
    computes the checkpoint units (default: :func:`default_execution`). The time of
    every phase goes into ``timings`` (:class:`eqscan.timings.Timings`; a new one when
    None) and into the file's ``/timings``.

    Before any work: the output is checked (not a directory, writable, free space for the
    estimate of :mod:`eqscan.limits`), its lock taken (:class:`~eqscan.io.lock.OutputLock`,
    held to the end), temporaries of an interrupted final write removed, and the seed or
    branch file checked.
    """
    out_path = Path(out_path)
    check_output_target(out_path, overwrite)
    with OutputLock(out_path, quiet=quiet):
        remove_stale_temporaries(out_path, quiet)
        return _run_locked(config, out_path, stages=stages, sweeps=sweeps, base_tree=base_tree,
                           origin=origin, overwrite=overwrite, resume=resume, quiet=quiet,
                           seeds=seeds, branches_file=branches_file, limits=limits or Limits(),
                           execution=execution or default_execution(config),
                           timings=timings or Timings())


def default_execution(config: StudyConfig) -> Execution:
    """Units computed in this process; ``[execution] devices`` is checked here, before any
    work (each stage's jobs then use those local devices, :mod:`eqscan._devices`)."""
    local_devices(config.execution.devices)
    return Execution(LocalExecutor())


def study_store(path: Path, config: StudyConfig, sweeps, table_hashes) -> ChunkStore:
    """The checkpoint store of a study at ``path``. Its fingerprint covers the resolved
    configuration less ``[execution]`` (which does not change a result), the sweeps and
    the table hashes, so chunks computed anywhere with the same inputs are interchangeable."""
    fingerprinted = dataclasses.replace(config, execution=ExecutionSettings())
    return ChunkStore(path, config=config_to_toml(fingerprinted) + repr(list(sweeps))
                      + repr(table_hashes))


@dataclasses.dataclass
class _Run:
    """One locked run: its cases, checkpoint store and options, passed to the stages."""

    config: StudyConfig
    cases: list[Case]
    stages: tuple[str, ...]
    store: ChunkStore
    resume: bool
    quiet: bool
    timings: Timings
    aero_cache: dict
    execution: Execution


def _run_locked(config: StudyConfig, out_path: Path, *, stages: tuple[str, ...] | None = None,
                sweeps: list[tuple[str, tuple]] = (), base_tree: dict | None = None,
                origin: str = "configuration", overwrite: bool = False, resume: bool = False,
                quiet: bool = False, seeds: str | Path | None = None,
                branches_file: str | Path | None = None, limits: Limits = Limits(),
                execution: Execution, timings: Timings) -> Path:
    if out_path.exists() and not overwrite:
        raise FileExistsError(f"{out_path} exists; pass --overwrite to replace it")
    stages = tuple(config.stages if stages is None else stages)
    n_cases = int(np.prod([len(v) for _, v in sweeps])) if sweeps else 1
    if n_cases > MAX_CASES:
        raise OutputError(f"--sweep: {n_cases} sweep points, more than {MAX_CASES}; "
                          f"split the study into several runs")
    cases = expand_sweeps(config, list(sweeps), base_tree or {}, origin)
    check_resources(estimate([c.config for c in cases], stages), out_path.parent, limits)
    if seeds is not None and {"continuation", "certify"} & set(stages) and "scan" not in stages:
        check_result_file(seeds, "scan")
    if branches_file is not None and "multistart" in stages:
        check_result_file(branches_file, "branches")
    aero_cache: dict = {}
    with timings.phase("tables + fit"):
        table_hashes = sorted({_aero_for(c.config, aero_cache)[0].sha256 for c in cases})
    store = study_store(partial_path(out_path), config, sweeps, table_hashes)
    run = _Run(config, cases, stages, store, resume, quiet, timings, aero_cache, execution)
    log.info("%s: stages %s, %d sweep point(s), resume=%s", out_path, ",".join(stages),
             len(cases), resume)
    log.debug("resolved configuration:\n%s", config_to_toml(config))
    result = _run_stages(run, sweeps, seeds, branches_file)
    tables, _ = _aero_for(config, aero_cache)
    raise_if_signalled()
    try:
        with deferred_interrupts() as pending, timings.phase("write"):
            _write_result(out_path, overwrite, pending, tables, config, stages, sweeps,
                          result, timings)
    except OSError as exc:      # a full disk, a vanished directory: the chunks are kept
        raise OutputError(f"{out_path}: writing the result failed ({exc}); the finished "
                          f"chunks are kept, free space and rerun with --resume") from None
    store.remove()
    log.info("wrote %s (%.1f s)", out_path, timings.total_s())
    return out_path


def _run_stages(run: _Run, sweeps, seeds, branches_file) -> StudyResult:
    """The configured stages in order: scan, continuation (paper stage, then the runs that
    need no multistart), multistart, the runs that start from the multistart."""
    config, stages, timings = run.config, run.stages, run.timings
    runs = parameter_runs(config.continuation) if "continuation" in stages else []
    paper_stage = "continuation" in stages and config.continuation.is_paper_stage
    if ((paper_stage or any(needs_this_run(r, "scan") for _, r in runs))
            and "scan" not in stages and seeds is None):
        raise FileNotFoundError("the continuation needs zero-gravity seeds: run the scan "
                                "stage too, or pass --seeds SCAN.h5")
    preflighted = {}
    if runs:
        with timings.phase("continuation preflight"):
            preflighted = preflight(runs, _problem_for(config, run.aero_cache),
                                    config.controls.vectors()[0])
    beside = _multistart_beside(run)
    try:
        scan, branches, seed_list = _scan_and_continuation(run, sweeps, seeds, runs, preflighted,
                                                           paper_stage)
    except BaseException:
        if beside is not None:
            _stop_beside(beside, run.quiet)
        raise
    multistart: tuple[CaseMultistart, ...] = ()
    if "multistart" in stages:
        reference = branches or None
        if reference is None and branches_file is not None:
            with reading(branches_file):
                reference = branches_from_file(branches_file)
        multistart = (run_multistart_stage(run.cases, reference, run.store, run.resume,
                                           run.quiet, run.aero_cache, timings,
                                           execution=run.execution) if beside is None else
                      crosscheck_multistart(run.cases, beside.result(), reference, timings))
        log.info("multistart: %d case(s)", len(multistart))
    if "continuation" in stages:
        late = [r for r in runs if needs_this_run(r[1], "multistart")]
        if late:
            with timings.phase("continuation from the multistart"):
                branches += run_parameter_stage(late, preflighted, run.cases, seed_list,
                                                branches, list(multistart), run.quiet,
                                                run.aero_cache)
    certify = None
    if "certify" in stages:
        with timings.phase("certify"):
            certify = run_certify_stage(run.cases, scan_equilibria(scan, seeds), run.quiet,
                                        lambda c: _aero_for(c, run.aero_cache)[1])
    return StudyResult(scan, None if branches is None else Branches(tuple(branches),
                                                                     config.continuation),
                       multistart, certify)


def _scan_and_continuation(run: _Run, sweeps, seeds, runs, preflighted, paper_stage):
    """(scan, branches, seed list) of the scan stage and the continuations that need no
    multistart (None, None, [] for the stages not run)."""
    scan = (run_scan_stage(run.cases, run.store, run.resume, run.quiet, run.aero_cache,
                           sweeps, run.timings, execution=run.execution)
            if "scan" in run.stages else None)
    if scan is not None:
        log.info("scan: %d equilibria", len(scan.equilibria["root"]))
    branches, seed_list = None, []
    if "continuation" in run.stages:
        seed_table = scan if scan is not None else _read_seeds(seeds)
        seed_list = _seed_list(run.cases, seed_table) if seed_table is not None else []
        with run.timings.phase("continuation"):
            branches = (run_continuation_stage(run.cases, seed_table, run.quiet, run.aero_cache)
                        if paper_stage else [])
            early = [r for r in runs if not needs_this_run(r[1], "multistart")]
            branches += run_parameter_stage(early, preflighted, run.cases, seed_list, branches,
                                            None, run.quiet, run.aero_cache)
        log.info("continuation: %d branches", len(branches))
    return scan, branches, seed_list


def _multistart_beside(run: _Run) -> Background | None:
    """The multistart's chunks and clustering started in a second host thread
    (:mod:`eqscan.background`), when ``[execution] overlap`` is on, the units are computed
    in this process and a scan or continuation runs meanwhile; else None."""
    if not (run.config.execution.overlap and "multistart" in run.stages
            and {"scan", "continuation"} & set(run.stages)
            and isinstance(run.execution.executor, LocalExecutor)):
        return None
    return Background(lambda stop: compute_multistart_stage(
        run.cases, run.store, run.resume, run.quiet, run.aero_cache, run.timings,
        execution=run.execution, stop=stop), "eqscan-multistart")


def _stop_beside(beside: Background, quiet: bool) -> None:
    """Stop the multistart beside a stage that failed: it finishes and saves the chunk it
    computes (said on stderr, since that can take a while), then stops."""
    if beside.running() and not quiet:
        print("eqscan: stopping the multistart after its current chunk (finished chunks "
              "are kept)", file=sys.stderr)
    beside.cancel()


def _read_seeds(seeds) -> Seeds | None:
    if seeds is None:
        return None
    with reading(seeds):
        controls, eq = read_seeds(seeds)
    return Seeds(controls, eq)


def _write_result(out_path, overwrite, pending, tables, config, stages, sweeps,
                  result: StudyResult, timings: Timings) -> None:
    """The result file, atomically; a SIGINT/SIGTERM held back by ``pending`` during the
    HDF5 writes aborts it before the rename (nothing is kept half-written). ``/timings``
    holds the phases so far (the write itself measured up to the final flush)."""
    with atomic_h5(out_path, overwrite=overwrite) as f:
        write_provenance(f, provenance(tables.sha256))
        write_config(f, config_to_toml(config), settings_to_dict(config))
        f.attrs["stages"] = ",".join(stages)
        f.attrs["sweeps"] = repr([(k, list(v)) for k, v in sweeps])
        result.write(f, sweeps)
        write_timings(f, timings.columns(), TIMING_COLUMNS)
        f.flush()
        pending.raise_if_any()
