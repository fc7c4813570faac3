"""``python -m benchmarks [--quick] [-o results.json] [--plot docs/performance.png]``.

One run on one machine: (a) the σ-field grid scan, (b) the multistart, (c) the C_W
continuation, each against its NumPy / SciPy baseline in the same run, with compile
time apart from run time, peak memory, the XLA cost per grid point against this
machine's calibrated FLOP/s and bandwidth, and the targets as pass/fail lines (reported,
never asserted). JAX picks the device (``jax.devices()``), so the same command runs on a
GPU. See docs/performance.md.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path

import numpy as np

TARGETS = {"scan_points_per_s": 1e7, "multistart_speedup_per_start": 1000.0,
           "multistart_63k_s": 30.0, "branch_s": 5.0, "scan_points_per_s_round2": 4e7,
           "speedup_vs_optimistix": 3.0, "gpu_scan_points_per_s": 1e9,
           "gpu_multistart_solves_per_s": 1e6, "multistart_solves_per_s": 1e4}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="eqscan bench", description=__doc__.split("\n\n")[1])
    p.add_argument("--quick", action="store_true",
                   help="tiny sizes and manufactured solve problems: a smoke test in seconds")
    p.add_argument("-o", "--output", default="benchmarks/results.json", help="JSON results")
    p.add_argument("--plot", default=None,
                   help="PNG of throughput vs work size (default docs/performance.png; none "
                        "with --quick unless given; 'none': no figure)")
    p.add_argument("--budget", type=float, default=None,
                   help="seconds per case; a size predicted to exceed it is skipped "
                        "(default 200, quick 20)")
    p.add_argument("--sections", default="scan,multistart,baselines,continuation",
                   help="comma-separated subset of scan, multistart, baselines (SciPy "
                        "least_squares and vmapped optimistix on the same starts; needs "
                        "eqscan[bench]), continuation, "
                        "bifurcation (opt-in: generic diagram and fold curve), "
                        "f16_bifurcation (opt-in: F-16 diagram and fold curve vs SciPy), "
                        "cases (opt-in: many multistart cases in one pool vs one by one, "
                        "and the rate at 1e5 starts), "
                        "certify (opt-in: the interval certificate of the paper's case), "
                        "atlas (opt-in: the 21 x 21 atlas of configs/atlas.toml, sampled "
                        "against full multistarts), "
                        "refine (opt-in: the scan's refinement against vmapped Newton on "
                        "the same candidates)")
    p.add_argument("--scan-chunk-rows", type=int, default=None,
                   help="most α-rows per scan block, the blocks of near-equal size (default: "
                        "the scan's, blocks of at most 2^18 points; a GPU wants ~1000 rows)")
    p.add_argument("--pool-size", type=int, default=None,
                   help="solver lanes of the multistart (default: the solver's, 256; a GPU "
                        "wants ~1e5)")
    return p


def _log(msg: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def run(args) -> dict:
    import jax

    import eqscan  # noqa: F401  (float64)
    from eqscan.bench import machine, scan_bench, solve_bench
    from eqscan.model.aero import build_aero
    from eqscan.model.aircraft import Aircraft
    from eqscan.model.tables import load_tables

    budget = args.budget if args.budget is not None else (20.0 if args.quick else 200.0)
    sections = {s.strip() for s in args.sections.split(",") if s.strip()}
    t_start = time.perf_counter()
    res = {"meta": {"timestamp": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
                    "argv": sys.argv[1:], "quick": bool(args.quick), "budget_s": budget,
                    "machine": machine.machine_info(), "versions": machine.versions(),
                    "device": machine.device_info()}}
    _log("calibration ...")
    res["meta"]["calibration"] = machine.calibrate(256 if args.quick else 1024,
                                                   mem_mb=32 if args.quick else 256)
    tables = load_tables()
    aero, aircraft = build_aero(tables, "c1"), Aircraft()
    P = aircraft.nondim(0.0)
    memory = {"max_rss_mb_start": machine.max_rss_mb()}
    if "scan" in sections:
        res["scan"] = scan_bench.run(aero, tables, P, quick=args.quick, budget_s=budget, log=_log,
                                     chunk_rows=args.scan_chunk_rows)
        memory["max_rss_mb_after_scan"] = machine.max_rss_mb()
    if "multistart" in sections:
        res["multistart"] = solve_bench.bench_multistart(aero, aircraft, tables, quick=args.quick,
                                                         budget_s=budget, log=_log,
                                                         pool_size=args.pool_size)
        memory["max_rss_mb_after_multistart"] = machine.max_rss_mb()
    if "baselines" in sections:
        res["baselines"] = solve_bench.bench_baselines(aero, aircraft, tables, quick=args.quick,
                                                       log=_log, pool_size=args.pool_size)
        memory["max_rss_mb_after_baselines"] = machine.max_rss_mb()
    if "continuation" in sections:
        res["continuation"] = solve_bench.bench_continuation(aero, aircraft, tables,
                                                             quick=args.quick, log=_log)
        memory["max_rss_mb_after_continuation"] = machine.max_rss_mb()
    if "bifurcation" in sections:
        from eqscan.bench import bifurcation_bench
        res["bifurcation"] = bifurcation_bench.run(quick=args.quick, log=_log)
    if "cases" in sections:
        from eqscan.bench import cases_bench
        res["cases"] = cases_bench.run(aero, aircraft, quick=args.quick, log=_log)
    if "f16_bifurcation" in sections:
        from eqscan.bench import f16_bifurcation_bench
        res["f16_bifurcation"] = f16_bifurcation_bench.run(aero, quick=args.quick, log=_log)
    if "certify" in sections:
        from eqscan.bench import certify_bench
        res["certify"] = certify_bench.run(aero, P, quick=args.quick, log=_log)
    if "atlas" in sections:
        from eqscan.bench import atlas_bench
        res["atlas"] = atlas_bench.run(quick=args.quick, log=_log)
    if "refine" in sections:
        from eqscan.bench import refine_bench
        res["refine"] = refine_bench.run(aero, aircraft, quick=args.quick, log=_log)
    memory["max_rss_mb"] = machine.max_rss_mb()
    memory.update(machine.device_memory())
    res["memory"] = memory
    res["limits"] = _limits(res)
    res["targets"] = _targets(res)
    res["meta"]["total_s"] = time.perf_counter() - t_start
    res["meta"]["load_average_end"] = machine.machine_info()["load_average_1_5_15"]
    del jax
    return res


def _default_row(scan: dict) -> dict:
    n = scan["default_grid_points"]
    rows = [r for r in scan["sizes"] if r["n_points"] == n] or scan["sizes"]
    return max(rows, key=lambda r: r["n_points"] if r["n_points"] <= n else -1)


def _limits(res: dict) -> dict:
    """Achieved FLOP/s and bytes/s of the scan against the machine (roofline terms), and
    the elementwise roofline: seconds per point for the flops, the divisions, the square
    roots and the bytes (XLA's count, cache-resident: a block's intermediates fit in L2)
    at the rates one XLA loop fusion reaches here (calibration; XLA:CPU splits a loop
    fusion over the cores, as it does the scan's), the largest of which bounds the
    scan's rate on this machine. Were every counted byte DRAM traffic, the
    bound would be ``bytes_at_dram_triad_s_per_point`` (reported, not used: it is
    exceeded in practice)."""
    if "scan" not in res:
        return {}
    scan, cal = res["scan"], res["meta"]["calibration"]
    row = _default_row(scan)
    tot = scan["cost_analysis"]["total"]
    flops = tot["flops_per_point"] * row["per_s_best"]
    bw = tot["bytes_per_point"] * row["per_s_best"]
    # the nominal peak is the CPU's; on an accelerator only the calibrated matmul applies
    cpu = res["meta"]["device"]["backend"] == "cpu"
    peak = res["meta"]["machine"]["nominal_peak_f64_flops"] if cpu else None
    ops = tot.get("ops_per_point", {})
    terms = {"flops": tot["flops_per_point"] / cal["elementwise_fma_flops"],
             "divide": ops.get("divide", 0.0) / cal["divide_per_s"],
             "sqrt": ops.get("sqrt", 0.0) / cal["sqrt_per_s"],
             "bytes_at_cache_triad": tot["bytes_per_point"] / cal["triad_cache_bytes_per_s"]}
    bound = max(terms, key=terms.get)
    dram = tot["bytes_per_point"] / cal["triad_bytes_per_s"]
    return {"at_n_points": row["n_points"], "flops_per_point": tot["flops_per_point"],
            "bytes_per_point": tot["bytes_per_point"],
            "arithmetic_intensity_flop_per_byte": tot["flops_per_point"] / tot["bytes_per_point"],
            "achieved_flops": flops, "achieved_bytes_per_s": bw,
            "fraction_of_matmul_flops": flops / cal["matmul_f64_flops"],
            "fraction_of_nominal_peak": flops / peak if peak else None,
            "fraction_of_triad_bandwidth": bw / cal["triad_bytes_per_s"],
            "elementwise_roofline_s_per_point": terms, "binding_term": bound,
            "roofline_points_per_s": 1.0 / terms[bound],
            "bytes_at_dram_triad_s_per_point": dram,
            "fraction_of_roofline": row["per_s_best"] * terms[bound]}


def _targets(res: dict) -> list[dict]:
    quick = res["meta"]["quick"]
    out = []

    def add(name, value, target, ok, unit):
        out.append({"name": name, "value": value, "target": target, "unit": unit,
                    "pass": bool(ok) if value is not None else None, "quick_mode": quick})

    if "scan" in res:
        row = _default_row(res["scan"])
        for key in ("scan_points_per_s", "scan_points_per_s_round2"):
            add(f"scan >= {TARGETS[key]:.0e} grid points/s, both roots, float64 "
                f"({row['n_points']} points)", row["per_s_best"], TARGETS[key],
                row["per_s_best"] >= TARGETS[key], "points/s")
    if "multistart" in res:
        m = res["multistart"]
        add("multistart >= 1000x faster per start than the SciPy least_squares loop",
            m["speedup_per_start_vs_scipy"], TARGETS["multistart_speedup_per_start"],
            m["speedup_per_start_vs_scipy"] >= TARGETS["multistart_speedup_per_start"], "x")
        h = m.get("host_threads")
        if h and not h["quick"]:
            add(f"multistart >= 1e4 solves/s at {h['n_starts']:,} starts, the same unique "
                f"equilibria as one pool ({h['unique_equilibria']})", h["solves_per_s"],
                TARGETS["multistart_solves_per_s"],
                h["solves_per_s"] >= TARGETS["multistart_solves_per_s"] and h["same_equilibria"],
                "solves/s")
        g = m.get("default_grid")
        add("multistart: 6.3e4 starts <= 30 s", g["solve_s"] if g else None,
            TARGETS["multistart_63k_s"], g is not None and g["solve_s"] <= TARGETS["multistart_63k_s"], "s")
    if res["meta"]["device"]["backend"] != "cpu":
        _gpu_targets(res, add)
    if "baselines" in res:
        sp = res["baselines"]["speedups"]
        for k, target in (("scipy_fd", "multistart_speedup_per_start"),
                          ("scipy_jac", "multistart_speedup_per_start"),
                          ("optimistix_lm", "speedup_vs_optimistix"),
                          ("optimistix_newton", "speedup_vs_optimistix")):
            v = sp[k]["per_start"] if k in sp else None
            add(f"multistart per start >= {TARGETS[target]:g}x {k} (same starts)", v,
                TARGETS[target], v is not None and v >= TARGETS[target], "x")
    if "atlas" in res:
        a = res["atlas"]
        add(f"atlas {' x '.join(map(str, a['shape']))} <= 10 min on 2 cores (target: 21 x 21)",
            a["wall_s"], a["target_s"],
            a["wall_s"] <= a["target_s"], "s")
        add("atlas holds every equilibrium of the sampled full multistarts",
            float(a["complete_on_sample"]), 1.0, a["complete_on_sample"], "")
    if "continuation" in res:
        c = res["continuation"]
        add("full C_W branch <= 5 s after compilation", c["min_s"], TARGETS["branch_s"],
            c["min_s"] <= TARGETS["branch_s"], "s")
    if "certify" in res:
        c = res["certify"]
        add("certificate of the paper's case <= 60 s after compilation", c["warm_s"],
            c["target_s"], c["warm_s"] <= c["target_s"], "s")
    return out


def _gpu_targets(res: dict, add) -> None:
    """On an accelerator: scan ≥ 1e9 points/s, multistart ≥ 1e6 solves/s (issue 13)."""
    if "scan" in res:
        best = max(r["per_s_best"] for r in res["scan"]["sizes"])
        add("GPU: scan >= 1e9 grid points/s (best size)", best, TARGETS["gpu_scan_points_per_s"],
            best >= TARGETS["gpu_scan_points_per_s"], "points/s")
    if "multistart" in res:
        ran = [r["solves_per_s"] for r in res["multistart"]["sizes"] if not r.get("skipped")]
        best = max(ran) if ran else None
        add("GPU: multistart >= 1e6 solves/s (best size)", best,
            TARGETS["gpu_multistart_solves_per_s"],
            best is not None and best >= TARGETS["gpu_multistart_solves_per_s"], "solves/s")


def _fmt(x, unit=""):
    if x is None:
        return "—"
    if isinstance(x, str):
        return x
    a = abs(x)
    s = f"{x:.3g}" if a < 1e4 else f"{x:.3e}"
    return s + unit


def table(res: dict) -> str:
    """The results as a Markdown table (what docs/performance.md shows)."""
    lines = ["| case | work | eqscan | baseline | speed-up |", "|---|---|---|---|---|"]
    if "scan" in res:
        s = res["scan"]
        npy = {r["n_points"]: r for r in s["numpy_vectorised"]}
        sp = s["scipy_per_point"]
        for r in s["sizes"]:
            b = npy.get(r["n_points"])
            lines.append(f"| scan σ fields (pts/s, best/median; compile {r['compile_s']:.1f} s) "
                         f"| {r['n_points']:,} pts | {_fmt(r['per_s_best'])} / {_fmt(r['per_s_median'])} "
                         f"| NumPy {_fmt(b['per_s_best']) if b else '—'}; SciPy/pt {_fmt(sp['per_s'])} (extrap.) "
                         f"| {_fmt(r.get('speedup_vs_numpy'))}× NumPy, {_fmt(r['speedup_vs_scipy_per_point'])}× SciPy |")
        f = s["float32_vs_float64"]
        acc, cc = f["accuracy"]["sigma_q"], f["accuracy"]["crossing_cells"]
        lines.append(f"| scan float32 vs float64 | {f['n_points']:,} pts | f32 {_fmt(f['float32']['per_s_best'])}, "
                     f"f64 {_fmt(f['float64']['per_s_best'])} pts/s | σ_q rel. err median {_fmt(acc['median_rel_err'])}, "
                     f"p99 {_fmt(acc['p99_rel_err'])}; cells f64/f32/common "
                     f"{cc['float64']}/{cc['float32']}/{cc['common']} | {_fmt(f['speedup_float32'])}× |")
        if "single_program_ablation" in s:
            a = s["single_program_ablation"]
            lines.append(f"| ablation: block as one XLA program | {a['n_points']:,} pts | "
                         f"{_fmt(a['per_s_best'])} pts/s | — | — |")
    if "multistart" in res:
        m = res["multistart"]
        sp = m["scipy_least_squares"]
        for r in m["sizes"]:
            if r.get("skipped"):
                lines.append(f"| multistart (solves/s) | {r['n_starts']:,} starts | skipped "
                             f"(predicted {r['predicted_s']:.0f} s) | | |")
                continue
            lines.append(f"| multistart (solves/s; compile {m['compile_s']:.1f} s) | {r['n_starts']:,} starts | "
                         f"{_fmt(r['solves_per_s'])} ({r['converged_fraction']:.0%} conv., "
                         f"lanes {r['lane_occupancy']:.0%} busy) | "
                         f"SciPy least_squares {_fmt(sp['solves_per_s'])}/s (extrap.) | "
                         f"{_fmt(sp['per_start_s'] / r['per_start_s'])}× |")
        h = m.get("host_threads")
        if h:
            lines.append(f"| multistart, {h['threads']} host threads against one | {h['n_starts']:,} starts | "
                         f"{_fmt(h['solves_per_s'])}/s | one thread {_fmt(h['one_thread_solves_per_s'])}/s | "
                         f"{_fmt(h['speedup'])}× (equilibria {h['unique_equilibria']}, same: "
                         f"{h['same_equilibria']}; per start same bits: {h['same_per_start']}) |")
        g = m.get("default_grid")
        if g:
            lines.append(f"| multistart default grid | {g['n_starts']:,} starts | {g['solve_s']:.1f} s "
                         f"({_fmt(g['solves_per_s'])}/s) | SciPy {sp['per_start_s'] * g['n_starts']:.0f} s (extrap.) "
                         f"| {_fmt(sp['per_start_s'] / g['per_start_s'])}× |")
    lines += _baseline_lines(res.get("baselines"))
    if "continuation" in res:
        c = res["continuation"]
        sp = c["scipy_root"]
        lines.append(f"| continuation (compile {c['compile_s']:.1f} s) | {c['n_points']} points | "
                     f"{c['min_s']:.3f} s ({_fmt(c['points_per_s'])} pts/s) | SciPy root "
                     f"{sp['branch_s_extrapolated']:.3f} s ({_fmt(sp['points_per_s'])} pts/s) | "
                     f"{_fmt(c['speedup_vs_scipy'])}× |")
    for key, r in res.get("bifurcation", {}).items():
        lines.append(f"| {key.replace('_', ' ')}: {r['problem']} (compile {r['compile_s']:.1f} s) | "
                     f"{r['n_points']} points | {r['min_s']:.3f} s ({_fmt(r['points_per_s'])} pts/s) "
                     f"| — | — |")
    if "atlas" in res:
        a = res["atlas"]
        lines.append(f"| atlas {a['shape']} ({a['n_multistart_cases']} multistarts, load "
                     f"{a['load_average_before'][0]:.1f}) | {a['n_equilibria']} equilibria | "
                     f"{a['wall_s']:.1f} s ({a['cpu_s']:.0f} s CPU) | sample of full multistarts: "
                     f"{'complete' if a['complete_on_sample'] else 'MISSING'} | — |")
    for key, r in res.get("f16_bifurcation", {}).items():
        sp = r["scipy"]
        lines.append(f"| F-16 {key.replace('_', ' ')} (compile {r['compile_s']:.1f} s) | "
                     f"{r['n_points']} points | {r['min_s']:.3f} s ({_fmt(r['points_per_s'])} pts/s)"
                     f" | SciPy root {sp['s']:.3f} s ({_fmt(sp['points_per_s'])} pts/s) | "
                     f"{_fmt(r['speedup_vs_scipy'])}× |")
    for key, r in res.get("refine", {}).get("cases", {}).items():
        lines.append(f"| scan refinement, {key} (candidates/s, warm) | {r['candidates']:,} "
                     f"candidates | {_fmt(r['candidates_per_s'])} ({r['eqscan']['wall_s']:.2f} s) | "
                     f"vmapped Newton {_fmt(r['baseline_candidates_per_s'])} "
                     f"({r['baseline_vmapped_newton']['wall_s']:.2f} s); equilibria "
                     f"{r['n_eqscan']} / {r['n_baseline']}, same: {r['same_equilibria']} | "
                     f"{_fmt(r['speedup'])}× |")
    if "certify" in res:
        c, r = res["certify"], res["certify"]["result"]
        lines.append(f"| interval certificate (compile {c['compile_s']:.1f} s; load "
                     f"{c['load_average_start'][0]:.1f}) | {r['boxes_evaluated']:,} boxes | "
                     f"{c['warm_s']:.1f} s: {r['n_unique']} unique, "
                     f"{_fmt(r['undecided_area_deg2'])} deg² undecided | — | — |")
    return "\n".join(lines)


def _baseline_lines(b: dict | None) -> list[str]:
    """One row per method of the baselines section: rates, equilibria found, eqscan's ratio."""
    if not b:
        return []
    out = []
    for k, r in b["methods"].items():
        sp = b["speedups"].get(k)
        ratio = (f"{_fmt(sp['per_start'])}× per start, {_fmt(sp['per_equilibrium_found'])}× "
                 f"per equilibrium found" if sp else "—")
        out.append(f"| multistart {k} | {r['n_starts']:,} starts | {_fmt(r['solves_per_s'])}/s, "
                   f"{r['of_eqscan_found']}/{b['eqscan_unique_equilibria']} of eqscan's equilibria "
                   f"({r['unique_equilibria']} clusters), {_fmt(r['s_per_equilibrium_found'])} s each "
                   f"| (baseline row) | {ratio} |")
    return out


def plot(res: dict, path: str) -> None:
    from eqscan.plot.figure import new_figure
    fig, axes = new_figure(1, 3, figsize=(14, 4.2))
    dev = res["meta"]["device"]["device_kind"]
    if "scan" in res:
        ax, s = axes[0], res["scan"]
        n = [r["n_points"] for r in s["sizes"]]
        ax.loglog(n, [r["per_s_best"] for r in s["sizes"]], "o-", label="eqscan (best)")
        ax.loglog(n, [r["per_s_median"] for r in s["sizes"]], "o:", color="C0", alpha=0.5,
                  label="eqscan (median)")
        ax.loglog([r["n_points"] for r in s["numpy_vectorised"]],
                  [r["per_s_best"] for r in s["numpy_vectorised"]], "s-", label="NumPy vectorised")
        ax.axhline(s["scipy_per_point"]["per_s"], color="C3", ls="--", label="SciPy per point (extrap.)")
        ax.axhline(TARGETS["scan_points_per_s"], color="k", lw=0.8, ls=":", label="target 1e7")
        ax.set(xlabel="grid points", ylabel="grid points / s", title="σ-field scan (both roots)")
        ax.legend(fontsize=7)
    if "multistart" in res:
        ax, m = axes[1], res["multistart"]
        ran = [r for r in m["sizes"] if not r.get("skipped")]
        ax.loglog([r["n_starts"] for r in ran], [r["solves_per_s"] for r in ran], "o-",
                  label="eqscan solve_starts")
        if m.get("default_grid"):
            g = m["default_grid"]
            ax.loglog([g["n_starts"]], [g["solves_per_s"]], "D", color="C0", label="default grid")
        ax.axhline(m["scipy_least_squares"]["solves_per_s"], color="C3", ls="--",
                   label="SciPy least_squares loop (extrap.)")
        ax.set(xlabel="starts", ylabel="starts / s", title="multistart")
        ax.legend(fontsize=7)
    if "continuation" in res:
        ax, c = axes[2], res["continuation"]
        vals = [c["points_per_s"], c["scipy_root"]["points_per_s"]]
        ax.bar(["eqscan", "SciPy root loop"], vals, color=["C0", "C3"])
        for i, v in enumerate(vals):
            ax.text(i, v, f"{v:.3g}/s", ha="center", va="bottom", fontsize=8)
        ax.set(ylabel="branch points / s", ylim=(0, 1.15 * max(vals)),
               title=f"C_W continuation ({c['n_points']} points, {c['min_s']:.3f} s)")
    fig.suptitle(f"eqscan benchmarks on {res['meta']['machine']['cpu_model']} "
                 f"({res['meta']['machine']['cpu_cores']} cores), device {dev}", fontsize=9)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return x


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    res = _jsonable(run(args))
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, allow_nan=True))
    plot_path = args.plot or (None if args.quick else "docs/performance.png")
    plot_path = None if plot_path == "none" else plot_path
    if plot_path:
        plot(res, plot_path)
        res["meta"]["plot"] = plot_path
    print(table(res))
    print()
    for t in res["targets"]:
        verdict = "PASS" if t["pass"] else "FAIL" if t["pass"] is not None else "N/A"
        tag = " (quick mode: sizes too small to judge)" if t["quick_mode"] else ""
        print(f"{verdict}  {t['name']}: {_fmt(t['value'])} {t['unit']} (target {_fmt(t['target'])}){tag}")
    print(f"\nresults: {out}" + (f", plot: {plot_path}" if plot_path else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
