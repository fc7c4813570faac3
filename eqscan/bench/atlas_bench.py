"""Speed and completeness of the equilibrium atlas (opt-in section ``atlas``; issue 11, item 8).

``eqscan bench --sections atlas``: the atlas of configs/atlas.toml (the paper's case over a
21 × 21 (δe, δr) grid at T/T_max = 0.2), wall time from the first multistart to the finished
arrays (compilation included: it is one job), then, at a sample of cases the atlas did not
multistart, the full multistart of the paper (``[multistart]`` of that config, 73,500 starts):
every equilibrium it finds must be in the atlas's list of that case (same equilibrium: max
|ΔX / X_SCALE| ≤ 10 cluster_tol). ``--quick``: a 5 × 5 grid over ±5° with 2048 Sobol' starts
and one sample case against a 8192-start multistart. The load average is recorded beside
the number, and the process's CPU time (all threads) beside the wall time: on a shared
machine the wall time is worth what its load allows.
"""

from __future__ import annotations

import os
import time
import tomllib
from pathlib import Path

import numpy as np

from eqscan.atlas_study import atlas_cases, compute_atlas
from eqscan.atlas.f16 import multistart_case
from eqscan.config.loader import apply_overrides, build_config
from eqscan.config.schema import StudyConfig
from eqscan.multistart.run import _wrapped_distance, aircraft_system
from eqscan.study import load_aero

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "atlas.toml"
TARGET_S = 600.0
QUICK = ['atlas.dimensions=[{key = "controls.de_deg", range = "-5:5:5"}, '
         '{key = "controls.dr_deg", range = "-5:5:5"}]', "atlas.multistart_stride=2",
         'multistart.grid.kind="sobol"', "multistart.grid.n_sobol=2048",
         "multistart.chunk_size=2048"]


def _config(overrides: list[str]):
    tree = apply_overrides(tomllib.loads(CONFIG.read_text()), overrides)
    return build_config(StudyConfig, tree, origin=str(CONFIG)), tree


def sample_cases(multistarted: np.ndarray, n: int) -> list[int]:
    """``n`` cases without a multistart of their own, evenly spread over the grid (C order)."""
    free = np.flatnonzero(~multistarted.ravel())
    return [int(free[k]) for k in np.linspace(0, free.size - 1, min(n, free.size)).astype(int)]


def check_case(aero, atlas: dict, case, j: int) -> dict:
    """Equilibria of the full multistart at case j missing from the atlas's list there."""
    full = multistart_case(aero, case)["clusters"]["x"]
    mine = atlas["x"].reshape(-1, *atlas["x"].shape[-2:])[j]
    mine = mine[atlas["present"].reshape(-1, mine.shape[0])[j]]
    system = aircraft_system(aero, case.aircraft, case.controls_deg, case.multistart)
    tol = 10 * case.multistart.cluster_tol
    missing = [k for k, x in enumerate(full)
               if not len(mine) or np.min(_wrapped_distance(system, mine, x)) > tol]
    return {"case": j, "controls_deg": case.controls_deg.tolist(), "n_full": len(full),
            "n_atlas": len(mine), "missing": missing}


def run(*, quick: bool = False, n_sample: int = 3, log=print) -> dict:
    config, tree = _config(QUICK if quick else [])
    _, aero = load_aero(config.aero)
    load0 = os.getloadavg()
    log(f"atlas: {config.atlas.shape} cases, multistart stride {config.atlas.multistart_stride}")
    t0, c0 = time.perf_counter(), time.process_time()
    atlas = compute_atlas(config, tree, str(CONFIG), quiet=True)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    load1 = os.getloadavg()
    log(f"atlas: {wall:.1f} s wall, {cpu:.1f} s CPU (load {load0[0]:.1f} -> {load1[0]:.1f})")
    full_cfg, _ = _config(QUICK[:2] + ["multistart.grid.n_sobol=8192", 'multistart.grid.kind="sobol"',
                                       "multistart.chunk_size=8192"] if quick else [])
    cases = atlas_cases(full_cfg, None, str(CONFIG))
    checks = []
    for j in sample_cases(atlas["multistarted"], 1 if quick else n_sample):
        checks.append(check_case(aero, atlas, cases[j], j))
        log(f"atlas: case {j}: full multistart {checks[-1]['n_full']}, atlas "
            f"{checks[-1]['n_atlas']}, missing {checks[-1]['missing']}")
    outcomes = np.bincount(atlas["tracks"]["outcome"], minlength=6)
    return {"shape": list(atlas["shape"]), "wall_s": wall, "cpu_s": cpu, "target_s": TARGET_S,
            "load_average_before": load0, "load_average_after": load1,
            "n_equilibria": int(atlas["counts"]["n_equilibria"].sum()),
            "n_continuation": int(atlas["counts"]["n_continuation"].sum()),
            "n_multistart_cases": int(atlas["multistarted"].sum()),
            "n_folds": int(len(atlas["folds"]["s"])), "rounds": int(atlas["rounds"]),
            "tracks": {"newton": int(outcomes[0]), "arclength": int(outcomes[1]),
                       "fold": int(outcomes[2]), "unresolved": int(outcomes[3]),
                       "reverse": int(outcomes[4]), "left_range": int(outcomes[5])},
            "sample": checks,
            "complete_on_sample": all(not c["missing"] for c in checks)}
