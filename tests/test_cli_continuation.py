"""eqscan continue / run with continuations in any parameter: end to end on a tiny scan,
and bad choices as one error (exit 2) naming the key and value before any long work."""

import h5py
import pytest

from eqscan import cli
from _small import small_sets

SETS = small_sets()


@pytest.mark.parametrize("toml, expected", [
    ('[continuation]\nparameter = "mach"\n', "continuation.parameter = 'mach'"),
    ('[continuation]\nparameter = "de_deg"\nparam_max = 40.0\n',
     "param_max = 40.0: outside the range of de_deg"),
    ('[[continuation.runs]]\nparameter = "x_cg"\nstart = "branch"\n', "start_label"),
    ('[[continuation.runs]]\nparameter = "x_cg"\nstart = "branch"\nstart_label = "A"\n'
     'start_file = "missing.h5"\n', "continuation.runs[0].start_file = 'missing.h5'"),
    ('[continuation]\nparameter = "de_deg"\nstart = "state"\nstart_V_e_mps = 80.0\n'
     'start_state = [1.0, 0.5, 0.0, 0.0, 0.0, 0.0, 39.6, 41.0, 0.0, 0.0]\n',
     "not an equilibrium"),
])
def test_bad_continuation_is_one_error_before_the_scan(tmp_path, capsys, toml, expected):
    path = tmp_path / "c.toml"
    path.write_text('stages = ["scan", "continuation"]\n' + toml)
    code = cli.main(["continue", str(path), "-o", str(tmp_path / "o.h5"), "-q", *SETS])
    err = capsys.readouterr().err
    assert code == 2 and expected in err and "Traceback" not in err
    assert not (tmp_path / "o.h5").exists() and not (tmp_path / "o.h5.partial").exists()


@pytest.mark.slow
def test_continue_in_elevator_then_cg_from_its_branch(tmp_path, capsys):
    """README's continuation.parameter = "de_deg" (seeds at V_e = 80 m/s), then a run in x_cg
    at fixed thrust from the first point of one of its branches; figures from the file."""
    path = tmp_path / "c.toml"
    path.write_text('[continuation]\nparameter = "de_deg"\nparam_min = -2.0\nparam_max = 2.0\n'
                    'start_V_e_mps = 80.0\nstart_label = "A"\n'
                    '[[continuation.runs]]\nparameter = "x_cg"\nhold = "thrust"\n'
                    'param_min = 0.34\nparam_max = 0.36\nstart = "branch"\n'
                    'start_label = "de_deg@A"\nstart_point = 0\n')
    out = tmp_path / "c.h5"
    assert cli.main(["continue", str(path), "-o", str(out), "-q", "--figures",
                     str(tmp_path / "figs"), *SETS]) == 0
    with h5py.File(out, "r") as f:
        g = f["continuation/branches"]
        assert sorted(g) == ["de_deg@A", "x_cg@de_deg@A[0]"]
        de, cg = g["de_deg@A"], g["x_cg@de_deg@A[0]"]
        assert de.attrs["start"] == "seed A at V_e = 80 m/s" and de.attrs["hold"] == "speed"
        assert abs(de["V_e_mps"][0] - 80.0) < 1e-9
        assert sorted([de["parameter"][0], de["parameter"][-1]]) == [-2.0, 2.0]
        assert cg.attrs["hold"] == "thrust" and cg.attrs["parameter_units"] == "cbar"
        assert abs(cg["T_N"][0] - de["T_N"][0]) < 1e-6 * abs(de["T_N"][0])
    assert (tmp_path / "figs" / "branches_de_deg.png").is_file()
    assert (tmp_path / "figs" / "branches_x_cg.png").is_file()
    assert cli.main(["info", str(out)]) == 0
    assert "x_cg@de_deg@A[0]" in capsys.readouterr().out
