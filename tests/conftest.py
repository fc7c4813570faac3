"""Shared fixtures: the TP-1538 tables (read from ../shared or $EQSCAN_AERODATA) and fits."""

import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import eqscan  # noqa: F401  (enables float64)
from eqscan.model.aero import build_aero
from eqscan.model.aircraft import Aircraft
from eqscan.model.tables import load_tables
from eqscan.solve.batched import THREADS_ENV


#: Test files that trace the same F-16 kernels or share a session fixture: one pytest-xdist
#: worker runs them both, so the second reuses what the first traced or ran in that
#: process (each other file is a group of its own: ``--dist loadgroup`` then distributes
#: whole files, as ``--dist loadfile``).
SAME_WORKER = {"test_continuation_parameters": "test_continuation_equilibrium",
               "test_background": "test_shards"}        # the tiny study (a session fixture)


def _share_the_cores_between_workers() -> None:
    """Under pytest-xdist each worker's lane pools get its share of the cores
    ($EQSCAN_SOLVE_THREADS, inherited by CLI subprocesses): two workers each running one
    pool per core would run twice as many busy threads as there are cores."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    if workers > 1:
        share = max(1, len(os.sched_getaffinity(0)) // workers)
        os.environ.setdefault(THREADS_ENV, str(share))


_share_the_cores_between_workers()


def pytest_collection_modifyitems(config, items):
    for item in items:
        stem = item.path.stem
        item.add_marker(pytest.mark.xdist_group(SAME_WORKER.get(stem, stem)))


@pytest.fixture(scope="session", autouse=True)
def _compilation_cache(tmp_path_factory):
    """Identical computations compiled by different tests share one XLA compilation; under
    pytest-xdist the workers share one cache, so a kernel compiled by one worker is loaded
    by the other (an entry read while the other worker is still writing it fails JAX's
    check and is compiled again, with a warning)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):     # basetemp/popen-gwN: share the parent
        path = tmp_path_factory.getbasetemp().parent / "jax_cache"
        path.mkdir(exist_ok=True)
    else:
        path = tmp_path_factory.mktemp("jax_cache")
    os.environ["EQSCAN_JAX_CACHE"] = str(path)
    os.environ["EQSCAN_JAX_CACHE_MIN_COMPILE_S"] = "0"     # CLI subprocesses inherit both
    from eqscan.cli import enable_compilation_cache
    enable_compilation_cache()


@pytest.fixture(scope="session")
def tables():
    return load_tables()


@pytest.fixture(scope="session")
def aero(tables):
    """The default fit, shared with eqscan.study so that compiled functions are reused."""
    from eqscan.config.schema import AeroSettings
    from eqscan.study import load_aero
    return load_aero(AeroSettings())[1]


@pytest.fixture(scope="session")
def aero_linear(tables):
    return build_aero(tables, "linear")


@pytest.fixture(scope="session")
def aircraft():
    return Aircraft()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def tiny_study(tmp_path_factory):
    """(config, file) of the tiny scan + multistart study of tests/_distributed.py, run once
    in this process: the single-process reference of the executor and share tests."""
    import tomllib

    from eqscan.config.loader import build_config
    from eqscan.config.schema import StudyConfig
    from eqscan.study import run_study
    from _distributed import TINY_STUDY
    config = build_config(StudyConfig, tomllib.loads(TINY_STUDY))
    return config, run_study(config, tmp_path_factory.mktemp("tiny_study") / "one.h5", quiet=True)


@pytest.fixture
def tmpfs():
    """``mount(path, size)``: a tmpfs of ``size`` at ``path``, unmounted after the test;
    the test is skipped, with the reason, where mounting is not permitted."""
    mounted = []

    def mount(path: Path, size: str) -> Path:
        path.mkdir()
        proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here ({proc.stderr.strip()})")
        mounted.append(path)
        return path
    yield mount
    for path in mounted:                        # fails (busy) if a file there is still open
        subprocess.run(["umount", str(path)], check=True)
