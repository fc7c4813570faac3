"""Several local devices (issue 12): with ``XLA_FLAGS=--xla_force_host_platform_device_count=2``
(set before JAX starts, so in a subprocess) the scan's α-blocks spread over both devices
and each multistart chunk is split into one lane pool per device; every block and every
per-start array is bitwise the one-device result; ``[execution] devices`` picks them."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

SCRIPT = r'''
import tomllib
import jax
from eqscan.cli import enable_compilation_cache
enable_compilation_cache()              # the session's cache ($EQSCAN_JAX_CACHE of conftest)
import numpy as np
from eqscan._devices import local_devices, on_devices
from eqscan.config.loader import build_config
from eqscan.config.schema import StudyConfig
from eqscan.io.executor import LocalExecutor
from eqscan.multistart.run import multistart_job
from eqscan.scan.driver import ScanJob
from eqscan.study import default_execution, load_aero
from eqscan.units import ScanUnits, flatten_block
from _distributed import TINY_STUDY

devices = jax.devices()
assert len(devices) == 2, devices
config = build_config(StudyConfig, tomllib.loads(TINY_STUDY),
                      overrides=["controls.da_deg=[0.0, 2.0]"])
assert len(default_execution(config).executor.devices) == 2           # "auto"
one = build_config(StudyConfig, tomllib.loads(TINY_STUDY), overrides=["execution.devices=1"])
assert len(default_execution(one).executor.devices) == 1
tables, aero = load_aero(config.aero)

job = ScanJob(aero, config.aircraft, config.controls.vectors(), config.scan)
serial = [flatten_block(job.compute_block(i)) for i in range(job.n_blocks)]
used = {}

class Recorded(ScanUnits):
    def __call__(self, i):
        out = super().__call__(i)
        used[i] = next(iter(jax.numpy.zeros(1).devices()))
        return out

units = Recorded(config, tables.directory, tables.sha256, job)
spread = dict(LocalExecutor(devices).map(units, list(range(job.n_blocks))))
assert set(used.values()) == set(devices), used
assert sorted(spread) == list(range(job.n_blocks))
for i, block in enumerate(serial):
    assert block.keys() == spread[i].keys()
    for k in block:
        assert np.array_equal(block[k], spread[i][k], equal_nan=True), (i, k)

assert {next(iter(a.devices())) for a in on_devices(lambda j: jax.numpy.zeros(1), [0, 1],
                                                   devices)} == set(devices)
u = config.controls.vectors()[1]
single = multistart_job(aero, config.aircraft, u, config.multistart)
double = multistart_job(aero, config.aircraft, u, config.multistart, devices=devices)
for i in range(single.n_blocks):
    a, b = single.compute_block(i), double.compute_block(i)
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), (i, k)
    assert (a["status"] == 0).any()          # some starts converged: a real comparison
print("ok", job.n_blocks, "blocks,", single.n_blocks, "chunks")
'''


def test_two_devices_give_the_bits_of_one():
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
           "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests")])}
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.startswith("ok")
