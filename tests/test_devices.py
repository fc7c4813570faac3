"""Several local devices (issue 12): with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``
(set before JAX starts, so in a subprocess) the scan computes two α-blocks per call and each
multistart chunk runs as two lane pools in one call, each a ``jax.shard_map`` over a mesh of
both devices (checked in the lowered program); every block, every per-start array and the
whole study file are bitwise the one-device results; ``[execution] devices`` picks them."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from _distributed import assert_same_file

ROOT = Path(__file__).resolve().parents[1]

PRELUDE = r'''
import tomllib
import jax
import jax.numpy as jnp
import numpy as np
from eqscan.cli import enable_compilation_cache
enable_compilation_cache()              # the session's cache ($EQSCAN_JAX_CACHE of conftest)
from eqscan.config.loader import build_config
from eqscan.config.schema import StudyConfig
from _distributed import TINY_STUDY

devices = jax.devices()
assert len(devices) == 2, devices
'''

QUICK = PRELUDE + r'''
import eqscan.solve.sharded as sharded
from eqscan._devices import assemble
from eqscan._settings import ConfigError
from eqscan.io.executor import LocalExecutor
from eqscan.scan.driver import ScanJob
from eqscan.solve.batched import BatchSettings, solve_batch
from eqscan.study import default_execution, load_aero, local_devices
from eqscan.units import ScanUnits, flatten_block
from test_solve import MIX, separable


def one_shard_map(lowered) -> bool:
    """The lowered program is partitioned over both devices by one manual computation."""
    text = lowered.as_text()
    return "mhlo.num_partitions = 2" in text and text.count("sdy.manual_computation(") == 1


# [execution] devices: "auto" = both, 1 = one, 3 = an error naming the key
config = build_config(StudyConfig, tomllib.loads(TINY_STUDY),
                      overrides=["controls.da_deg=[0.0, 2.0]"])
assert len(local_devices(config.execution.devices)) == 2
try:
    default_execution(build_config(StudyConfig, tomllib.loads(TINY_STUDY),
                                   overrides=["execution.devices=3"]))
    raise AssertionError("3 devices accepted")
except ConfigError as e:
    assert "execution.devices = 3" in str(e), e

# lane pools on a manufactured problem (roots {-1, 0.5, 1}^2): share 0 starts near roots
# (done in a few rounds), share 1 far away (many rounds), so pool 0 idles while pool 1 runs
rng = np.random.default_rng(5)
near = rng.choice([-1.0, 0.5, 1.0], (150, 2)) + rng.uniform(-0.05, 0.05, (150, 2))
starts = np.concatenate([near, rng.uniform(-3.0, 3.0, (150, 2))])
settings = BatchSettings(tol=1e-12, pool_size=64, iters_per_call=2)
args = (jnp.asarray(MIX[:2, :2]),)
step, lowered, idle = sharded._advance_on, [], []

def spy(*a, **k):
    if not lowered:
        lowered.append(one_shard_map(step.lower(*a, **k)))
    idle.append(tuple((np.asarray(a[1]).reshape(2, -1) < 0).all(axis=1)))   # owners
    return step(*a, **k)

sharded._advance_on = spy
one = solve_batch(separable, starts, args, settings=settings)
two = sharded.solve_batch_on_devices(separable, starts, args, devices=devices,
                                     settings=settings)
for name in ("x", "status", "iterations", "residual_norm"):
    assert np.array_equal(getattr(one, name), getattr(two, name)), name
assert (one.status == 0).mean() > 0.5 and lowered == [True]
assert (True, False) in idle[1:] and len(idle) > 4, idle

# scan: 5 α-blocks of 2 control vectors, two per call (the last call padded)
tables, aero = load_aero(config.aero)
job = lambda devs: ScanJob(aero, config.aircraft, config.controls.vectors(), config.scan, devs)
single, double = job(devices[:1]), job(devices)
assert single.width == 1 and double.width == 2 and double.n_blocks == 5
serial = [flatten_block(single.compute_block(i)) for i in range(single.n_blocks)]
units = ScanUnits(config, tables.directory, tables.sha256, double)
spread = dict(LocalExecutor().map(units, list(range(double.n_blocks))))
assert sorted(spread) == list(range(double.n_blocks))
for i, block in enumerate(serial):
    assert block.keys() == spread[i].keys()
    for k in block:
        assert np.array_equal(block[k], spread[i][k], equal_nan=True), (i, k)
assert sum(b["cand_ab0"].shape[0] for b in serial) > 0     # crossing cells: a real comparison
axes_fn, raw_fn, masked_fn = double._block_fn.stages
alpha = assemble(double.mesh, [jnp.deg2rad(jnp.asarray(double.alpha_deg[:9]))] * 2)
scan_args = (alpha, jnp.deg2rad(double.beta_deg), jnp.asarray(double.controls), double._P0)
axes = axes_fn(*scan_args)
raw = raw_fn(double._P0, axes)
assert one_shard_map(axes_fn.lower(*scan_args)) and one_shard_map(raw_fn.lower(double._P0, axes))
assert one_shard_map(masked_fn.lower(raw))
print("ok", len(idle), "pool calls,", double.n_blocks, "blocks")
'''

STUDY = PRELUDE + r'''
import sys
from eqscan.study import run_study
config = build_config(StudyConfig, tomllib.loads(TINY_STUDY))     # devices = "auto": both
run_study(config, sys.argv[1], quiet=True)
print("ok")
'''


def run_two_devices(script: str, *args: str) -> str:
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    proc = subprocess.run([sys.executable, "-c", script, *args], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("ok"), proc.stdout
    return proc.stdout


def test_shard_map_gives_the_bits_of_one_device():
    """Scan blocks (through the local executor) and lane pools (one finishing early) on two
    devices, each program one shard_map: bitwise the one-device results."""
    run_two_devices(QUICK)


@pytest.mark.slow
def test_two_device_study_is_the_one_device_file(tiny_study, tmp_path):
    """The tiny study (scan + multistart, every per-start array) run on two devices gives
    the file of the one-device process, dataset by dataset."""
    config, one = tiny_study
    run_two_devices(STUDY, str(tmp_path / "two.h5"))
    assert_same_file(one, tmp_path / "two.h5")
