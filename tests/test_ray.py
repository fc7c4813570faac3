"""The Ray executor (issue 12) on a real local cluster (2 CPUs, every server on 127.0.0.1):
the file is the single-process file dataset by dataset; a worker killed mid-run has its
task retried and the file is still the same; a driver killed with SIGKILL resumes
(``--resume``) to the same file. Skipped without Ray (``pip install "eqscan[ray]"``)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

# read when Ray is imported: every Ray server then binds 127.0.0.1 only (docs/scaling.md)
LOOPBACK = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}
os.environ.update(LOOPBACK)
ray = pytest.importorskip("ray", reason="Ray is not installed (pip install \"eqscan[ray]\")")

from eqscan.io.checkpoint import CheckpointError
from eqscan.io.executor import Execution, RayExecutor
from eqscan.study import run_study
from _distributed import TINY_STUDY, assert_same_file

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    """One local cluster for the module, on loopback, stopped at the end."""
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        address = ray.get_runtime_context().gcs_address
        assert address.startswith("127.0.0.1:"), address
        yield address
    finally:
        ray.shutdown()


@pytest.fixture(scope="module")
def single(tmp_path_factory, tiny_study):
    return (*tiny_study, tmp_path_factory.mktemp("ray"))


class KillOnce:
    """A unit that SIGKILLs its own worker the first time it computes unit ``i``
    (recording the worker's pid in ``marker``), then computes normally."""

    def __init__(self, compute, i, marker):
        self.compute, self.i, self.marker = compute, i, str(marker)

    def __call__(self, i):
        if i == self.i and not os.path.exists(self.marker):
            Path(self.marker).write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return self.compute(i)


class KillingExecutor(RayExecutor):
    """Ray executor whose scan's unit 2 kills its worker on the first attempt."""

    def __init__(self, marker, max_retries=2):
        super().__init__(max_retries=max_retries)
        self.marker = marker

    def map(self, compute, todo, stage="", fingerprint=""):
        if stage == "scan0000":
            compute = KillOnce(compute, 2, self.marker)
        return super().map(compute, todo, stage, fingerprint)


def test_ray_run_is_the_single_process_file(cluster, single):
    config, one, d = single
    out = run_study(config, d / "ray.h5", quiet=True, execution=Execution(RayExecutor()))
    assert_same_file(one, out)


def test_a_killed_worker_is_retried_and_the_file_is_the_same(cluster, single):
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    config, one, d = single
    marker = d / "killed.pid"
    out = run_study(config, d / "killed.h5", quiet=True,
                    execution=Execution(KillingExecutor(marker)))
    with pytest.raises(ProcessLookupError):          # that worker really died
        os.kill(int(marker.read_text()), 0)
    assert_same_file(one, out)


def test_a_worker_lost_beyond_max_retries_is_one_error(cluster, single):
    config, _, d = single
    with pytest.raises(CheckpointError, match=r"stage 'scan0000' unit 2: \w+Error \(tried 1 "
                                              r"times\); the finished units are kept"):
        run_study(config, d / "lost.h5", quiet=True,
                  execution=Execution(KillingExecutor(d / "lost.pid", max_retries=0)))
    assert (d / "lost.h5.partial" / "scan0000").is_dir() and not (d / "lost.h5").exists()


def test_a_killed_driver_resumes_to_the_same_file(cluster, single, tmp_path):
    config, one, d = single
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY_STUDY)
    out = tmp_path / "resumed.h5"
    env = {**os.environ, **LOOPBACK, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "eqscan.cli", "run", str(cfg), "-o", str(out), "--no-figures",
           "-q", "--executor", "ray", "--address", cluster]
    proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    chunks = out.with_name(out.name + ".partial")
    deadline = time.monotonic() + 600
    while not list(chunks.glob("*/chunk_*.h5")) and proc.poll() is None:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    saved = len(list(chunks.glob("*/chunk_*.h5")))
    assert proc.returncode == -signal.SIGKILL and 1 <= saved < 7, (saved, proc.stderr.read())
    done = subprocess.run(cmd + ["--resume"], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert_same_file(one, out)


TINY_ATLAS = """stages = ["multistart"]
[multistart]
chunk_size = 128
[multistart.grid]
kind = "sobol"
n_sobol = 192
[multistart.solve]
pool_size = 64                 # the tracking pool's size: one compiled pool for both
[atlas]
multistart_stride = 2          # cases 0 and 2 multistarted, case 1 by tracking
track_group = 1                # one target case per tracking unit
[[atlas.dimensions]]
key = "controls.dr_deg"
values = [-1.0, 0.0, 1.0]
"""


def test_ray_atlas_is_the_single_process_file(cluster, tmp_path):
    """eqscan atlas with every chunk a Ray task (the multistart pool's chunks and each
    tracking round's target cases, rebuilt on the workers from the configuration): the
    file is the single-process file dataset by dataset."""
    import tomllib

    from eqscan.atlas_study import run_atlas
    from eqscan.config.loader import build_config
    from eqscan.config.schema import StudyConfig
    tree = tomllib.loads(TINY_ATLAS)
    config = build_config(StudyConfig, tree, origin="tiny_atlas.toml")
    one = run_atlas(config, tmp_path / "one.h5", base_tree=tree, origin="tiny_atlas.toml",
                    quiet=True)
    out = run_atlas(config, tmp_path / "ray.h5", base_tree=tree, origin="tiny_atlas.toml",
                    quiet=True, executor=RayExecutor(max_in_flight=1))   # one worker compiles
    assert_same_file(one, out, min_datasets=30)
    import h5py
    with h5py.File(out) as f:          # the tracking ran: case 1 holds equilibria
        assert f["atlas/multistarted"][()].tolist() == [1, 0, 1]
        assert f["atlas/n_equilibria"][1] > 0 and f["atlas/tracks/outcome"].shape[0] > 0
