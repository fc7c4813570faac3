"""Shareable results, the parts that need no computation: file modes under a umask, CF
flag words, units, the schema version check, the config schema and docs/config.md, CSV
round trips, --version, --dry-run counts, mode names of a manufactured spectrum, basin
fractions."""

import contextlib
import json
import os
import re
import stat
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from eqscan import cli
from eqscan.continuation.branch import STEP_STATUS_MEANING
from eqscan.io.hdf5 import (SCHEMA_VERSION, SchemaError, atomic_h5, flag_meanings, read_group,
                            write_array, write_mask)
from eqscan.io.provenance import provenance, write_provenance

CF_WORD = re.compile(r"^[A-Za-z0-9_.+@-]+$")     # CF 1.10 sec. 3.5: blank-separated words
ROOT = Path(__file__).resolve().parents[1]


@contextlib.contextmanager
def umask(mask):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o002, 0o664), (0o077, 0o600)])
def test_result_file_mode_follows_the_umask(tmp_path, mask, mode):
    """Like a file from open(): 0666 less the umask (mkstemp alone gives 0600)."""
    path = tmp_path / "r.h5"
    with umask(mask):
        with atomic_h5(path) as h5:
            h5["x"] = 1.0
        plain = tmp_path / "plain.txt"
        plain.write_text("x")
    assert stat.S_IMODE(path.stat().st_mode) == mode == stat.S_IMODE(plain.stat().st_mode)


def test_flag_meanings_are_cf_words_and_round_trip(tmp_path):
    codes = np.array(sorted(int(k) for k in STEP_STATUS_MEANING))
    with atomic_h5(tmp_path / "f.h5") as h5:
        write_mask(h5, "step_status", codes, STEP_STATUS_MEANING)
    with h5py.File(tmp_path / "f.h5") as h5:
        attrs = dict(h5["step_status"].attrs)
    words = attrs["flag_meanings"].split(" ")
    assert len(words) == len(attrs["flag_values"]) == len(STEP_STATUS_MEANING)
    assert all(CF_WORD.match(w) for w in words), words
    assert "," not in attrs["flag_meanings"] and attrs["units"] == "1"
    got = flag_meanings(attrs)
    assert got[5] == "corrector_met_a_non-finite_residual_Jacobian_or_tangent"
    assert got[0] == "accepted_at_the_first_try"


def test_empty_units_are_refused(tmp_path):
    with atomic_h5(tmp_path / "u.h5") as h5:
        with pytest.raises(ValueError, match=r"x: units must be a non-empty UDUNITS"):
            write_array(h5, "x", np.zeros(3), units="", long_name="x")
        with pytest.raises(ValueError, match="units must be"):
            write_array(h5, "y", np.zeros(3), units="  ", long_name="y")


def test_schema_version_and_conventions_are_written_and_checked(tmp_path):
    path = tmp_path / "p.h5"
    with atomic_h5(path) as h5:
        write_provenance(h5, provenance("none"))
        h5["x"] = 1.0
    with h5py.File(path) as h5:
        a = dict(h5.attrs)
    assert a["Conventions"] == "CF-1.10" and a["eqscan_schema_version"] == SCHEMA_VERSION
    for key in ("scipy_version", "matplotlib_version", "jax_devices"):
        assert a[key] not in ("", "unknown"), key
    assert read_group(path)["arrays"]["x"] == 1.0
    newer = tmp_path / "newer.h5"
    with atomic_h5(newer) as h5:
        h5.attrs["eqscan_schema_version"] = "99.0"
    with pytest.raises(SchemaError, match=r"newer.h5: eqscan_schema_version = '99.0'.*upgrade"):
        read_group(newer)
    legacy = tmp_path / "legacy.h5"       # before the attribute existed: still readable
    with atomic_h5(legacy) as h5:
        h5["x"] = 2.0
    assert read_group(legacy)["arrays"]["x"] == 2.0


def test_csv_round_trip_keeps_numbers_text_and_units(tmp_path):
    from eqscan.export import read_csv, write_csv
    rng = np.random.default_rng(1)
    table = {"branch": (np.array(["A", "A'", 'q"uote, comma']), "1"),
             "V_e_mps": (rng.normal(size=3) * 1e3, "m/s"), "n": (np.array([1, -2, 3]), "1"),
             "x": (np.array([np.nan, np.inf, 1e-300]), "rad")}
    path = write_csv(tmp_path / "t.csv", table)
    assert path.read_text().splitlines()[0] == "branch [1],V_e_mps [m/s],n [1],x [rad]"
    back = read_csv(path)
    assert list(back) == list(table)
    for k, (values, units) in table.items():
        np.testing.assert_array_equal(back[k][0], values)
        assert back[k][1] == units


def test_config_schema_lists_every_key_with_its_metadata():
    from eqscan.config.describe import schema
    from eqscan.config.loader import config_to_toml
    from eqscan.config.schema import StudyConfig
    entries = {e["key"]: e for e in schema()}
    toml_keys = set()

    def walk(tree, prefix=""):
        for k, v in tree.items():
            walk(v, f"{prefix}{k}.") if isinstance(v, dict) else toml_keys.add(prefix + k)
    walk(tomllib.loads(config_to_toml(StudyConfig())))
    assert set(entries) == toml_keys                  # every key of the resolved config
    step = entries["scan.grid.step_deg"]
    assert (step["type"], step["default"], step["lo"], step["hi"], step["unit"]) == \
        ("float", 0.1, 1e-4, 10.0, "deg")
    assert entries["aero.method"]["choices"] == ["c1", "linear"]
    assert entries["continuation.arclength.max_steps"]["default"] == \
        StudyConfig().continuation.arclength.max_steps


def test_docs_config_md_is_generated_from_the_schema():
    from eqscan.config.describe import schema_markdown
    assert (ROOT / "docs" / "config.md").read_text() == schema_markdown(), \
        "docs/config.md is stale: eqscan config schema --markdown > docs/config.md"


def test_config_show_and_schema_commands(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[aircraft]\nx_cg = 0.3\n")
    assert cli.main(["config", "show", str(cfg), "--set", "scan.grid.step_deg=0.5"]) == 0
    shown = tomllib.loads(capsys.readouterr().out)
    assert shown["aircraft"]["x_cg"] == 0.3 and shown["scan"]["grid"]["step_deg"] == 0.5
    assert cli.main(["config", "schema"]) == 0
    keys = {e["key"] for e in json.loads(capsys.readouterr().out)}
    assert "multistart.grid.v_count" in keys


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == "eqscan 0.1.0"


def test_dry_run_counts_cases_blocks_and_starts(tmp_path, capsys):
    from eqscan.config.schema import StudyConfig
    from eqscan.scan.grid import iter_blocks
    cfg = tmp_path / "c.toml"
    cfg.write_text('[controls]\nde_deg = [-2.0, 2.0]\n[scan.grid]\nstep_deg = 1.0\n'
                   'chunk_rows = 16\n')
    out = tmp_path / "never.h5"
    assert cli.main(["run", str(cfg), "-o", str(out), "--dry-run",
                     "--sweep", "aircraft.x_cg=0.3:0.4:3"]) == 0
    text = capsys.readouterr().out
    a, _ = StudyConfig().scan.grid.__class__(step_deg=1.0, chunk_rows=16).axes_deg()
    blocks = 3 * len(list(iter_blocks(a.size, 16)))           # three sweep points
    starts = 6 * StudyConfig().multistart.n_starts              # 3 points x 2 controls
    assert "cases: 6 " in text and f"scan: {blocks} blocks" in text
    assert f"multistart: {starts:,} starts" in text
    assert re.search(r"estimate total: \d", text) and "[aircraft]" in text
    assert not out.exists() and not out.with_suffix(".h5.partial").exists()


def test_measured_rates_fall_back_to_documented_constants(tmp_path):
    from eqscan.dryrun import MEASURED, measured_rates
    assert measured_rates(tmp_path / "missing.json") == MEASURED
    if (ROOT / "benchmarks" / "results.json").is_file():
        r = measured_rates()
        assert r["multistart_starts_per_s"] > 0 and "results.json" in r["source"]


def _pair(z):
    return [z, np.conj(z)]


def test_mode_names_of_a_conventional_spectrum():
    """A manufactured spectrum with known modes, shuffled: flap lags at −1/k, the pairs by
    frequency, the reals by magnitude."""
    from eqscan.plot.eigen import name_modes
    sp, dr, ph = -2.0 + 3.0j, -0.2 + 1.5j, -0.01 + 0.1j
    eig = np.array([*_pair(sp), *_pair(dr), *_pair(ph), -3.5 + 0j, -0.02 + 0j,
                    -7.25 + 0j, -7.353 + 0j])
    perm = np.random.default_rng(0).permutation(10)
    names = name_modes(eig[perm], flap_poles=(-7.25, -1 / 0.136))
    expect = np.array(["short period"] * 2 + ["Dutch roll"] * 2 + ["phugoid"] * 2
                      + ["roll", "spiral", "flap lag", "flap lag"], dtype=object)[perm]
    assert names.tolist() == expect.tolist()


def test_mode_names_are_left_out_for_other_patterns():
    from eqscan.plot.eigen import name_modes
    eig = np.array([*_pair(-1 + 2j), *_pair(-0.1 + 1j), -1.0, -2.0, -3.0, 0.5, -7.25, -7.353])
    names = name_modes(eig.astype(complex), flap_poles=(-7.25, -1 / 0.136))
    assert sorted(set(names.tolist())) == ["", "flap lag"]


def test_basin_fractions_count_every_start_once():
    from eqscan.plot.multistart import basin_fractions
    values = np.repeat([0.0, 1.0, 2.0], 4)
    cluster = np.array([0, 0, 1, -1, 1, 1, 1, 1, -1, -1, -1, 0])
    centres, frac = basin_fractions(values, cluster, k_all=2)
    np.testing.assert_array_equal(centres, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(frac, [[0.5, 0.25, 0.25], [0, 1, 0], [0.25, 0, 0.75]])
    rng = np.random.default_rng(3)                 # Sobol'-like: many distinct values, binned
    v = rng.uniform(size=1000)
    c, f = basin_fractions(v, rng.integers(-1, 3, 1000), k_all=3, max_bins=8)
    assert c.size == 8 and np.allclose(f.sum(axis=1), 1.0)


def test_umask_is_found_without_proc(tmp_path, monkeypatch):
    """Where /proc/self/status cannot be read the umask is read back with os.umask."""
    import builtins

    from eqscan.io import hdf5
    real_open = builtins.open

    def no_proc(path, *a, **k):
        if str(path).startswith("/proc/"):
            raise OSError("no /proc here")
        return real_open(path, *a, **k)
    monkeypatch.setattr(builtins, "open", no_proc)
    with umask(0o027):
        assert hdf5._umask_mode() == 0o640
        assert os.umask(0o027) == 0o027          # left as it was
