"""(b) Multistart solves/s and (c) continuation points/s, against SciPy loops.

Multistart: :func:`eqscan.multistart.run.solve_starts` (refilled pool of LM lanes, see
:mod:`eqscan.solve.batched`) on the F-16 equilibrium problem of
:mod:`eqscan.multistart.equilibrium` at zero controls, from Sobol' starts in the default
box (1e2 … 1e6; a size whose predicted time exceeds the case budget is reported, not run)
and from the 63,000-start ``MultistartGrid()`` grid (|ω| only; the study default is 73,500). Baseline: ``scipy.optimize.least_squares``
(MINPACK LM, 2-point Jacobian) per start on the same weighted residual, written with
:class:`eqscan.bench.numpy_model.ScipyPointModel`, on a sample; per-start time extrapolated.

Continuation: :func:`eqscan.continuation.equilibrium.continue_from_zero_gravity`, the full
C_W branch from the first zero-gravity equilibrium of the default scan, timed after a
first (compiling) call. Baseline: natural-parameter continuation through the same values
of σ = √C_W, ``scipy.optimize.root`` (hybr) per point from the previous solution plus the
eigenvalues of a finite-difference Jacobian of the complete model (as eqscan reports).

``--quick`` swaps the F-16 problems for small manufactured ones through the same eqscan
entry points (``solve_starts``, ``continue_branch``) so that the smoke test runs in seconds.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import time

import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares, root

from eqscan.bench.numpy_model import ScipyPointModel
from eqscan.bench.timing import repeat
from eqscan.multistart import equilibrium as meq
from eqscan.multistart import run as ms
from eqscan.multistart.starts import MultistartGrid, sobol_starts
from eqscan.solve.batched import BatchSettings, n_shares, share_bounds, thread_shares
from eqscan.solve.status import Status

GROUPS = ("A", "mu", "Ix", "Iy", "Iz", "Ixz", "h", "k2", "k5", "x_cg")


def _groups(P) -> dict:
    return {k: float(getattr(P, k)) for k in GROUPS}


# ------------------------------------------------------------------ multistart
def _ms_row(n: int, out: dict, wall: float, settings: ms.MultistartSettings) -> dict:
    st = out["status"]
    return {"n_starts": n, "solve_s": wall, "solves_per_s": n / wall,
            "per_start_s": wall / n, "converged_fraction": float(np.mean(st == Status.CONVERGED)),
            "median_iterations": float(np.median(out["iterations"])),
            "mean_iterations": float(np.mean(out["iterations"])),
            "lane_occupancy": lane_occupancy(out["iterations"], settings)}


def lane_occupancy(iterations: np.ndarray, settings: ms.MultistartSettings) -> float:
    """Busy lanes over all lane slots the pools ran, from the per-start iteration counts.

    A start holds a lane for its iterations plus its first evaluation; a freed lane takes
    the next start at once (the pool's refill rule), so each pool of C lanes runs for the
    makespan of a greedy list schedule of its share on C machines. Chunks of
    ``settings.chunk_size`` are solved one after another, each cut into
    :func:`eqscan.solve.batched.thread_shares` run at the same time; a chunk lasts as long
    as its longest share. Returns Σ(iterations + 1) / (C · threads · Σ chunk makespans):
    1 means no idle lane; what is missing is the pools' tails and the shares' imbalance."""
    busy = np.asarray(iterations, np.int64) + 1
    c, m = settings.solve.pool_size, settings.chunk_size
    span, width = 0, 1
    for lo in range(0, busy.size, m):
        chunk = busy[lo:lo + m]
        shares = share_bounds(chunk.size, n_shares(chunk.size, settings.solve))
        width = max(width, len(shares))
        span += max(_makespan(chunk[a:b], c) for a, b in shares)
    return float(busy.sum() / (c * width * span)) if span else 1.0


def _makespan(busy: np.ndarray, lanes: int) -> int:
    """Pool-iterations to run starts needing ``busy`` iterations each, in order, on
    ``lanes`` lanes that each take the next start when free."""
    free = [0] * lanes
    for b in busy.tolist():
        heapq.heappush(free, heapq.heappop(free) + b)
    return max(free)


def _thread_check(system, starts_of, settings, rows, quick: bool, log) -> dict | None:
    """10⁵ starts (the target's size; else the largest size that ran), solved again with the
    default threads and by one pool from one host thread, back to back: both rates, and
    the unique equilibria of both (``classify``), which must be the same states."""
    ran = [r["n_starts"] for r in rows if not r.get("skipped")]
    if not ran:
        return None
    n = 100_000 if 100_000 in ran else ran[-1]
    one = dataclasses.replace(settings, solve=dataclasses.replace(settings.solve, threads=1))
    starts = starts_of(n)
    log(f"multistart: {n} starts, one host thread ...")
    out = {k: ms.solve_starts(system, starts, s) for k, s in (("default", settings),
                                                                ("one_thread", one))}
    eq = {k: ms.classify(system, o, settings)["x"] for k, o in out.items()}
    same = (eq["default"].shape == eq["one_thread"].shape
            and bool(np.all(eq["default"] == eq["one_thread"])))
    rates = {k: n / o["solve_s"] for k, o in out.items()}
    return {"n_starts": n, "threads": len(thread_shares(starts, settings.solve)), "quick": quick,
            "solves_per_s": rates["default"], "one_thread_solves_per_s": rates["one_thread"],
            "speedup": rates["default"] / rates["one_thread"],
            "unique_equilibria": int(eq["default"].shape[0]), "same_equilibria": same,
            "same_per_start": bool(all(np.array_equal(out["default"][k], out["one_thread"][k])
                                       for k in ("x", "status", "iterations")))}


def _scipy_ls(fun, x0s, x_scale, tol) -> dict:
    """least_squares per start (MINPACK LM); per-start time and convergence."""
    times, conv = [], 0
    for x0 in x0s:
        t0 = time.perf_counter()
        r = least_squares(fun, x0, method="lm", x_scale=x_scale, xtol=1e-12, ftol=1e-12,
                          gtol=1e-12, max_nfev=2000)
        times.append(time.perf_counter() - t0)
        conv += bool(np.all(np.isfinite(r.fun)) and np.max(np.abs(r.fun)) <= tol)
    t = float(np.sum(times))
    return {"n_sample": len(x0s), "total_s": t, "per_start_s": t / len(x0s),
            "solves_per_s": len(x0s) / t, "converged_fraction": conv / len(x0s),
            "median_start_s": float(np.median(times)), "extrapolated": True}


def _aircraft_problem(aero, aircraft, tables, pool_size: int | None = None):
    if pool_size is None:
        settings = ms.MultistartSettings()
    else:                                   # chunks that keep a large (GPU) pool busy
        chunk = max(ms.MultistartSettings().chunk_size, 4 * pool_size)
        settings = ms.MultistartSettings(solve=BatchSettings(pool_size=pool_size),
                                         chunk_size=chunk)
    system = ms.aircraft_system(aero, aircraft, (0.0, 0.0, 0.0), settings)
    pb = meq.case_params(aircraft, (0.0, 0.0, 0.0), settings.thrust_fraction,
                         settings.reference_speed_mps)        # the system's one case
    Pd, C_T = _groups(pb.P), float(pb.C_T)
    weights = np.asarray(meq.row_weights(pb.P))
    model = ScipyPointModel(tables, (0.0, 0.0, 0.0), aero.lef_blend_deg)
    rows, C_W = np.array(meq.ROWS), float(pb.P.C_W)

    def residual_np(X):
        lc = Pd["k2"] * math.degrees(X[1])
        x = np.concatenate([X[:6], [lc, lc + Pd["k5"]], X[6:]])
        return model.rhs(x, C_T, C_W, Pd)[rows] * weights

    return settings, system, residual_np


def _manufactured_problem():
    """f(x) = (x0² − 1, x1² − 4, x2 − x0 x1): four roots, through the same core."""
    def f(x):
        return jnp.stack([x[0] ** 2 - 1.0, x[1] ** 2 - 4.0, x[2] - x[0] * x[1]])

    def f_np(x):
        return np.array([x[0] ** 2 - 1.0, x[1] ** 2 - 4.0, x[2] - x[0] * x[1]])
    system = ms.System(f, (), np.ones(3), lambda s: np.asarray(s, dtype=float))
    settings = ms.MultistartSettings(solve=BatchSettings(pool_size=64))
    return settings, system, f_np


def bench_multistart(aero, aircraft, tables, *, quick: bool, budget_s: float, log=print,
                     pool_size: int | None = None) -> dict:
    if quick:
        settings, system, res_np = _manufactured_problem()
        ranges = {f"x{i}": (-3.0, 3.0, 0) for i in range(3)}
        sizes, grid_n, n_sample, problem = [100, 1000], None, 20, "manufactured (3 unknowns)"
    else:
        settings, system, res_np = _aircraft_problem(aero, aircraft, tables, pool_size)
        ranges = settings.start_ranges()
        sizes, grid_n, n_sample, problem = [100, 1000, 10_000, 100_000, 1_000_000], 63_000, 12, \
            "F-16 complete model, 8 unknowns, zero controls, T = 0.2 T_max"
    starts_of = lambda n: sobol_starts(ranges, n, 0) if not quick else \
        np.random.default_rng(0).uniform(-3, 3, (n, 3))
    first = starts_of(1)[0]
    log("multistart: compile ...")
    compile_s = ms.warm_up(system, settings.solve, first)
    rows, last_rate = [], None
    for n in sizes:
        predicted = n / last_rate if last_rate else None
        if predicted is not None and predicted > budget_s:
            rows.append({"n_starts": n, "skipped": True, "predicted_s": predicted})
            continue
        starts = starts_of(n)
        log(f"multistart: {n} starts ...")
        reps = 3 if n <= 1000 else 1
        outs = []
        t = repeat(lambda: outs.append(ms.solve_starts(system, starts, settings)), reps)
        row = _ms_row(n, outs[-1], t["min_s"], settings)
        row.update(min_s=t["min_s"], median_s=t["median_s"], repeats=t["repeats"])
        rows.append(row)
        last_rate = row["solves_per_s"]
    threads = _thread_check(system, starts_of, settings, rows, quick, log)
    grid = None
    if grid_n:
        g = ms.MultistartSettings(grid=MultistartGrid(), omega_sense="positive")
        starts = g.starts()
        log(f"multistart: default grid, {starts.shape[0]} starts ...")
        t0 = time.perf_counter()
        out = ms.solve_starts(system, starts, settings)
        grid = _ms_row(starts.shape[0], out, time.perf_counter() - t0, settings)
    log("multistart: SciPy least_squares per start (sample) ...")
    x0s = system.to_unknowns(starts_of(n_sample))
    sp = _scipy_ls(res_np, x0s, system.x_scale, settings.solve.tol)
    ran = [r for r in rows if not r.get("skipped")]
    best = max(ran, key=lambda r: r["solves_per_s"])
    return {"problem": problem, "compile_s": compile_s, "sizes": rows, "default_grid": grid,
            "host_threads": threads,
            "scipy_least_squares": sp,
            "speedup_per_start_vs_scipy": sp["per_start_s"] / best["per_start_s"],
            "speedup_at": best["n_starts"]}


# ------------------------------------------------------------------ continuation
def _cubic(x, lam):
    return x ** 3 - x + lam


def bench_continuation(aero, aircraft, tables, *, quick: bool, log=print) -> dict:
    if quick:
        return _continuation_manufactured()
    from eqscan.continuation import equilibrium as ce
    from eqscan.scan.driver import scan
    log("continuation: default zero-gravity scan (seeds) ...")
    t0 = time.perf_counter()
    res = scan(aero, aircraft, (0.0, 0.0, 0.0))
    scan_s = time.perf_counter() - t0
    y7 = res.equilibria["y"][0]
    pb = ce.make_problem(aero, aircraft)
    s = ce.EquilibriumContinuationSettings()
    log("continuation: C_W branch (first call compiles) ...")
    t0 = time.perf_counter()
    br = ce.continue_from_zero_gravity(pb, y7, (0.0, 0.0, 0.0), s)
    first = time.perf_counter() - t0
    t = repeat(lambda: ce.continue_from_zero_gravity(pb, y7, (0.0, 0.0, 0.0), s), 3)
    n = len(br)
    log("continuation: SciPy root per point ...")
    sp = _scipy_branch(br, pb, tables, aero)
    out = {"problem": "F-16 C_W branch from the first zero-gravity equilibrium",
           "n_points": n, "first_call_s": first, "compile_s": max(first - t["median_s"], 0.0),
           "min_s": t["min_s"], "median_s": t["median_s"], "repeats": t["repeats"],
           "points_per_s": n / t["min_s"], "end_reason": br.end_reason,
           "special_points": [p.kind for p in br.special], "scipy_root": sp,
           "default_scan_s": scan_s, "default_scan_equilibria": int(len(res.equilibria["y"]))}
    out["speedup_vs_scipy"] = sp["branch_s_extrapolated"] / out["min_s"]
    return out


def _scipy_branch(br, pb, tables, aero, max_points: int = 60) -> dict:
    """Natural-parameter continuation in σ = √C_W over the branch's own σ values."""
    model = ScipyPointModel(tables, (0.0, 0.0, 0.0), aero.lef_blend_deg)
    P1 = _groups(pb.P1)
    sig = np.sqrt(np.asarray(br.C_W, float))
    z_prev = np.asarray(br.state[0, 1:], float)
    idx = np.arange(min(len(br), max_points))
    times, conv, dev = [], 0, 0.0

    def groups(s):
        return {**P1, "h": P1["h"] * s}

    for i in idx:
        P, C_W = groups(sig[i]), sig[i] ** 2
        t0 = time.perf_counter()
        f = lambda z: model.rhs(np.concatenate([[1.0], z]), None, C_W, P)[1:]
        r = root(f, z_prev, method="hybr", options={"xtol": 1e-12})
        x = np.concatenate([[1.0], r.x])
        f0, C_T = model.rhs(x, None, C_W, P, return_thrust=True)
        jac = np.empty((10, 10))
        for j in range(10):
            e = np.zeros(10)
            e[j] = 1e-7 * max(1.0, abs(x[j]))
            jac[:, j] = (model.rhs(x + e, C_T, C_W, P) - f0) / e[j]
        np.linalg.eigvals(jac)
        times.append(time.perf_counter() - t0)
        conv += bool(r.success and np.max(np.abs(r.fun)) < 1e-9)
        dev = max(dev, float(np.max(np.abs(r.x[:5] - br.state[i, 1:6]))))
        z_prev = r.x
    per = float(np.mean(times))
    return {"n_points_solved": int(idx.size), "per_point_s": per, "points_per_s": 1.0 / per,
            "branch_s_extrapolated": per * len(br), "converged_fraction": conv / idx.size,
            "max_abs_dev_from_eqscan_first5": dev, "extrapolated": idx.size < len(br),
            "note": "natural parameter in sigma over eqscan's points; spline tables"}


def _continuation_manufactured() -> dict:
    from eqscan.continuation.arclength import continue_branch
    from eqscan.continuation.settings import ContinuationSettings
    s = ContinuationSettings(ds=0.05, ds_max=0.1, lam_min=-1.0, lam_max=1.0, max_steps=200)
    run = lambda: continue_branch(_cubic, np.array([1.2]), -0.5, s)
    t0 = time.perf_counter()
    br = run()
    first = time.perf_counter() - t0
    t = repeat(run, 3)
    times = []
    x = np.asarray(br.x[0], float)
    for lam in br.lam[: min(len(br), 40)]:
        t1 = time.perf_counter()
        r = root(lambda y: y ** 3 - y + lam, x, method="hybr")
        times.append(time.perf_counter() - t1)
        x = r.x
    per = float(np.mean(times))
    n = len(br)
    return {"problem": "manufactured: x^3 - x + lam (fold)", "n_points": n, "first_call_s": first,
            "compile_s": max(first - t["median_s"], 0.0), "min_s": t["min_s"],
            "median_s": t["median_s"], "repeats": t["repeats"], "points_per_s": n / t["min_s"],
            "end_reason": br.end_reason, "special_points": [p.kind for p in br.special],
            "scipy_root": {"per_point_s": per, "points_per_s": 1.0 / per,
                           "branch_s_extrapolated": per * n, "extrapolated": True},
            "speedup_vs_scipy": per * n / t["min_s"]}


# ------------------------------------------------------------------ baselines (issue 13)
def bench_baselines(aero, aircraft, tables, *, quick: bool, log=print,
                    pool_size: int | None = None) -> dict:
    """eqscan's multistart against SciPy least_squares (≥ 100 starts, finite differences
    and exact Jacobian) and vmapped optimistix LM / Newton, all from the same starts
    (:mod:`eqscan.bench.baselines`): per start and per equilibrium found."""
    from eqscan.bench import baselines as bl
    if quick:
        settings, system, _ = _manufactured_problem()
        starts = np.random.default_rng(1).uniform(-3, 3, (256, 3))
        n_scipy, problem = 20, "manufactured (3 unknowns)"
    else:
        settings, system, _ = _aircraft_problem(aero, aircraft, tables, pool_size)
        starts = sobol_starts(settings.start_ranges(), 8192, 1)
        n_scipy, problem = 100, "F-16 complete model, 8 unknowns, zero controls, T = 0.2 T_max"
    x0s, tol = system.to_unknowns(starts), settings.solve.tol
    log(f"baselines: eqscan on {len(starts)} starts ...")
    # compiled and run once on the first batch, as optimistix's first call is (timed apart)
    batch = pool_size or bl.OPTX_BATCH
    t0 = time.perf_counter()
    ms.solve_starts(system, starts[:batch], settings)
    compile_s = time.perf_counter() - t0
    runs = {"eqscan": _eqscan_run(system, starts, settings, compile_s),
            "eqscan_sample": _eqscan_run(system, starts[:n_scipy], settings, compile_s)}
    for method in ("lm", "newton") if bl.have_optimistix() else ():
        log(f"baselines: optimistix {method} under vmap ...")
        runs[f"optimistix_{method}"] = bl.optimistix_batched(
            system, x0s, method, tol, settings.solve.max_iter, batch=batch)
    log(f"baselines: SciPy least_squares on {n_scipy} starts (2-point, exact Jacobian) ...")
    for name, jac in (("scipy_fd", False), ("scipy_jac", True)):
        runs[name] = bl.scipy_loop(system, x0s[:n_scipy], tol, jac)
    ref = bl.clusters_of(system, runs["eqscan"]["per_start"], settings)
    rows = {k: bl.summarise(k, r, system, settings, ref, 1e-3) for k, r in runs.items()}
    return {"problem": problem, "n_starts": len(starts), "n_scipy": n_scipy,
            "optimistix": bl.have_optimistix() or "not installed (pip install 'eqscan[bench]')",
            "eqscan_unique_equilibria": int(len(ref)), "match_tol_scaled": 1e-3,
            "methods": rows, "speedups": _speedups(rows)}


def _eqscan_run(system, starts, settings, compile_s) -> dict:
    out = ms.solve_starts(system, starts, settings)
    return {"per_start": {k: out[k] for k in ("x", "status", "residual")},
            "total_s": out["solve_s"], "n_starts": len(starts), "compile_s": compile_s}


def _speedups(rows: dict) -> dict:
    """eqscan against each baseline: per start, and per equilibrium found (SciPy on its
    sample against eqscan on the same sample)."""
    out = {}
    for k, r in rows.items():
        if not k.startswith(("scipy", "optimistix")):
            continue
        e = rows["eqscan_sample" if k.startswith("scipy") else "eqscan"]
        pe, pb = e["s_per_equilibrium_found"], r["s_per_equilibrium_found"]
        out[k] = {"per_start": r["per_start_s"] / rows["eqscan"]["per_start_s"],
                  "per_equilibrium_found": pb / pe if pe and pb else None,
                  "per_equilibrium_compared_on": e["n_starts"]}
    return out
