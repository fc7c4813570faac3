"""The benchmark harness runs end to end in --quick mode and writes a complete, sane JSON
(and a plot): keys present, throughputs and times positive and finite, baselines agree.
Nothing here is timing-based: the targets are reported by the harness, never asserted."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from eqscan.bench.__main__ import main   # installed with the package: no sys.path edits

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("module", ["benchmarks", "eqscan.bench"])
def test_harness_runs_as_a_module(module):
    """``python -m benchmarks`` (checkout) and ``python -m eqscan.bench`` reach the harness."""
    out = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                         text=True, cwd=ROOT, env={"PATH": "", "PYTHONPATH": str(ROOT)})
    assert out.returncode == 0 and "--quick" in out.stdout


@pytest.fixture(scope="module")
def quick_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    path, png = out / "results.json", out / "perf.png"
    assert main(["--quick", "-o", str(path), "--plot", str(png)]) == 0
    assert png.stat().st_size > 0
    return json.loads(path.read_text())


def _positive(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_metadata_names_machine_versions_and_device(quick_results):
    meta = quick_results["meta"]
    assert meta["quick"] is True
    assert meta["machine"]["cpu_cores"] >= 1 and meta["machine"]["cpu_model"]
    for k in ("jax", "jaxlib", "numpy", "scipy", "eqscan", "python"):
        assert meta["versions"][k]
    assert meta["device"]["devices"] and meta["device"]["x64"] is True
    for k in ("matmul_f64_flops", "triad_bytes_per_s", "elementwise_fma_flops", "divide_per_s",
              "sqrt_per_s", "triad_cache_bytes_per_s"):
        assert _positive(meta["calibration"][k]), k
    mem = quick_results["memory"]
    assert mem["device_kind"] == meta["device"]["device_kind"]
    assert _positive(mem["device_peak_bytes"])
    assert mem["device_memory_source"] in ("memory_stats", "process_max_rss")


def test_scan_section_has_rates_repeats_compile_and_cost(quick_results):
    scan = quick_results["scan"]
    assert len(scan["sizes"]) >= 2
    for row in scan["sizes"]:
        for k in ("per_s_best", "per_s_median", "min_s", "median_s", "first_call_s"):
            assert _positive(row[k]), k
        assert row["min_s"] <= row["median_s"] and row["repeats"] >= 1
        assert row["compile_s"] >= 0
        assert _positive(row["speedup_vs_numpy"]) and _positive(row["speedup_vs_scipy_per_point"])
    assert all(_positive(r["per_s_best"]) for r in scan["numpy_vectorised"])
    assert scan["scipy_per_point"]["extrapolated"] is True
    assert _positive(scan["scipy_per_point"]["per_point_s"])
    total = scan["cost_analysis"]["total"]
    assert _positive(total["flops_per_point"]) and _positive(total["bytes_per_point"])


def test_numpy_port_reproduces_eqscan_fields(quick_results):
    agree = quick_results["scan"]["numpy_agreement"]
    assert agree["max_rel_diff"] < 1e-10
    assert agree["flags_equal"] and agree["cells_equal"]


def test_float32_run_is_float32_and_close(quick_results):
    f = quick_results["scan"]["float32_vs_float64"]
    assert f["float32"]["dtype"] == "float32" and f["float64"]["dtype"] == "float64"
    assert f["accuracy"]["sigma_q"]["median_rel_err"] < 1e-3
    assert _positive(f["speedup_float32"])


def test_solve_sections_and_targets(quick_results):
    ms = quick_results["multistart"]
    ran = [r for r in ms["sizes"] if not r.get("skipped")]
    assert ran and all(_positive(r["solves_per_s"]) for r in ran)
    assert all(0.0 <= r["converged_fraction"] <= 1.0 for r in ran)
    assert _positive(ms["compile_s"]) and _positive(ms["scipy_least_squares"]["per_start_s"])
    assert _positive(ms["speedup_per_start_vs_scipy"])
    h = ms["host_threads"]            # the largest size again, one pool from one thread
    assert h["n_starts"] == ran[-1]["n_starts"] and h["threads"] >= 1
    assert h["unique_equilibria"] == 4 and h["same_equilibria"] and h["same_per_start"]
    assert _positive(h["one_thread_solves_per_s"]) and _positive(h["speedup"])
    cont = quick_results["continuation"]
    assert cont["n_points"] > 2 and _positive(cont["points_per_s"])
    assert _positive(cont["scipy_root"]["per_point_s"])
    mem = quick_results["memory"]
    assert _positive(mem["max_rss_mb"])
    names = [t["name"] for t in quick_results["targets"]]
    assert len(names) == 9 and all(t["quick_mode"] for t in quick_results["targets"])
    lim = quick_results["limits"]
    assert _positive(lim["roofline_points_per_s"])
    assert lim["binding_term"] in lim["elementwise_roofline_s_per_point"]


def test_scan_op_counts_see_the_divisions_and_the_square_root(quick_results):
    """Eqs. (13)-(17) divide by D and E and the roots by L1 and q (4 per point), Δ has
    one square root: the compiled grid stage does at least that many, on every point."""
    ops = quick_results["scan"]["cost_analysis"]["raw"]["ops_per_point"]
    assert ops["divide"] >= 4 and ops["sqrt"] >= 1 and ops["multiply"] > ops["divide"]


def test_baselines_find_the_manufactured_roots_from_the_same_starts(quick_results):
    """Every method solves the same starts of the four-root manufactured problem: all
    find the four roots eqscan finds, and their rates and eqscan's ratios are reported."""
    b = quick_results["baselines"]
    assert b["eqscan_unique_equilibria"] == 4
    assert set(b["methods"]) == {"eqscan", "eqscan_sample", "scipy_fd", "scipy_jac",
                                 "optimistix_lm", "optimistix_newton"}
    for name, r in b["methods"].items():
        assert r["of_eqscan_found"] == 4 and r["unique_equilibria"] == 4, name
        assert _positive(r["solves_per_s"]) and _positive(r["s_per_equilibrium_found"]), name
    assert b["methods"]["scipy_fd"]["n_starts"] == b["n_scipy"] >= 20
    for name, sp in b["speedups"].items():
        assert _positive(sp["per_start"]) and _positive(sp["per_equilibrium_found"]), name


def test_lane_occupancy_follows_the_pools_refill_rule():
    """Busy lane slots over all slots, worked out by hand for equal starts: a pool of 64
    lanes runs 128 starts of b iterations (+1 first evaluation) in two waves (no idle
    lane); 65 starts still take two waves (65 of 128 slots busy); chunks of 96 end one
    after the other (waves of 64 + 32, then 32: 128 of 3 · 64 slots busy). One start that
    holds its lane 4× as long as the 63 others keeps their lanes idle for 3 of its 4
    waves."""
    import numpy as np

    from eqscan.bench.solve_bench import lane_occupancy
    from eqscan.multistart.run import MultistartSettings
    from eqscan.solve.batched import BatchSettings

    one = lambda chunk: MultistartSettings(solve=BatchSettings(pool_size=64, threads=1),
                                           chunk_size=chunk)
    b = 9
    assert lane_occupancy(np.full(128, b), one(1024)) == 1.0
    assert lane_occupancy(np.full(65, b), one(1024)) == 65 / 128
    assert lane_occupancy(np.full(128, b), one(96)) == 128 / (3 * 64)
    long = np.full(64, b)
    long[0] = 4 * b + 3           # holds its lane for 4 (b + 1) slots
    assert lane_occupancy(long, one(1024)) == (63 * (b + 1) + 4 * (b + 1)) / (64 * 4 * (b + 1))


@pytest.mark.slow
def test_refine_section_compares_the_same_candidates_and_equilibria(aero, aircraft):
    """The opt-in refinement section (quick: the paper's 0.5° candidates): the lane-pool
    refinement and the vmapped-Newton baseline verify the same equilibria (the four of
    the paper's case), with positive rates and the speed-up their ratio."""
    from eqscan.bench import refine_bench
    from eqscan.bench.__main__ import table
    out = refine_bench.run(aero, aircraft, quick=True, repeats=1)
    (row,) = out["cases"].values()
    assert row["same_equilibria"] and row["n_eqscan"] == row["n_baseline"] == 4
    assert row["max_dy"] <= 1e-9 and row["candidates"] > 100
    for k in ("candidates_per_s", "baseline_candidates_per_s", "speedup"):
        assert _positive(row[k]), k
    assert math.isclose(row["speedup"], row["candidates_per_s"] / row["baseline_candidates_per_s"])
    assert "scan refinement, paper" in table({"refine": out})
