"""Fault injection (issue 16), the slow part: real processes killed with SIGKILL and
SIGTERM at random moments of the scan, continuation and multistart stages, then resumed, give the same
file as an uninterrupted run; a second writer is refused while the first runs; signals
and a full disk during the final write; a property-based fuzz of configurations and
``--set`` values never ends in a traceback."""

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import pytest

from eqscan import cli
from _distributed import TINY_STUDY, assert_same_file
from _small import small_sets

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

TINY = TINY_STUDY.replace('stages = ["scan", "multistart"]',
                        'stages = ["scan", "continuation", "multistart"]', 1)
VARYING_ROOT_ATTRS = {"created_utc", "command_line"}


def _assert_same_file(a: Path, b: Path) -> None:
    """Same datasets and attributes, apart from those that time the run or name it."""
    assert_same_file(a, b, VARYING_ROOT_ATTRS, min_datasets=0)


STAGES = ("scan", "continuation", "multistart")


def _env(tmp_path):
    return {**os.environ, "PYTHONPATH": str(ROOT),
            "EQSCAN_JAX_CACHE": os.environ.get("EQSCAN_JAX_CACHE", str(tmp_path / "jax"))}


def _start(tmp_path, cfg, out, *extra):
    return subprocess.Popen([sys.executable, "-m", "eqscan.cli", "run", str(cfg), "-o", str(out),
                             "--no-figures", *extra], stderr=subprocess.PIPE, text=True,
                            stdout=subprocess.DEVNULL, env=_env(tmp_path), cwd=ROOT)


def _kill_during(proc, stage: str, sig: int, rng: random.Random, max_delay_s: float) -> list:
    """Send ``sig`` a random time after ``proc`` reports progress of ``stage`` (or of a later
    stage, should that one finish between two progress lines); return its stderr lines. The
    stage is then running (or, at the longest delays, just finished)."""
    later = STAGES[STAGES.index(stage):]
    lines = []
    for line in proc.stderr:
        lines.append(line)
        if line.startswith(tuple(f"{s}:" for s in later)):
            time.sleep(rng.uniform(0.0, max_delay_s))
            proc.send_signal(sig)
            break
    lines += proc.stderr.readlines()
    proc.wait(timeout=600)
    return lines


def test_killed_and_terminated_runs_resume_to_the_same_file(tmp_path):
    seed = random.randrange(1 << 30)
    rng = random.Random(seed)
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    ref, out = tmp_path / "ref.h5", tmp_path / "out.h5"

    first = _start(tmp_path, cfg, ref)
    for line in first.stderr:                     # the lock is held from here on
        if line.startswith("scan:"):
            break
    second = subprocess.run([sys.executable, "-m", "eqscan.cli", "scan", str(cfg), "-o",
                             str(ref), "--no-figures", "-q"], capture_output=True, text=True,
                            env=_env(tmp_path), cwd=ROOT, timeout=300)
    assert second.returncode == 2, second.stderr
    assert "another eqscan run" in second.stderr and f"pid {first.pid}" in second.stderr
    first.stderr.read()
    assert first.wait(timeout=900) == 0

    proc = _start(tmp_path, cfg, out)
    _kill_during(proc, "scan", signal.SIGKILL, rng, 2.5)
    assert proc.returncode == -signal.SIGKILL, f"seed {seed}"
    proc = _start(tmp_path, cfg, out, "--resume")
    lines = _kill_during(proc, "continuation", signal.SIGKILL, rng, 1.0)
    assert proc.returncode == -signal.SIGKILL, f"seed {seed}: {''.join(lines)}"
    proc = _start(tmp_path, cfg, out, "--resume")
    lines = _kill_during(proc, "multistart", signal.SIGTERM, rng, 3.0)
    assert proc.returncode == 143, f"seed {seed}: {''.join(lines)}"
    assert "terminated; finished chunks are kept" in "".join(lines)
    assert "took over the stale lock" in "".join(lines)      # the SIGKILLed run's lock
    proc = _start(tmp_path, cfg, out, "--resume")
    err = proc.stderr.read()
    assert proc.wait(timeout=900) == 0, f"seed {seed}: {err}"
    assert "failed verification" not in err
    _assert_same_file(ref, out)
    assert not (tmp_path / "out.h5.partial").exists() and not (tmp_path / "out.h5.lock").exists()


# ----------------------------------------------------------------------------- in-process

SETS = small_sets(['stages=["scan"]'])


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text("")
    return path


def _scan(config, out, *extra):
    return cli.main(["scan", str(config), "-o", str(out), "-q", "--no-figures", *SETS, *extra])


def test_signal_during_the_final_write_aborts_it_and_resume_finishes(config, tmp_path,
                                                                     monkeypatch, capsys):
    import eqscan.results as writers     # the study writes each stage through these
    ref, out = tmp_path / "ref.h5", tmp_path / "out.h5"
    assert _scan(config, ref) == 0
    original = writers.write_scan

    for sig, code in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        def interrupted(*args, **kwargs):
            os.kill(os.getpid(), sig)        # arrives while HDF5 is writing
            time.sleep(0.05)
            return original(*args, **kwargs)
        monkeypatch.setattr(writers, "write_scan", interrupted)
        assert _scan(config, out) == code
        assert not out.exists()
        assert (tmp_path / "out.h5.partial").is_dir()
        assert not list(tmp_path.glob(".out.h5.tmp*"))
    monkeypatch.setattr(writers, "write_scan", original)
    capsys.readouterr()
    assert _scan(config, out, "--resume") == 0
    _assert_same_file(ref, out)


def test_a_failing_final_write_is_one_error_and_keeps_the_chunks(config, tmp_path,
                                                                monkeypatch, capsys):
    import eqscan.results as writers     # the study writes each stage through these

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(writers, "write_scan", disk_full)
    out = tmp_path / "out.h5"
    assert _scan(config, out) == 2
    err = capsys.readouterr().err
    assert err.count("eqscan: error:") == 1 and "writing the result failed" in err
    assert not out.exists() and not list(tmp_path.glob(".out.h5.tmp*"))
    assert any((tmp_path / "out.h5.partial").rglob("chunk_*.h5"))


def test_disk_filling_up_during_the_chunks_is_one_error(config, tmp_path, monkeypatch, capsys,
                                                        tmpfs):
    """A tmpfs too small for the chunks (the free-space estimate is bypassed)."""
    import eqscan.study as study
    mnt = tmpfs(tmp_path / "tiny", "256k")
    monkeypatch.setattr(study, "check_resources", lambda *a, **k: None)
    assert _scan(config, mnt / "o.h5") == 2
    err = capsys.readouterr().err
    assert err.count("eqscan: error:") == 1 and "No space left" in err
    assert not (mnt / "o.h5").exists() and not list(mnt.glob(".o.h5.tmp*"))


# ----------------------------------------------------------------------------- fuzz

hypothesis = pytest.importorskip("hypothesis")
st = hypothesis.strategies

KEYS = ["aircraft.x_cg", "aircraft.altitude_m", "aircraft.mass_kg", "scan.grid.step_deg",
        "scan.grid.beta_min_deg", "scan.refine.max_iter", "scan.store_fields", "aero.method",
        "continuation.parameter", "multistart.thrust_fraction", "controls.combine", "stages",
        "scan.grid", "scan", "nonsense", "scan.grid.step", "aircraft.x_cg.deeper"]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**30, 10**30).map(str),
    st.sampled_from(["true", "false", '"c1"', '"linear"', '"zip"', "[]", '["scan"]',
                     '["scan", "bogus"]', "[1, 2]", "{a = 1}", "none", '"none"', "", "=",
                     "0.35", "0.3", "1e-300", "-0.0", "'0.2'", '"\\u0000"', "[[1]]"]),
    st.text(max_size=12))


def _check_outcome(code: int, err: str, out: Path) -> None:
    lines = [ln for ln in err.splitlines() if ln.startswith("eqscan: error:")]
    if code == 0:
        with h5py.File(out, "r") as f:
            assert "scan/equilibria" in f and "eqscan_version" in f.attrs
    else:
        assert code == 2 and len(lines) == 1, err


@hypothesis.settings(max_examples=30, deadline=None, derandomize=True,
                     suppress_health_check=list(hypothesis.HealthCheck))
@hypothesis.given(sets=st.lists(st.tuples(st.sampled_from(KEYS), VALUES), max_size=3))
def test_fuzzed_set_values_exit_0_with_a_file_or_2_with_one_message(sets, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuzz")
    cfg, out = tmp / "c.toml", tmp / "o.h5"
    cfg.write_text("")
    argv = ["scan", str(cfg), "-o", str(out), "-q", "--no-figures", *SETS]
    for key, value in sets:
        argv += ["--set", f"{key}={value}"]
    argv += ["--set", "scan.grid.chunk_rows=8"]
    err = _run_capturing(argv)
    _check_outcome(*err, out)


TOML_VALUES = st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.integers(-5, 10**6),
                        st.booleans(), st.text(max_size=8),
                        st.lists(st.floats(-100, 100), max_size=3))
TABLES = st.fixed_dictionaries({}, optional={
    "aircraft": st.dictionaries(st.sampled_from(["x_cg", "altitude_m", "T_max_N", "bogus"]),
                                TOML_VALUES, max_size=2),
    "controls": st.dictionaries(st.sampled_from(["da_deg", "de_deg", "combine"]), TOML_VALUES,
                                max_size=2),
    "scan": st.fixed_dictionaries({}, optional={
        "refine": st.dictionaries(st.sampled_from(["max_iter", "tol", "x"]), TOML_VALUES,
                                  max_size=2)}),
    "stray": TOML_VALUES})


@hypothesis.settings(max_examples=20, deadline=None, derandomize=True,
                     suppress_health_check=list(hypothesis.HealthCheck))
@hypothesis.given(tree=TABLES, raw=st.one_of(st.none(), st.binary(max_size=40)))
def test_fuzzed_configs_exit_0_with_a_file_or_2_with_one_message(tree, raw, tmp_path_factory):
    from eqscan.config.loader import config_to_toml
    tmp = tmp_path_factory.mktemp("fuzz")
    cfg, out = tmp / "c.toml", tmp / "o.h5"
    if raw is None:
        cfg.write_text(config_to_toml(tree))
    else:
        cfg.write_bytes(raw)
    err = _run_capturing(["scan", str(cfg), "-o", str(out), "-q", "--no-figures", *SETS])
    _check_outcome(*err, out)


def _run_capturing(argv) -> tuple[int, str]:
    """cli.main with stderr captured (hypothesis runs outside pytest's capsys)."""
    import contextlib
    import io
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf):
        code = cli.main(argv)
    return code, buf.getvalue()
