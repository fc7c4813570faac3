"""Measured inputs of the cost model in docs/scaling.md: one stage (the multistart of
6144 starts in 6 chunks of 1024, or the scan in α-blocks) run (1) here on one device, (2) on two local devices (a subprocess with
``XLA_FLAGS=--xla_force_host_platform_device_count=2``, its own one-device baseline
beside it), (3) on a local Ray cluster of 1 and of 2 workers (cold: workers start and
compile; warm: a second run on the same workers), (4) as two ``--shard`` shares and
their merge. Prints one JSON object (seconds; machine load from os.getloadavg).

    PYTHONPATH=. python benchmarks/scaling.py [--stage multistart|scan] [--step-deg 0.25]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")   # Ray on 127.0.0.1 only


MULTISTART = ["multistart.chunk_size=1024", "multistart.solve.pool_size=256",
              "multistart.grid.v_count=4", "multistart.grid.alpha_count=4",
              "multistart.grid.beta_count=4", "multistart.grid.omega_count=2",
              "multistart.grid.theta_count=4", "multistart.grid.phi_count=8"]


def _config(args, devices="auto"):
    from eqscan.config.loader import build_config
    from eqscan.config.schema import StudyConfig
    stage = MULTISTART if args.stage == "multistart" else [
        f"scan.grid.step_deg={args.step_deg}", f"scan.grid.chunk_rows={args.chunk_rows}"]
    return build_config(StudyConfig, {"stages": [args.stage]}, overrides=[
        *stage, "execution.devices='auto'" if devices == "auto" else f"execution.devices={devices}"])


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _run(config, out: Path, execution=None) -> float:
    from eqscan.study import run_study
    return _timed(lambda: run_study(config, out, quiet=True, overwrite=True, execution=execution))


def unit_costs(config, d: Path, stage: str) -> dict:
    """Per unit: compute time (warm), bytes, save time (checksum + HDF5)."""
    from eqscan.io.checkpoint import ChunkStore
    from eqscan.multistart.run import multistart_job
    from eqscan.scan.driver import ScanJob
    from eqscan.study import load_aero
    from eqscan.units import flatten_block
    aero = load_aero(config.aero)[1]
    if stage == "scan":
        job = ScanJob(aero, config.aircraft, config.controls.vectors(), config.scan)
        compute = lambda i: flatten_block(job.compute_block(i))    # noqa: E731
    else:
        job = multistart_job(aero, config.aircraft, config.controls.vectors()[0],
                             config.multistart)
        compute = job.compute_block
    compute(0)
    t0 = time.perf_counter()
    blocks = [compute(i) for i in range(job.n_blocks)]
    t_unit = (time.perf_counter() - t0) / job.n_blocks
    store = ChunkStore(d / "costs.partial", "x")
    store.begin("s", job.n_blocks, resume=False)
    t_save = _timed(lambda: [store.save("s", i, b) for i, b in enumerate(blocks)]) / job.n_blocks
    nbytes = sum(v.nbytes for b in blocks for v in b.values()) / job.n_blocks
    store.remove()
    return {"units": job.n_blocks, "unit_s": t_unit, "save_s": t_save, "unit_bytes": nbytes}


def devices_child(args) -> None:
    """In the two-device subprocess: one-device and two-device runs, warm."""
    d = Path(tempfile.mkdtemp())
    one, two = _config(args, 1), _config(args)
    _run(one, d / "warm1.h5")
    _run(two, d / "warm2.h5")
    print(json.dumps({"devices_1_s": _run(one, d / "a.h5"), "devices_2_s": _run(two, d / "b.h5")}))


def ray_runs(config, d: Path, workers: int) -> dict:
    import ray
    from eqscan.io.executor import Execution, RayExecutor
    t0 = time.perf_counter()
    ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    start = time.perf_counter() - t0
    try:
        cold = _run(config, d / f"ray{workers}.h5", Execution(RayExecutor()))
        warm = _run(config, d / f"ray{workers}.h5", Execution(RayExecutor()))
    finally:
        ray.shutdown()
    return {f"ray_{workers}_start_s": start, f"ray_{workers}_cold_s": cold,
            f"ray_{workers}_warm_s": warm}


def shard_runs(config, d: Path) -> dict:
    from eqscan.io.executor import Share
    from eqscan.shards import merge_shares, run_share
    shares = [_timed(lambda i=i: run_share(config, d / "sh.h5", Share(i, 2), quiet=True))
              for i in range(2)]
    paths = [d / f"sh.h5.shard-{i}-of-2" for i in range(2)]
    return {"share_s": shares, "merge_s": _timed(lambda: merge_shares(paths, d / "sh.h5",
                                                                       quiet=True))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stage", choices=("multistart", "scan"), default="multistart")
    p.add_argument("--step-deg", type=float, default=0.25)
    p.add_argument("--chunk-rows", type=int, default=16)
    p.add_argument("--devices-child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    import eqscan  # noqa: F401  (float64)
    if args.devices_child:
        return devices_child(args)
    d = Path(tempfile.mkdtemp())
    config = _config(args, 1)
    out = {"stage": args.stage, "load_before": os.getloadavg(), "cpus": os.cpu_count()}
    out["one_device_cold_s"] = _run(config, d / "one.h5")
    out["one_device_s"] = _run(config, d / "one.h5")
    out.update(unit_costs(config, d, args.stage))
    child = subprocess.run([sys.executable, __file__, "--devices-child", "--stage", args.stage,
                            "--step-deg", str(args.step_deg), "--chunk-rows",
                            str(args.chunk_rows)],
                           env={**os.environ,
                                "XLA_FLAGS": "--xla_force_host_platform_device_count=2"},
                           capture_output=True, text=True, check=True)
    out.update(json.loads(child.stdout.strip().splitlines()[-1]))
    out.update(shard_runs(config, d))
    for workers in (1, 2):
        out.update(ray_runs(config, d, workers))
    out["load_after"] = os.getloadavg()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
