"""One study end to end: configuration → stages → one HDF5 file (+ figures).

Each stage computes into memory, checkpointing its chunks beside the output
(``<out>.partial/``) so that ``resume=True`` continues an interrupted run; the result
file is written once, atomically (temporary file + rename), at the end. Figures are then
drawn from the file alone.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from eqscan._settings import settings_to_dict
from eqscan.config.loader import build_config, config_to_toml, sweep_points
from eqscan.config.schema import AeroSettings, StudyConfig
from eqscan.io.checkpoint import ChunkStore, partial_path, run_chunks
from eqscan.io.hdf5 import atomic_h5, write_config
from eqscan.io.provenance import provenance, write_provenance
from eqscan.continuation.equilibrium import continue_from_zero_gravity, make_problem
from eqscan.io.branches import write_branches
from eqscan.io.certify_file import write_certify
from eqscan.io.multistart_file import write_multistart
from eqscan.multistart.crosscheck import branches_from_file, crosscheck
from eqscan.multistart.run import aircraft_system, refiner, run_multistart
from eqscan.io.scan_file import equilibrium_labels, read_seeds, write_scan
from eqscan.model.aero import build_aero
from eqscan.model.tables import load_tables
from eqscan.progress import Progress
from eqscan.scan.driver import ScanJob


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
        cfg = build_config(StudyConfig, base_tree, origin=origin, overrides=list(overrides))
        values = {o.split("=", 1)[0]: float(o.split("=", 1)[1]) for o in overrides}
        cases.append(Case(cfg, values))
    return cases


def load_aero(settings: AeroSettings):
    """(tables, fitted model) for ``settings``, cached per process by table hash and fit, so
    that every study in one process reuses the same compiled functions."""
    tables = load_tables(settings.data_dir or None)
    key = (tables.sha256, settings.method, settings.lef_blend_deg)
    if key not in _AERO_CACHE:
        _AERO_CACHE[key] = (tables, build_aero(tables, settings.method, settings.lef_blend_deg))
    return _AERO_CACHE[key]


_AERO_CACHE: dict[tuple, tuple] = {}


def _aero_for(config: StudyConfig, cache: dict):
    key = (config.aero.data_dir, config.aero.method, config.aero.lef_blend_deg)
    if key not in cache:
        cache[key] = load_aero(config.aero)
    return cache[key]


def run_scan_stage(cases: list[Case], store: ChunkStore, resume: bool, quiet: bool,
                   aero_cache: dict) -> dict:
    """Scan every case (checkpointed per α-block); stack the results over the cases."""
    results = []
    for n, case in enumerate(cases):
        _, aero = _aero_for(case.config, aero_cache)
        job = ScanJob(aero, case.config.aircraft, case.config.controls.vectors(),
                      case.config.scan)
        label = "scan" if len(cases) == 1 else f"scan {n + 1}/{len(cases)}"
        prog = Progress(job.n_blocks, label, quiet=quiet, unit="blocks")
        blocks = run_chunks(f"scan{n:04d}", job.n_blocks, _flatten_block(job), store, resume, prog)
        prog.close()
        results.append(job.finish([_unflatten_block(b) for b in blocks]))
    return _stack_cases(cases, results)


def _flatten_block(job: ScanJob):
    def compute(i):
        out = job.compute_block(i)
        return {**{f"cand_{k}": v for k, v in out["candidates"].items()},
                **{f"field_{k}": v for k, v in out["fields"].items()}}
    return compute


def _unflatten_block(flat: dict) -> dict:
    return {"candidates": {k[5:]: v for k, v in flat.items() if k.startswith("cand_")},
            "fields": {k[6:]: v for k, v in flat.items() if k.startswith("field_")}}


def _stack_cases(cases: list[Case], results: list) -> dict:
    """Concatenate the cases along the control axis (case-major) with their sweep values."""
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
    return dict(alpha_deg=results[0].alpha_deg, beta_deg=results[0].beta_deg,
                controls=controls, sweep=sweep, fields=fields, equilibria=eq)


def run_continuation_stage(cases: list[Case], controls: np.ndarray, eq: dict, quiet: bool,
                           aero_cache: dict) -> list:
    """C_W branches from every zero-gravity equilibrium of every case, both attitudes.

    Labels are the scan's (A, B, …; A' for the flipped attitude), prefixed with the case
    (``c2-A``) when there are several. ``controls`` (cases, 3), eq as written by the scan.
    """
    labels = eq.get("label")
    labels = equilibrium_labels(eq) if labels is None else labels
    K = controls.shape[0] // len(cases)
    prog = Progress(2 * len(eq["y"]), "continuation", quiet=quiet, unit="branches")
    branches = []
    for i, (y, case, label) in enumerate(zip(eq["y"], eq["control_index"], labels)):
        config = cases[int(case) // K].config
        problem = _problem_for(config, aero_cache)
        prefix = f"c{int(case)}-" if controls.shape[0] > 1 else ""
        for flip in (False, True):
            branches.append(continue_from_zero_gravity(
                problem, y, controls[int(case)], config.continuation, flip=flip,
                label=prefix + str(label) + ("'" if flip else ""), seed_index=i))
            prog.update()
    prog.close()
    return branches


def run_multistart_stage(cases: list[Case], branches: list | None, store: ChunkStore,
                         resume: bool, quiet: bool, aero_cache: dict) -> list[tuple]:
    """The 6-D multistart for every case (control vector of every sweep point), each
    checkpointed per chunk of starts; cross-checked against this run's branches of the same
    case. Returns [(case index, result, cross-check or None)]."""
    out = []
    several = sum(len(c.config.controls.vectors()) for c in cases) > 1   # labels carry "c<i>-"
    for n, case in enumerate(cases):
        config = case.config
        _, aero = _aero_for(config, aero_cache)
        for k, u in enumerate(config.controls.vectors()):
            index = n * len(config.controls.vectors()) + k
            s = config.multistart
            n_chunks = -(-s.n_starts // s.chunk_size)
            prog = Progress(n_chunks, f"multistart case {index}" if several else "multistart",
                            quiet=quiet, unit="chunks")
            result = run_multistart(aero, config.aircraft, u, s, progress=prog,
                                    chunk_store=store, resume=resume, stage=f"multistart{index:04d}")
            prog.close()
            out.append((index, result, _crosscheck(result, branches, index, several,
                                                   aero, config, u)))
    return out


def _crosscheck(result, branches, index, prefixed, aero, config, u):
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


def run_certify_stage(cases: list[Case], controls: np.ndarray | None, eq: dict | None,
                      quiet: bool, aero_cache: dict) -> tuple[list, list[dict]]:
    """Interval certificate for every case and control vector, each matched to the scan's
    equilibria of the same case (``controls`` (cases, 3), ``eq`` as the scan writes it;
    None: no scan to match). Returns (results, matches)."""
    from eqscan.certify.run import certify_case, match_equilibria
    results, matches, index = [], [], 0
    for case in cases:
        config = case.config
        _, aero = _aero_for(config, aero_cache)
        P = config.aircraft.nondim(0.0)
        for u in config.controls.vectors():
            res = certify_case(aero, P, u, config.certify.domain_deg(), config.certify.prune(),
                               progress=None if quiet else _certify_progress(index))
            rows = (np.flatnonzero(eq["control_index"] == index) if eq is not None
                    else np.zeros(0, int))
            y = eq["y"][rows] if eq is not None else np.zeros((0, 7))
            root = eq["root"][rows] if eq is not None else np.zeros(0, int)
            matches.append(match_equilibria(res, np.rad2deg(y[:, 0]), np.rad2deg(y[:, 1]), root,
                                            config.certify.match_tol_deg, scan_index=rows))
            results.append(res)
            index += 1
    return results, matches


def _certify_progress(index: int):
    import sys
    return lambda gen, live: print(f"certify case {index}: generation {gen}, {live} live boxes",
                                   file=sys.stderr, flush=True)


def _problem_for(config: StudyConfig, aero_cache: dict):
    key = ("problem", config.aero, config.aircraft)
    if key not in aero_cache:
        aero_cache[key] = make_problem(_aero_for(config, aero_cache)[1], config.aircraft)
    return aero_cache[key]


def run_study(config: StudyConfig, out_path: str | Path, *, stages: tuple[str, ...] | None = None,
              sweeps: list[tuple[str, tuple]] = (), base_tree: dict | None = None,
              origin: str = "configuration", overwrite: bool = False, resume: bool = False,
              quiet: bool = False, seeds: str | Path | None = None,
              branches_file: str | Path | None = None) -> Path:
    """Run ``stages`` (default: config.stages) and write ``out_path`` atomically.

    The continuation starts from this run's scan, or, without a scan stage, from the
    equilibria of the scan file ``seeds``. The multistart is cross-checked against this
    run's branches, or those of ``branches_file``.
    """
    out_path = Path(out_path)
    if out_path.exists() and not overwrite:
        raise FileExistsError(f"{out_path} exists; pass --overwrite to replace it")
    stages = tuple(config.stages if stages is None else stages)
    cases = expand_sweeps(config, list(sweeps), base_tree or {}, origin)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    store = ChunkStore(partial_path(out_path), config=config_to_toml(config) + repr(list(sweeps)))
    aero_cache: dict = {}
    scan = run_scan_stage(cases, store, resume, quiet, aero_cache) if "scan" in stages else None
    branches = None
    if "continuation" in stages:
        if scan is not None:
            controls, eq = scan["controls"], scan["equilibria"]
        elif seeds is not None:
            controls, eq = read_seeds(seeds)
        else:
            raise FileNotFoundError("the continuation needs zero-gravity seeds: run the scan "
                                    "stage too, or pass --seeds SCAN.h5")
        branches = run_continuation_stage(cases, controls, eq, quiet, aero_cache)
    multistart = None
    if "multistart" in stages:
        reference = branches
        if reference is None and branches_file is not None:
            reference = branches_from_file(branches_file)
        multistart = run_multistart_stage(cases, reference, store, resume, quiet, aero_cache)
    certified = None
    if "certify" in stages:
        if scan is not None:
            controls, eq = scan["controls"], scan["equilibria"]
        elif seeds is not None:
            controls, eq = read_seeds(seeds)
        else:
            controls, eq = None, None
        certified = run_certify_stage(cases, controls, eq, quiet, aero_cache)
    tables, _ = _aero_for(config, aero_cache)
    with atomic_h5(out_path, overwrite=overwrite) as f:
        write_provenance(f, provenance(tables.sha256))
        write_config(f, config)
        f.attrs["stages"] = ",".join(stages)
        f.attrs["sweeps"] = repr([(k, list(v)) for k, v in sweeps])
        if scan is not None:
            g = config.scan.grid
            write_scan(f, scan["alpha_deg"], scan["beta_deg"], scan["controls"], scan["sweep"],
                       scan["fields"], scan["equilibria"],
                       {"step_deg": g.step_deg, "n_candidates": int(scan["equilibria"]["n_candidates"])},
                       sweep_axes=dict(sweeps))
        if branches is not None:
            write_branches(f, branches, config.continuation)
        for index, result, check in multistart or ():
            parent = f if len(multistart) == 1 else f.require_group(f"cases/case{index:04d}")
            write_multistart(parent, result, check)
        if certified is not None:
            write_certify(f, *certified, settings_to_dict(config.certify))
    store.remove()
    return out_path
