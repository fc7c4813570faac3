"""TOML loading, --set overrides, sweeps and the TOML writer, on a stand-in settings schema."""

import dataclasses

import pytest

from eqscan._settings import ConfigError, check_settings, setting
from eqscan.config import (apply_overrides, config_to_toml, load_config, parse_sweep,
                           sweep_points)


@dataclasses.dataclass(frozen=True)
class Scan:
    step_deg: float = setting(0.5, lo=0.01, hi=10.0, unit="deg")
    alpha_range_deg: tuple[float, float] = setting((-10.0, 90.0), lo=-180.0, hi=180.0)
    n_iter: int = setting(20, lo=1, hi=1000)
    method: str = setting("c1", choices=("c1", "c2"))
    refine: bool = setting(True)
    tol: float | None = setting(None, lo=0.0)
    weights: tuple[float, ...] = setting((1.0, 2.0))

    def __post_init__(self):
        check_settings(self, "scan.")
        if self.alpha_range_deg[0] >= self.alpha_range_deg[1]:
            raise ConfigError(f"scan.alpha_range_deg = {self.alpha_range_deg!r}: "
                              f"need min < max")


@dataclasses.dataclass(frozen=True)
class Aircraft:
    x_cg: float = setting(0.35, lo=0.2, hi=0.45)
    tail: str | None = setting(None)

    def __post_init__(self):
        check_settings(self, "aircraft.")


@dataclasses.dataclass(frozen=True)
class Run:
    seed: int = setting(0, lo=0)
    scan: Scan = setting(Scan())
    aircraft: Aircraft = setting(Aircraft(x_cg=0.3))   # a non-default nested default

    def __post_init__(self):
        check_settings(self)


def _toml(tmp_path, text, name="run.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_file_and_nested_tables_map_onto_dataclasses(tmp_path):
    path = _toml(tmp_path, "seed = 3\n[scan]\nstep_deg = 1\nalpha_range_deg = [0, 60]\n"
                           "method = \"c2\"\n")
    cfg = load_config(path, Run)
    assert cfg.seed == 3 and cfg.scan.method == "c2"
    assert cfg.scan.step_deg == 1.0 and isinstance(cfg.scan.step_deg, float)  # int → float
    assert cfg.scan.alpha_range_deg == (0.0, 60.0)                           # array → tuple
    assert cfg.aircraft == Aircraft(x_cg=0.3)          # absent table keeps its own default


def test_overrides_are_parsed_as_toml_values(tmp_path):
    path = _toml(tmp_path, "[scan]\nstep_deg = 1.0\n")
    cfg = load_config(path, Run, ["scan.step_deg=0.2", "scan.refine=false", 'scan.method="c2"',
                                  "scan.weights=[3, 4, 5]", "aircraft.tail=vertical",
                                  "scan.tol=1e-9", "aircraft.x_cg=0.4"])
    assert cfg.scan.step_deg == 0.2 and cfg.scan.refine is False and cfg.scan.method == "c2"
    assert cfg.scan.weights == (3.0, 4.0, 5.0) and cfg.aircraft.tail == "vertical"
    assert cfg.scan.tol == 1e-9 and cfg.aircraft.x_cg == 0.4
    assert load_config(None, Run, ["scan.tol=none"]).scan.tol is None
    tree = {"scan": {"step_deg": 1.0}}
    assert apply_overrides(tree, ["scan.n_iter=5", "seed=2"]) == {
        "scan": {"step_deg": 1.0, "n_iter": 5}, "seed": 2}
    assert tree == {"scan": {"step_deg": 1.0}}        # input not modified


def test_unknown_key_names_file_dotted_key_and_allowed_keys(tmp_path):
    path = _toml(tmp_path, "[scan]\nstpe_deg = 1.0\n")
    with pytest.raises(ConfigError) as err:
        load_config(path, Run)
    msg = str(err.value)
    assert str(path) in msg and "'scan.stpe_deg'" in msg and "did you mean 'scan.step_deg'" in msg
    assert "allowed keys in [scan]: alpha_range_deg, method, n_iter" in msg
    with pytest.raises(ConfigError, match="unknown key 'colour'.*at the top level"):
        load_config(_toml(tmp_path, "colour = 1\n", "b.toml"), Run)


@pytest.mark.parametrize("text, expected", [
    ("[scan]\nn_iter = 2.5\n", r"scan\.n_iter = 2\.5: expected int, got float"),
    ("[scan]\nstep_deg = \"big\"\n", r"scan\.step_deg = 'big': expected float, got str"),
    ("[scan]\nstep_deg = 50.0\n", r"scan\.step_deg = 50\.0: out of range, allowed "
                                   r"\[0\.01, 10\.0\] deg"),
    ("[scan]\nmethod = \"c3\"\n", r"scan\.method = 'c3': expected one of 'c1', 'c2'"),
    ("[scan]\nalpha_range_deg = [1.0]\n", r"scan\.alpha_range_deg = \(1\.0,\): expected "
                                         r"tuple\[float, float\], got tuple"),
    ("[scan]\nalpha_range_deg = [50.0, 10.0]\n", r"need min < max"),
    ("scan = 3\n", r"scan = 3: expected a table \[scan\] of Scan"),
])
def test_type_range_and_cross_field_errors_name_the_file(tmp_path, text, expected):
    path = _toml(tmp_path, text)
    with pytest.raises(ConfigError, match=expected) as err:
        load_config(path, Run)
    assert str(err.value).startswith(f"{path}: ")


def test_bad_set_errors_say_they_came_from_set(tmp_path):
    path = _toml(tmp_path, "")
    with pytest.raises(ConfigError, match=r"^--set scan\.step_deg=abc: scan\.step_deg = 'abc': "
                                          r"expected float"):
        load_config(path, Run, ["scan.step_deg=abc"])
    with pytest.raises(ConfigError, match=r"^--set aircraft\.x_cg=0\.9: .*out of range"):
        load_config(path, Run, ["aircraft.x_cg=0.9"])
    with pytest.raises(ConfigError, match=r"^--set scan\.nope=1: unknown key 'scan\.nope'"):
        load_config(path, Run, ["scan.nope=1"])
    with pytest.raises(ConfigError, match=r"expected key=value"):
        load_config(path, Run, ["scan.step_deg"])
    with pytest.raises(ConfigError, match=r"--set seed\.x=1: seed is a value, not a table"):
        load_config(path, Run, ["seed=1", "seed.x=1"])
    with pytest.raises(ConfigError, match=r"^--set scan\.alpha_range_deg=\[5, 1\] \(with .*run"
                                          r"\.toml\): scan\.alpha_range_deg"):
        load_config(path, Run, ["scan.alpha_range_deg=[5, 1]"])


def test_missing_file_and_invalid_toml_name_the_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nothere\.toml: configuration file not found"):
        load_config(tmp_path / "nothere.toml", Run)
    path = _toml(tmp_path, "[scan]\nstep_deg = = 1\n")
    with pytest.raises(ConfigError, match=r"run\.toml: invalid TOML: .*line 2"):
        load_config(path, Run)


def test_config_to_toml_roundtrips(tmp_path):
    cfg = load_config(None, Run, ["scan.tol=0.001", "scan.method=c2", "aircraft.tail=a \"b\"\n",
                                  "scan.weights=[]", "seed=7"])
    text = config_to_toml(cfg)
    assert load_config(_toml(tmp_path, text), Run) == cfg
    default = Run()
    assert load_config(_toml(tmp_path, config_to_toml(default), "d.toml"), Run) == default
    assert config_to_toml({"a": 1, "t": {"x": [1.5, True], "u": {"s": "q"}}}) == (
        'a = 1\n\n[t]\nx = [1.5, true]\n\n[t.u]\ns = "q"\n')


def test_sweep_parsing_and_product_order():
    key, values = parse_sweep("scan.step_deg=0.5:1.5:3", Run)
    assert key == "scan.step_deg" and values == (0.5, 1.0, 1.5)
    assert parse_sweep("scan.n_iter=10:30:3", Run)[1] == (10, 20, 30)
    points = sweep_points([("scan.step_deg", (0.5, 1.0)), ("seed", (1, 2, 3))])
    assert points[:4] == [("scan.step_deg=0.5", "seed=1"), ("scan.step_deg=0.5", "seed=2"),
                          ("scan.step_deg=0.5", "seed=3"), ("scan.step_deg=1.0", "seed=1")]
    assert len(points) == 6 and sweep_points([]) == [()]
    assert load_config(None, Run, points[5]).seed == 3


@pytest.mark.parametrize("text, expected", [
    ("scan.step_deg=1:2", r"expected key=start:stop:num"),
    ("scan.step_deg", r"expected key=start:stop:num"),
    ("scan.step_deg=a:2:3", r"must be numbers"),
    ("scan.step_deg=1:2:1", r"num >= 2"),
    ("scan.method=1:2:3", r"scan\.method is not numeric"),
    ("scan.n_iter=1:2:3", r"scan\.n_iter is an integer"),
    ("scan.step_deg=1:20:3", r"out of range"),
    ("scan.stp=1:2:3", r"unknown key 'scan\.stp'"),
])
def test_bad_sweeps_are_refused_clearly(text, expected):
    with pytest.raises(ConfigError, match=expected):
        parse_sweep(text, Run)


def test_duplicate_sweep_refused():
    with pytest.raises(ConfigError, match="seed swept more than once"):
        sweep_points([("seed", (1,)), ("seed", (2,))])



def test_one_settings_serialiser_for_json_and_toml():
    """config_to_toml writes settings_to_dict(toml=True): the JSON tree less the None of
    fields that also take strings (TOML has no null; "none" would read back as a string),
    and the study configuration reads back from it unchanged."""
    import dataclasses
    import tomllib

    from eqscan._settings import settings_to_dict
    from eqscan.config.loader import build_config, config_to_toml
    from eqscan.config.schema import StudyConfig

    @dataclasses.dataclass(frozen=True)
    class Inner:
        path: str | None = None
        bound: float | None = None

    @dataclasses.dataclass(frozen=True)
    class Outer:
        inner: Inner = Inner()
        runs: tuple = (Inner(path="a.h5"),)

    assert settings_to_dict(Outer()) == {"inner": {"path": None, "bound": None},
                                         "runs": [{"path": "a.h5", "bound": None}]}
    assert settings_to_dict(Outer(), toml=True) == {"inner": {"bound": None},
                                                    "runs": [{"path": "a.h5", "bound": None}]}
    assert tomllib.loads(config_to_toml(Outer())) == {"inner": {"bound": "none"},
                                                      "runs": [{"path": "a.h5", "bound": "none"}]}
    config = StudyConfig()
    assert settings_to_dict(config, toml=True) == settings_to_dict(config)  # no str | None
    assert build_config(StudyConfig, tomllib.loads(config_to_toml(config)), origin="t") == config
