"""One against two local devices, unit by unit, in one process: a multistart chunk (two
lane pools in one shard_map call against one pool) and the scan's α-blocks (two blocks per
call against one), warm, the device counts interleaved over ``--repeats`` rounds (the
machine's load drifts; the minimum of each is reported). Re-runs itself with
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` unless two devices are there.
Prints one JSON object (seconds per unit; load from os.getloadavg).

    PYTHONPATH=. python benchmarks/devices.py [--chunks 2] [--repeats 3] [--chunk-rows 16]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time


def _jobs(args, devices):
    from eqscan.config.loader import build_config
    from eqscan.config.schema import StudyConfig
    from eqscan.multistart.run import multistart_job
    from eqscan.scan.driver import ScanJob
    from eqscan.study import load_aero
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from scaling import MULTISTART
    config = build_config(StudyConfig, {}, overrides=[
        *MULTISTART, f"scan.grid.step_deg={args.step_deg}",
        f"scan.grid.chunk_rows={args.chunk_rows}"])
    aero = load_aero(config.aero)[1]
    ms = multistart_job(aero, config.aircraft, config.controls.vectors()[0], config.multistart,
                        devices=devices)
    scan = ScanJob(aero, config.aircraft, config.controls.vectors(), config.scan, devices)
    chunks = range(min(args.chunks, ms.n_blocks))
    groups = [range(g, min(g + scan.width, scan.n_blocks))
              for g in range(0, scan.n_blocks, scan.width)]
    return {"multistart_chunk": (lambda: [ms.compute_block(i) for i in chunks], len(chunks)),
            "scan_block": (lambda: [scan.compute_blocks(g) for g in groups], scan.n_blocks)}


def measure(args) -> dict:
    import jax
    devices = jax.devices()[:2]
    jobs = {n: _jobs(args, devices[:n]) for n in (1, 2)}
    for n in (1, 2):                       # compile and warm every program
        for run, _ in jobs[n].values():
            run()
    best: dict = {}
    for _ in range(args.repeats):
        for n in (1, 2):
            for unit, (run, count) in jobs[n].items():
                t0 = time.perf_counter()
                run()
                key = f"{unit}_{n}dev_s"
                best[key] = min(best.get(key, float("inf")), (time.perf_counter() - t0) / count)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--chunks", type=int, default=2, help="multistart chunks of 1024 timed")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--step-deg", type=float, default=0.25)
    p.add_argument("--chunk-rows", type=int, default=16)
    args = p.parse_args()
    if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
        env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
        sys.exit(subprocess.run([sys.executable, *sys.argv], env=env).returncode)
    import eqscan  # noqa: F401  (float64)
    from eqscan.cli import enable_compilation_cache
    enable_compilation_cache()
    out = {"load_before": os.getloadavg(), "cpus": os.cpu_count(), **vars(args)}
    out.update(measure(args))
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
