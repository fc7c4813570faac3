"""Benchmark of many multistart cases in one lane pool against the same cases one by one,
and the multistart rate at 10⁵ starts with the default solver and the stall window.

Section ``cases`` of ``python -m eqscan.bench --sections cases`` (opt-in). Per-case cost:
C cases of a control grid (δe × δr, T = 0.2 T_max) from a small start grid each, as one
:func:`~eqscan.multistart.cases.multistart_cases_job` (compilation timed apart), against
single-case :func:`~eqscan.multistart.run.multistart_job` runs of a sample of the same
cases, warm, their mean cost times C (labelled *extrapolated*). 1000 cases use a reduced
start grid (stated in the result). The 10⁵-start rate: scrambled Sobol' starts in the
study's box at u = 0, both solver profiles in the same run, with their unique equilibria.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from eqscan.multistart.cases import Cases, multistart_cases_job
from eqscan.multistart.run import MultistartSettings, multistart_job
from eqscan.multistart.starts import MultistartGrid

#: 2 speeds × 3 α × 2 β × 3 signed rates × 2 θ × 3 φ = 216 starts per case
SMALL_GRID = MultistartGrid(v_count=2, alpha_count=3, beta_count=2, omega_count=2,
                            theta_count=2, phi_count=3)
#: 1 × 3 × 2 × 3 × 2 × 2 = 72 starts per case (the 1000-case row)
REDUCED_GRID = dataclasses.replace(SMALL_GRID, v_count=1, phi_count=2)
#: the stall-window profile measured beside the default (docs/performance.md)
FAST_SOLVE = dict(gtol=1e-2, stall_window=10, stall_factor=0.5)


def _control_grid(n: int) -> Cases:
    """n cases on a δe × δr grid (as square as n allows) at T = 0.2 T_max."""
    a = int(np.floor(np.sqrt(n)))
    while n % a:
        a -= 1
    return Cases.grid({"de_deg": np.linspace(-10.0, 10.0, a),
                       "dr_deg": np.linspace(-20.0, 20.0, n // a)}, (0.0, 0.0, 0.0), 0.2)


def _timed_job(job) -> tuple[list[dict], float, float]:
    """(results, seconds after compilation, compile seconds)."""
    t0 = time.perf_counter()
    blocks = [job.compute_block(i) for i in range(job.n_blocks)]
    out = job.finish(blocks)
    out = out if isinstance(out, list) else [out]
    compile_s = out[0]["timing"]["compile_s"]
    return out, time.perf_counter() - t0 - compile_s, compile_s


def per_case_cost(aero, aircraft, n_cases: int, grid: MultistartGrid, n_single: int,
                  log=print) -> dict:
    """One row: batched cost per case against single-case runs of ``n_single`` cases."""
    settings = MultistartSettings(grid=grid)
    cases = _control_grid(n_cases)
    log(f"cases: {n_cases} cases x {settings.n_starts} starts in one pool ...")
    t_cpu = time.process_time()
    results, batched_s, compile_s = _timed_job(multistart_cases_job(aero, aircraft, cases,
                                                                    settings))
    batched_cpu = time.process_time() - t_cpu
    pick = np.linspace(0, n_cases - 1, min(n_single, n_cases)).round().astype(int)
    singles = [_timed_job(multistart_job(aero, aircraft, cases.controls_deg[k], settings))[1]
               for k in pick]
    single = float(np.mean(singles))
    return {"n_cases": n_cases, "starts_per_case": settings.n_starts,
            "grid": "reduced (72 starts/case)" if grid == REDUCED_GRID else "small (216/case)",
            "batched_s": batched_s, "batched_cpu_s": batched_cpu, "compile_s": compile_s,
            "batched_per_case_s": batched_s / n_cases,
            "single_per_case_s": single, "single_sample": len(singles),
            "single_extrapolated_s": single * n_cases,
            "single_label": f"mean of {len(singles)} warm single-case runs x {n_cases}",
            "speedup_per_case": single / (batched_s / n_cases),
            "equilibria_found": int(sum(len(r["clusters"]["count"]) for r in results))}


def rate_at(aero, aircraft, n_starts: int, log=print) -> dict:
    """Solves/s at ``n_starts`` Sobol' starts (u = 0, T = 0.2 T_max): the default solver
    and the stall-window profile, one after the other, with their unique equilibria."""
    base = MultistartSettings(grid=MultistartGrid(kind="sobol", n_sobol=n_starts))
    rows = {}
    warm = dataclasses.replace(base, grid=MultistartGrid(kind="sobol", n_sobol=300))
    for name, solve in (("default", base.solve),
                        ("stall_window", dataclasses.replace(base.solve, **FAST_SOLVE))):
        s = dataclasses.replace(base, solve=solve)
        _timed_job(multistart_job(aero, aircraft, (0.0, 0.0, 0.0),
                                  dataclasses.replace(warm, solve=solve)))   # compile apart
        log(f"cases: {n_starts} starts, solver {name} ...")
        job = multistart_job(aero, aircraft, (0.0, 0.0, 0.0), s)
        t_cpu = time.process_time()
        out, solve_s, compile_s = _timed_job(job)
        r = out[0]
        it = r["per_start"]["iterations"].astype(np.int64) + 1
        rows[name] = {"n_starts": n_starts, "solve_s": r["timing"]["solve_s"],
                      "solves_per_s": r["timing"]["solves_per_s"],
                      "cpu_s": time.process_time() - t_cpu,
                      "lane_iterations_per_start": float(it.mean()),
                      "n_equilibria": len(r["clusters"]["count"]),
                      "status_counts": r["status_counts"], "settings": dataclasses.asdict(solve),
                      "_x": r["clusters"]["x"]}
    a, b = rows["default"].pop("_x"), rows["stall_window"].pop("_x")
    scale = np.array([0.1, 0.1, 0.1, 0.01, 0.01, 0.01, 0.5, 0.5])
    same = len(a) == len(b) and all(np.min(np.max(np.abs(b - x) / scale, axis=1)) <= 1e-6
                                    for x in a)
    return {**rows, "same_unique_equilibria": bool(same),
            "speedup": rows["stall_window"]["solves_per_s"] / rows["default"]["solves_per_s"]}


def run(aero, aircraft, *, quick: bool, log=print) -> dict:
    """The section: per-case cost at 10, 100, 1000 cases (quick: 4, 16) and the rate at
    10⁵ starts (quick: 2000)."""
    sizes = [(4, SMALL_GRID, 2), (16, REDUCED_GRID, 2)] if quick else \
        [(10, SMALL_GRID, 5), (100, SMALL_GRID, 5), (1000, REDUCED_GRID, 5)]
    for grid in {g for _, g, _ in sizes}:       # compile the pool and per-equilibrium code
        _timed_job(multistart_cases_job(aero, aircraft, _control_grid(2),
                                        MultistartSettings(grid=grid)))
    rows = [per_case_cost(aero, aircraft, n, g, k, log) for n, g, k in sizes]
    return {"per_case": rows, "rate": rate_at(aero, aircraft, 2000 if quick else 100_000, log)}
