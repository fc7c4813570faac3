"""Table loader: the shared data load, and each kind of bad input gets its own clear error."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from eqscan.model.tables import ENV_VAR, TABLE_SPECS, TableError, load_tables, resolve_data_dir


@pytest.fixture
def table_copy(tmp_path, tables):
    dst = tmp_path / "f16"
    shutil.copytree(tables.directory, dst)
    for p in dst.iterdir():
        p.chmod(0o644)
    return dst


def test_shapes_follow_axes_first_axis_fastest(tables):
    assert len(tables.tables) == 43
    for key, (_, axes) in TABLE_SPECS.items():
        assert tables.tables[key].shape == tuple(tables.axes[a].size for a in axes)
    # the first value of the file is [0,0,0]; the second is the next alpha
    raw = np.loadtxt(Path(tables.directory) / "CX0120_ALPHA1_BETA1_DH1_201.dat").ravel()
    assert tables.tables["cx"][1, 0, 0] == raw[1]
    assert tables.tables["cx"][0, 1, 0] == raw[20]
    assert tables.tables["cx"][0, 0, 1] == raw[20 * 19]


def test_env_var_and_argument(monkeypatch, table_copy, tables):
    monkeypatch.setenv(ENV_VAR, str(table_copy))
    assert resolve_data_dir() == table_copy.resolve()
    assert load_tables().sha256 == tables.sha256
    monkeypatch.setenv(ENV_VAR, "/nonexistent/dir")
    with pytest.raises(TableError, match="/nonexistent/dir"):
        load_tables()
    assert load_tables(table_copy).sha256 == tables.sha256


def test_missing_directory_lists_where_it_looked(tmp_path):
    with pytest.raises(TableError, match="not found.*argument: .*nope"):
        load_tables(tmp_path / "nope")


def test_missing_files_are_all_listed(table_copy):
    (table_copy / "CY0320_ALPHA1_BETA1_401.dat").unlink()
    (table_copy / "DH2.dat").unlink()
    with pytest.raises(TableError) as err:
        load_tables(table_copy)
    msg = str(err.value)
    assert "missing 2" in msg and "DH2.dat" in msg and "CY0320_ALPHA1_BETA1_*.dat" in msg
    assert str(table_copy) in msg


def test_wrong_number_of_values(table_copy):
    path = table_copy / "CM1120_ALPHA1_104.dat"
    path.write_text(path.read_text() + " 1.0\n")
    with pytest.raises(TableError, match=r"CM1120_ALPHA1_104.dat: expected 20 values .*found 21"):
        load_tables(table_copy)


def test_unparsable_token_names_position(table_copy):
    path = table_copy / "CN1220_ALPHA1_508.dat"
    path.write_text("0.1 0.2 0.x3\n" + path.read_text())
    with pytest.raises(TableError, match=r"CN1220_ALPHA1_508.dat: unparsable token '0.x3' at line 1, column 9"):
        load_tables(table_copy)


def test_non_finite_value(table_copy):
    path = table_copy / "CL1320_ALPHA1_606.dat"
    vals = path.read_text().split()
    vals[3] = "nan"
    path.write_text(" ".join(vals))
    with pytest.raises(TableError, match="CL1320_ALPHA1_606.dat: non-finite value 'nan'"):
        load_tables(table_copy)


def test_non_monotonic_axis(table_copy):
    (table_copy / "BETA1.dat").write_text(
        "-30 -25 -20 -15 -10 -8 -6 -4 -2 0 2 4 8 6 10 15 20 25 30")
    with pytest.raises(TableError, match="BETA1.dat: axis BETA1 must be strictly increasing"):
        load_tables(table_copy)


def test_hash_changes_with_any_value(table_copy, tables):
    path = table_copy / "ETA_DH1_brett.dat"
    path.write_text(path.read_text().replace("0.95", "0.96"))
    assert load_tables(table_copy).sha256 != tables.sha256
