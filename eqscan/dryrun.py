"""What a run would do, without doing it (``eqscan run ... --dry-run``).

Counts the cases (sweep points × control vectors), the scan's α-blocks and grid points,
the continuation's branches and the multistart's starts, and estimates the run time from
measured rates: those of ``benchmarks/results.json`` when the source checkout has one, else
the constants below, measured with ``python -m benchmarks`` (JAX 0.10.2 CPU, float64,
2 cores, 2026-12-12; results.json of that run). Compilation is counted once per stage.
"""

from __future__ import annotations

import json
from pathlib import Path

from eqscan.config.loader import config_to_toml
from eqscan.config.schema import StudyConfig
from eqscan.scan.grid import block_rows, iter_blocks

#: Rates measured by ``python -m benchmarks`` (benchmarks/results.json, 2 cores, loaded
#: machine): scan grid points/s (10⁷-point grid, median), multistart starts/s (default
#: 6.3·10⁴-point grid), continuation points/s of one C_W branch, compile times in s.
MEASURED = {"scan_points_per_s": 2.36e7, "scan_compile_s": 1.6,
            "multistart_starts_per_s": 998.0, "multistart_compile_s": 5.8,
            "continuation_points_per_s": 478.0, "continuation_compile_s": 7.8,
            "source": "constants of eqscan.dryrun (benchmarks of 2026-12-12, 2 cores)"}
#: Zero-gravity equilibria assumed per case before the scan has found them (the paper's
#: case has four) and points per branch (the benchmark's branch has 39).
EQUILIBRIA_PER_CASE = 4
POINTS_PER_BRANCH = 39
_RESULTS = Path(__file__).resolve().parents[1] / "benchmarks" / "results.json"


def measured_rates(path: Path = _RESULTS) -> dict:
    """Rates from a benchmark results file (module docstring), else :data:`MEASURED`."""
    try:
        d = json.loads(path.read_text())
        return {"scan_points_per_s": d["scan"]["sizes"][-1]["per_s_median"],
                "scan_compile_s": d["scan"]["sizes"][-1]["compile_s"],
                "multistart_starts_per_s": d["multistart"]["default_grid"]["solves_per_s"],
                "multistart_compile_s": d["multistart"]["compile_s"],
                "continuation_points_per_s": d["continuation"]["points_per_s"],
                "continuation_compile_s": d["continuation"]["compile_s"],
                "source": f"{path} ({d['meta']['timestamp']})"}
    except (OSError, KeyError, IndexError, TypeError, ValueError):
        return dict(MEASURED)


def plan(configs: list[StudyConfig], stages: tuple[str, ...]) -> dict:
    """Counts and time estimate (s) of running ``stages`` for every sweep point's config."""
    rates = measured_rates()
    cases = sum(len(c.controls.vectors()) for c in configs)
    out = {"stages": list(stages), "sweep_points": len(configs), "cases": cases,
           "rates": rates, "estimate_s": {}}
    if "scan" in stages:
        g = configs[0].scan.grid
        a, b = g.axes_deg()
        rows = block_rows(a.size, b.size, g.chunk_rows)
        out["scan_blocks"] = len(configs) * len(list(iter_blocks(a.size, rows)))
        out["scan_points"] = cases * a.size * b.size
        out["estimate_s"]["scan"] = (rates["scan_compile_s"]
                                     + out["scan_points"] / rates["scan_points_per_s"])
    if "continuation" in stages:
        out["branches_expected"] = 2 * EQUILIBRIA_PER_CASE * cases
        out["estimate_s"]["continuation"] = (
            rates["continuation_compile_s"]
            + out["branches_expected"] * POINTS_PER_BRANCH / rates["continuation_points_per_s"])
    if "multistart" in stages:
        out["multistart_starts"] = cases * configs[0].multistart.n_starts
        out["multistart_chunks"] = cases * -(-configs[0].multistart.n_starts
                                             // configs[0].multistart.chunk_size)
        out["estimate_s"]["multistart"] = (
            rates["multistart_compile_s"]
            + out["multistart_starts"] / rates["multistart_starts_per_s"])
    out["estimate_total_s"] = sum(out["estimate_s"].values())
    return out


def describe(config: StudyConfig, p: dict) -> str:
    """The resolved configuration (TOML) and the plan as text."""
    from eqscan.progress import format_duration
    lines = ["# resolved configuration", config_to_toml(config).rstrip(), "", "# plan",
             f"stages: {', '.join(p['stages'])}",
             f"cases: {p['cases']} ({p['sweep_points']} sweep point(s) x control vectors)"]
    if "scan_blocks" in p:
        lines.append(f"scan: {p['scan_blocks']} blocks, {p['scan_points']:,} alpha-beta points "
                     f"(x 2 roots)")
    if "branches_expected" in p:
        lines.append(f"continuation: about {p['branches_expected']} branches "
                     f"(2 per zero-gravity equilibrium, {EQUILIBRIA_PER_CASE} assumed per case)")
    if "multistart_starts" in p:
        lines.append(f"multistart: {p['multistart_starts']:,} starts in "
                     f"{p['multistart_chunks']} chunks")
    for stage, t in p["estimate_s"].items():
        lines.append(f"estimate {stage}: {format_duration(t)}")
    lines.append(f"estimate total: {format_duration(p['estimate_total_s'])} "
                 f"(rates: {p['rates']['source']})")
    return "\n".join(lines)
