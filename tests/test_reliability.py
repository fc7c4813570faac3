"""Nothing silently wrong (issue 16): one writer per output, checkpoints that cannot lie,
bounded resources, and one clear error (exit 2, one line, no traceback) for every kind of
bad input. The fast checks; the subprocess fault injections are in test_faults.py."""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from eqscan import cli
from eqscan._settings import ConfigError
from eqscan.config.loader import build_config
from eqscan.config.schema import StudyConfig
from eqscan.io.checkpoint import ChunkStore, run_chunks
from eqscan.io.hdf5 import atomic_h5
from eqscan.io.lock import LockError, OutputLock, lock_path
from eqscan.io.provenance import provenance, write_provenance
from eqscan.model.tables import TableError, load_tables, resolve_data_dir
from _small import small_sets

ROOT = Path(__file__).resolve().parents[1]
_sets = small_sets


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text('stages = ["scan"]\n')
    return path


def _one_error(argv, capsys, expect_in=()):
    """Run the CLI in-process (a traceback fails the test); exit 2 and one error line."""
    code = cli.main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("eqscan: error:")]
    assert code == 2, err
    assert len(lines) == 1, err
    for text in expect_in:
        assert text in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def table_copy(tmp_path):
    d = tmp_path / "f16"
    shutil.copytree(resolve_data_dir(), d)
    return d


# ----------------------------------------------------------------------------- 1. locking

def test_second_writer_fails_at_once_naming_the_holder(config, tmp_path, capsys):
    out = tmp_path / "o.h5"
    with OutputLock(out):
        line = _one_error(["scan", str(config), "-o", str(out), "-q", *_sets()], capsys,
                          ["another eqscan run", f"pid {os.getpid()}"])
        assert str(lock_path(out)) in line
        with pytest.raises(LockError):
            OutputLock(out).__enter__()
    assert not lock_path(out).exists()          # released and removed


def test_stale_lock_of_a_killed_process_is_taken_over(tmp_path):
    out = tmp_path / "o.h5"
    code = ("import os, signal, sys; from eqscan.io.lock import OutputLock; "
            f"OutputLock({str(out)!r}).__enter__(); print(os.getpid(), flush=True); "
            "os.kill(os.getpid(), signal.SIGKILL)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    dead_pid = proc.stdout.strip()
    assert dead_pid in lock_path(out).read_text()     # the holder left its file behind
    with OutputLock(out, quiet=True) as lock:
        assert lock.took_over is not None and f"pid {dead_pid}" in lock.took_over


def test_leftover_temporary_of_a_killed_final_write_is_removed(config, tmp_path, capsys):
    out = tmp_path / "o.h5"
    tmp = tmp_path / ".o.h5.tmpab12cd"
    tmp.write_bytes(b"half an HDF5 file")
    _one_error(["continue", str(config), "-o", str(out), "--seeds", str(tmp_path / "no.h5")],
               capsys, ["no.h5", "not found"])
    assert not tmp.exists()


# ----------------------------------------------------------------------------- 2. checkpoints

def _compute(i):
    rng = np.random.default_rng(i)
    return {"x": rng.normal(size=(50, 3)), "nested": {"k": np.arange(i + 3)},
            "s": np.array(["a", "bc"])}


def _chunked(store, resume):
    calls = []

    def compute(i):
        calls.append(i)
        return _compute(i)
    return run_chunks("stage", 4, compute, store, resume), calls


def _flip_data_byte(path):
    """Flip one byte of the raw data of dataset x (not the HDF5 structure)."""
    with h5py.File(path, "r") as f:
        offset = f["x"].id.get_offset()
    with open(path, "r+b") as fh:
        fh.seek(offset + 17)
        byte = fh.read(1)
        fh.seek(offset + 17)
        fh.write(bytes([byte[0] ^ 0x5A]))


@pytest.mark.parametrize("damage, why", [
    ("flip", "checksum mismatch"),
    ("truncate", "unreadable"),
    ("misplace", "holds chunk 1"),
    ("edit", "checksum mismatch"),
])
def test_damaged_chunk_is_reported_and_recomputed(tmp_path, capsys, damage, why):
    store = ChunkStore(tmp_path / "p", config="c")
    reference, _ = _chunked(store, resume=False)
    chunk = tmp_path / "p" / "stage" / "chunk_000002.h5"
    if damage == "flip":
        _flip_data_byte(chunk)
    elif damage == "truncate":
        chunk.write_bytes(chunk.read_bytes()[:1000])
    elif damage == "misplace":
        shutil.copy(tmp_path / "p" / "stage" / "chunk_000001.h5", chunk)
    else:                                   # a value changed through HDF5 itself
        with h5py.File(chunk, "r+") as f:
            f["x"][0, 0] += 1e-12
    store = ChunkStore(tmp_path / "p", config="c")
    results, calls = _chunked(store, resume=True)
    assert calls == [2]
    assert [r[:2] for r in store.rejected] == [("stage", 2)] and why in store.rejected[0][2]
    assert why in capsys.readouterr().err
    for a, b in zip(reference, results):
        np.testing.assert_array_equal(a["x"], b["x"])
        np.testing.assert_array_equal(a["nested"]["k"], b["nested"]["k"])


def test_undamaged_resume_recomputes_nothing_and_reports_nothing(tmp_path, capsys):
    store = ChunkStore(tmp_path / "p", config="c")
    _chunked(store, resume=False)
    _, calls = _chunked(ChunkStore(tmp_path / "p", config="c"), resume=True)
    assert calls == [] and capsys.readouterr().err == ""


@pytest.mark.slow
def test_tables_edited_between_kill_and_resume_are_not_mixed(config, tmp_path, capsys,
                                                              monkeypatch, table_copy):
    from eqscan.scan.driver import ScanJob
    out = tmp_path / "o.h5"
    original, calls = ScanJob.compute_block, {"n": 0}

    def dies_after_two(self, i):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self, i)
    monkeypatch.setattr(ScanJob, "compute_block", dies_after_two)
    argv = ["scan", str(config), "-o", str(out), "-q", "--no-figures", "--aerodata",
            str(table_copy), *_sets()]
    assert cli.main(argv) == 130
    monkeypatch.setattr(ScanJob, "compute_block", original)
    table = table_copy / "CM0120_ALPHA1_BETA1_DH1_101.dat"
    table.write_text(table.read_text().replace("-0.", "-1.", 1))
    _one_error([*argv, "--resume"], capsys, ["a different configuration", "without --resume"])


# ----------------------------------------------------------------------------- 3. tables

def test_a_second_file_for_a_table_is_an_error_listing_both(table_copy):
    real = next(table_copy.glob("CX0120_*.dat"))
    shutil.copy(table_copy / "CY0320_ALPHA1_BETA1_401.dat", table_copy / (real.stem + " (copy).dat"))
    with pytest.raises(TableError, match=r"more than one file .*CX0120.*\(copy\)\.dat"):
        load_tables(table_copy)


@pytest.mark.parametrize("token", ["1_5", "0x1p3", "١٢", "1.0.0", "--1"])
def test_only_the_formats_number_syntax_is_accepted(table_copy, token):
    path = table_copy / "CL1320_ALPHA1_606.dat"
    vals = path.read_text().split()
    vals[2] = token
    path.write_text(" ".join(vals))
    with pytest.raises(TableError, match="unparsable token"):
        load_tables(table_copy)


@pytest.mark.parametrize("kind", ["utf16", "latin1", "binary", "directory", "fifo", "dev_zero",
                                  "huge"])
def test_unreadable_table_kinds_are_one_error(table_copy, kind):
    path = table_copy / "CL1320_ALPHA1_606.dat"
    text = path.read_text()
    path.unlink()
    if kind == "utf16":
        path.write_text(text, encoding="utf-16")
    elif kind == "latin1":
        path.write_bytes(text.encode() + "  # é".encode("latin-1"))
    elif kind == "binary":
        path.write_bytes(bytes(range(256)) * 4)
    elif kind == "directory":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)                     # reading would hang: must be refused unread
    elif kind == "dev_zero":
        path.symlink_to("/dev/zero")        # reading would never end
    else:
        path.write_text(text + " 0.0" * 2_000_000)
    with pytest.raises(TableError, match="CL1320_ALPHA1_606.dat"):
        load_tables(table_copy)


def test_aerodata_path_with_quote_and_backslash(tmp_path, table_copy):
    odd = tmp_path / 'we"ird\\dir'
    table_copy.rename(odd)
    args = cli.build_parser().parse_args(["scan", str(tmp_path / "c.toml"), "--aerodata", str(odd)])
    (tmp_path / "c.toml").write_text("")
    config, _, _ = cli._load(args)
    assert config.aero.data_dir == str(odd)
    assert load_tables(config.aero.data_dir).directory == str(odd.resolve())


# ----------------------------------------------------------------------------- grid

def test_a_step_larger_than_the_range_is_refused(config, tmp_path, capsys):
    _one_error(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q",
                *_sets(["scan.grid.beta_min_deg=0.0", "scan.grid.beta_max_deg=1.0",
                        "scan.grid.step_deg=2.5"])],
               capsys, ["scan.grid.step_deg = 2.5", "larger than the smallest range"])


def test_non_finite_flag_stays_clear_on_the_default_grid(aero, aircraft):
    """β = 0 (exactly on the default grid) made L1 = 0 and the second root ±inf or 0/0."""
    from eqscan.scan.driver import ScanJob, ScanSettings
    from eqscan.scan.grid import FLAG_NONFINITE, FLAG_SINGULAR
    job = ScanJob(aero, aircraft, np.zeros((1, 3)), ScanSettings())
    assert 0.0 in job.beta_deg
    for i in range(job.n_blocks):
        flags = job.compute_block(i)["fields"]["flags"]
        assert not np.any(flags & FLAG_NONFINITE), f"block {i}"
        assert np.all(flags[..., job.beta_deg == 0.0] & FLAG_SINGULAR)   # still not used


# ----------------------------------------------------------------------------- 4. resources

@pytest.mark.parametrize("extra, text", [
    (["--set", "scan.grid.step_deg=0.001"], "GiB of memory"),
    (["--sweep", "aircraft.x_cg=0.3:0.4:100000000"], "more than 10000 points"),
    (["--sweep", "aircraft.x_cg=0.3:0.4:200", "--sweep", "aircraft.altitude_m=0:100:200"],
     "40000 sweep points"),
    (["--set", "scan.grid.step_deg=0.25", "--max-memory-gib", "1e-6"], "limit of"),
])
def test_resource_estimates_refuse_before_work(config, tmp_path, capsys, extra, text):
    _one_error(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q", *extra],
               capsys, [text])
    assert not (tmp_path / "o.h5.partial").exists()


def test_full_disk_is_refused_from_the_free_space(config, tmp_path, capsys, tmpfs):
    mnt = tmpfs(tmp_path / "small", "512k")
    _one_error(["scan", str(config), "-o", str(mnt / "o.h5"), "-q", *_sets()], capsys,
               ["GiB of disk", "are free"])
    assert not _open_paths_under(mnt)           # the log file beside the result is closed


def _open_paths_under(path: Path) -> list[str]:
    """The files below ``path`` that this process holds open (/proc/self/fd)."""
    held = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(str(path)):
            held.append(target)
    return held


def test_an_in_process_run_releases_its_log_file(config, tmp_path, capsys):
    _one_error(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q", "--set",
                "scan.grid.step_deg=0.25", "--max-memory-gib", "1e-6"], capsys, ["limit of"])
    assert (tmp_path / "o.h5.log").exists() and not _open_paths_under(tmp_path)


# ----------------------------------------------------------------------------- 5. bad input

@pytest.mark.parametrize("kind", ["utf16", "latin1", "binary", "directory", "fifo", "missing"])
def test_unreadable_config_kinds_are_one_error(tmp_path, capsys, kind):
    path = tmp_path / "c.toml"
    text = 'stages = ["scan"]\n# comment é\n'
    if kind == "utf16":
        path.write_text(text, encoding="utf-16")
    elif kind == "latin1":
        path.write_bytes(text.encode("latin-1"))
    elif kind == "binary":
        path.write_bytes(bytes(range(256)))
    elif kind == "directory":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    _one_error(["scan", str(path), "-o", str(tmp_path / "o.h5"), "-q"], capsys, [str(path)])


def test_output_that_is_an_existing_directory(config, tmp_path, capsys):
    (tmp_path / "out").mkdir()
    _one_error(["scan", str(config), "-o", str(tmp_path / "out"), "--overwrite", "-q"], capsys,
               ["is a directory"])


@pytest.mark.parametrize("case", ["read_only_output", "unreadable_table"])
def test_permissions_without_dac_override(config, tmp_path, table_copy, case):
    """Root ignores permission bits; without CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH
    (capsh) a read-only output
    directory and an unreadable table are each one error, before any work."""
    if shutil.which("capsh") is None:
        pytest.skip("capsh (Debian libcap2-bin) is not installed")
    out_dir = tmp_path / "ro"
    out_dir.mkdir()
    if case == "read_only_output":
        out_dir.chmod(0o555)
        expected = "cannot write in the output directory"
    else:
        (table_copy / "CL1320_ALPHA1_606.dat").chmod(0)
        expected = "CL1320_ALPHA1_606.dat: cannot read the table file (Permission denied)"
    cmd = (f"{sys.executable} -m eqscan.cli scan {config} -o {out_dir / 'o.h5'} -q "
           f"--no-figures --aerodata {table_copy} " + " ".join(_sets()))
    proc = subprocess.run(["capsh", "--drop=cap_dac_override,cap_dac_read_search", "--", "-c", cmd],
                          capture_output=True, text=True, timeout=300, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT), "EQSCAN_JAX_CACHE": "off"})
    if "capsh" in proc.stderr:
        pytest.skip(f"capsh cannot drop the capability here: {proc.stderr.strip()}")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("eqscan: error:") == 1 and "Traceback" not in proc.stderr
    assert expected in proc.stderr
    assert not (out_dir / "o.h5").exists()


def _bad_result(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.h5"
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("not HDF5\n")
    elif kind == "foreign":
        with h5py.File(path, "w") as f:
            f["data"] = np.arange(3)
    elif kind in ("bare", "truncated", "hollow"):
        with atomic_h5(path) as f:
            write_provenance(f, provenance("0" * 64))
            if kind != "bare":
                g = f.create_group("scan/equilibria")
                g["junk"] = np.zeros(100_000)
                f.create_group("continuation/branches/A")
        if kind == "truncated":
            path.write_bytes(path.read_bytes()[:4096])
    return path


KINDS = ["missing", "directory", "empty", "text", "foreign", "bare", "truncated", "hollow"]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command", ["info", "plot"])
def test_bad_result_files_for_info_and_plot(tmp_path, capsys, kind, command):
    path = _bad_result(tmp_path, kind)
    _one_error([command, str(path)], capsys, [str(path)])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command, option", [("continue", "--seeds"),
                                             ("multistart", "--branches")])
def test_bad_seed_and_branch_files(config, tmp_path, capsys, kind, command, option):
    path = _bad_result(tmp_path, kind)
    _one_error([command, str(config), "-o", str(tmp_path / "o.h5"), "-q", option, str(path)],
               capsys, [str(path)])
    assert not (tmp_path / "o.h5").exists()


# ----------------------------------------------------------------------------- 7. messages

@pytest.mark.parametrize("tree, key", [
    ({"continuation": {"V_min_mps": 300.0}}, "continuation.V_min_mps = 300.0"),
    ({"continuation": {"param_min": 3.0, "param_max": 2.0}}, "continuation.param_min = 3.0"),
    ({"continuation": {"arclength": {"ds": 1.0}}}, "continuation.arclength.ds = 1.0"),
    ({"multistart": {"grid": {"v_range_ft_s": [500.0, 100.0]}}},
     "multistart.grid.v_range_ft_s = (500.0, 100.0)"),
    ({"multistart": {"solve": {"pool_size": 100}}}, "multistart.solve.pool_size = 100"),
    ({"multistart": {"grid": {"omega_range_rad_s": [0.0, 0.0]}}},
     "multistart.grid.omega_range_rad_s"),
])
def test_cross_field_errors_name_the_key_where_it_sits(tree, key):
    with pytest.raises(ConfigError) as err:
        build_config(StudyConfig, tree, origin="c.toml")
    message = str(err.value)
    assert message.startswith("c.toml: ") and key in message
    for wrong in ("equilibrium.", " solve.", "(multistart.v_range", " continuation.ds"):
        assert wrong not in message


def test_unknown_key_suggests_a_key_that_exists():
    with pytest.raises(ConfigError, match=r"did you mean 'scan\.grid\.step_deg'\?"):
        build_config(StudyConfig, {}, overrides=["scan.step_deg=0.2"])
    with pytest.raises(ConfigError, match=r"e\.g\. scan\.grid\.step_deg=0\.2"):
        build_config(StudyConfig, {}, overrides=["scan.grid.step_deg"])


def test_set_and_sweep_errors_name_their_option(config, tmp_path, capsys):
    line = _one_error(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q",
                       "--set", "scan.grid.alpha_max_deg=-30"], capsys)
    assert line.startswith("eqscan: error: --set scan.grid.alpha_max_deg=-30 (with ")
    line = _one_error(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q",
                       "--sweep", "scan.grid.alpha_max_deg=-30:-25:2"], capsys)
    assert line.startswith("eqscan: error: --sweep scan.grid.alpha_max_deg=-30.0 (with ")
    assert "--set" not in line


# ----------------------------------------------------------------------------- 6. signals

def test_a_signal_swallowed_by_a_callback_stops_the_run_at_the_next_chunk(tmp_path):
    """Python ignores an exception raised in a callback (seen: SIGTERM landing in XLA's GC
    hook, the run went on and exited 0); the handler remembers the signal and the chunk
    loop raises it before the next chunk, with the chunk in hand saved."""
    from eqscan.io.signals import Terminated, clear_signals, raise_terminated
    clear_signals()
    store = ChunkStore(tmp_path / "o.h5.partial")

    def compute(i):
        if i == 1:
            try:                                   # what "Exception ignored in" amounts to
                raise_terminated(signal.SIGTERM, None)
            except Terminated:
                pass
        return {"x": np.array([float(i)])}
    try:
        with pytest.raises(Terminated):
            run_chunks("s", 4, compute, store, resume=False)
        assert [store.done("s", i) for i in range(4)] == [True, True, False, False]
    finally:
        clear_signals()
    assert run_chunks("s", 4, compute, store, resume=True)[3]["x"].tolist() == [3.0]
