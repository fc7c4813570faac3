"""Command line and study driver: clear errors for bad input, overwrite protection,
a run killed mid-way then resumed equals an uninterrupted one, figures from the file."""

import h5py
import numpy as np
import pytest

from eqscan import cli
from eqscan.scan.driver import ScanJob
from _small import small_sets

_sets = small_sets


@pytest.fixture
def config(tmp_path):
    path = tmp_path / "study.toml"
    path.write_text('stages = ["scan"]\n[aircraft]\nx_cg = 0.35\n')
    return path


def _run(argv, capsys):
    code = cli.main(argv)
    return code, capsys.readouterr().err


@pytest.mark.parametrize("toml, expected", [
    ('[aircraft]\nx_cgg = 0.3\n', "unknown key 'aircraft.x_cgg'"),
    ('[aircraft]\nx_cg = "far"\n', "aircraft.x_cg = 'far': expected float"),
    ('[scan.grid]\nstep_deg = -0.1\n', "scan.grid.step_deg = -0.1: out of range"),
    ('[aircraft\n', "invalid TOML"),
])
def test_bad_config_is_one_clear_error(tmp_path, capsys, toml, expected):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    code, err = _run(["scan", str(path), "-o", str(tmp_path / "o.h5"), "-q"], capsys)
    assert code == 2 and expected in err and str(path) in err
    assert not (tmp_path / "o.h5").exists()


def test_bad_set_and_sweep(config, tmp_path, capsys):
    code, err = _run(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q",
                      "--set", "aircraft.x_cg=2.0"], capsys)
    assert code == 2 and "aircraft.x_cg = 2.0: out of range" in err and "--set" in err
    code, err = _run(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q",
                      "--sweep", "aircraft.x_cg=0.3:0.4"], capsys)
    assert code == 2 and "aircraft.x_cg" in err


@pytest.mark.parametrize("value", ["two", "0", "-1", "65"])
def test_bad_solve_threads_variable_is_one_clear_error(config, tmp_path, capsys, monkeypatch,
                                                       value):
    monkeypatch.setenv("EQSCAN_SOLVE_THREADS", value)
    code, err = _run(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q"], capsys)
    assert code == 2 and f"$EQSCAN_SOLVE_THREADS = '{value}'" in err and "[1, 64]" in err
    assert not (tmp_path / "o.h5").exists()


def test_bad_table_directory(config, tmp_path, capsys):
    code, err = _run(["scan", str(config), "-o", str(tmp_path / "o.h5"), "-q",
                      "--aerodata", str(tmp_path / "no_tables")], capsys)
    assert code == 2 and "no_tables" in err and "not found" in err


def test_overwrite_protection(config, tmp_path, capsys):
    out = tmp_path / "o.h5"
    out.write_bytes(b"precious")
    code, err = _run(["scan", str(config), "-o", str(out), "-q"], capsys)
    assert code == 2 and "--overwrite" in err
    assert out.read_bytes() == b"precious"


def _arrays(path):
    with h5py.File(path, "r") as f:
        out = {}
        f["scan"].visititems(lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset) else None)
    return out


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_result(config, tmp_path, capsys, monkeypatch):
    ref = tmp_path / "ref.h5"
    assert cli.main(["scan", str(config), "-o", str(ref), "-q", "--no-figures", *_sets()]) == 0

    out = tmp_path / "run.h5"
    original = ScanJob.compute_block
    calls = {"n": 0}

    def dying(self, i):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return original(self, i)

    monkeypatch.setattr(ScanJob, "compute_block", dying)
    code, err = _run(["scan", str(config), "-o", str(out), "-q", "--no-figures", *_sets()], capsys)
    assert code == 130 and "--resume" in err
    assert not out.exists()                      # no half-written result under the final name
    assert (tmp_path / "run.h5.partial").is_dir()
    monkeypatch.setattr(ScanJob, "compute_block", original)
    resumed_calls = {"n": 0}

    def counting(self, i):
        resumed_calls["n"] += 1
        return original(self, i)

    monkeypatch.setattr(ScanJob, "compute_block", counting)
    assert cli.main(["scan", str(config), "-o", str(out), "-q", "--no-figures", "--resume",
                     *_sets()]) == 0
    total = len(range(0, 40, 8))                 # α rows 30…40 at 0.25°: 41 rows, blocks of 8
    assert resumed_calls["n"] == total - 2       # the two finished blocks were not recomputed
    a, b = _arrays(ref), _arrays(out)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not (tmp_path / "run.h5.partial").exists()


def test_plot_and_info_from_the_file(config, tmp_path, capsys):
    import jax
    jax.clear_caches()      # earlier tests compiled the scan in this process: make it load
    out = tmp_path / "o.h5"
    assert cli.main(["scan", str(config), "-o", str(out), "-q", "--timings",
                     "--figures", str(tmp_path / "run_figs"), *_sets()]) == 0
    assert "phase" in capsys.readouterr().err            # --timings prints the table
    _check_timings(out)
    assert cli.main(["plot", str(out), "-o", str(tmp_path / "figs")]) == 0
    assert (tmp_path / "figs" / "fig1_scan.png").stat().st_size > 10_000
    assert cli.main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "zero-gravity equilibria" in text and "table_hash" in text
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(out, group="scan", engine="h5netcdf") as ds:
        assert ds["sigma_q"].dims == ("control", "root", "alpha_deg", "beta_deg")
        assert ds["sigma_q"].attrs["units"] == "1"
        assert float(ds["alpha_deg"][0]) == 30.0


def _check_timings(out):
    """/timings has every phase of the run, the figures (drawn after the write) included,
    and xarray opens it."""
    from eqscan.io.timings_file import read_timings
    t = read_timings(out)
    phases = list(t["phase"])
    for name in ("imports + configuration", "tables + fit", "scan",
                 "scan refinement + stability", "write", "figures"):
        assert name in phases, phases
    assert np.all(t["wall_s"] >= 0) and t["wall_s"][phases.index("figures")] > 0
    assert t["compile_s"][phases.index("scan")] > 0 or t["cache_hits"].sum() > 0
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(out, group="timings", engine="h5netcdf") as ds:
        assert ds["wall_s"].attrs["units"] == "s" and ds.sizes["row"] == len(phases)


@pytest.mark.slow
def test_multistart_command_cross_checks_a_branch_file(tmp_path, capsys):
    """eqscan continue writes branches; eqscan multistart --branches matches against them."""
    cfg = tmp_path / "ms.toml"
    cfg.write_text('[multistart.grid]\nv_count = 2\nalpha_count = 3\nbeta_count = 3\n'
                   'omega_count = 2\ntheta_count = 2\nphi_count = 3\n')
    branches = tmp_path / "branches.h5"
    assert cli.main(["continue", str(cfg), "-o", str(branches), "-q", "--no-figures",
                     *_sets()]) == 0
    out = tmp_path / "ms.h5"
    assert cli.main(["multistart", str(cfg), "-o", str(out), "-q", "--branches",
                     str(branches), "--figures", str(tmp_path / "figs")]) == 0
    with h5py.File(out, "r") as f:
        m = f["multistart"]
        assert m.attrs["n_starts"] == 2 * 3 * 3 * 3 * 2 * 3     # signed rate axis: 2·2 − 1
        assert "crosscheck" in m
    assert (tmp_path / "figs" / "fig3_multistart.png").is_file()
    assert cli.main(["info", str(out)]) == 0
    assert "## multistart" in capsys.readouterr().out


@pytest.mark.parametrize("argv, code, min_out", [(["config", "schema", "--markdown"], 0, 1000),
                                                 (["run", "/no/such/study.toml"], 2, 0)])
def test_the_console_script_leaves_with_mains_code_and_all_its_output(argv, code, min_out,
                                                                      capsys):
    """``entry`` (the console script) ends the process with os._exit: main's exit code,
    and stdout and stderr flushed first (the same text as main in this process)."""
    import subprocess
    import sys
    assert cli.main(argv) == code
    expected = capsys.readouterr()
    run = subprocess.run([sys.executable, "-c", "import sys; from eqscan.cli import entry; "
                          f"sys.argv = ['eqscan', *{argv!r}]; entry()"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == code and len(expected.out) >= min_out
    assert run.stdout == expected.out
    assert run.stderr.splitlines()[-1:] == expected.err.splitlines()[-1:]
