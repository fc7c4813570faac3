"""The public API (eqscan/__init__.py, docs/api.md): every public name importable and
documented, the stage functions' signatures pinned, importing eqscan touches no matplotlib
backend and compiles nothing; and, end to end on a coarse grid, the worked example of
docs/api.md (examples/paper_study.py) gives results whose ``to_xarray()`` equals what
``xarray.open_dataset`` reads from the file of ``run_study`` (the CLI's path), with the
CLI's branch labels."""

import inspect
import runpy
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

import eqscan

ROOT = Path(__file__).resolve().parents[1]
API_DOC = (ROOT / "docs" / "api.md").read_text(encoding="utf-8")

# the worked example on a coarse grid, few continuation steps and 360 starts
COARSE = ["scan.grid.alpha_min_deg=30.0", "scan.grid.alpha_max_deg=40.0",
          "scan.grid.beta_min_deg=-20.0", "scan.grid.beta_max_deg=16.0",
          "scan.grid.step_deg=0.25", "scan.grid.chunk_rows=8",
          "continuation.param_max=0.1", "continuation.stop_on_leaving=false",
          "multistart.chunk_size=100",
          "multistart.grid.v_range_ft_s=[180.0, 330.0]", "multistart.grid.v_count=2",
          "multistart.grid.alpha_range_deg=[20.0, 50.0]", "multistart.grid.alpha_count=3",
          "multistart.grid.beta_range_deg=[-15.0, 15.0]", "multistart.grid.beta_count=2",
          "multistart.grid.omega_range_rad_s=[0.0, 0.8]", "multistart.grid.omega_count=2",
          "multistart.grid.theta_range_deg=[-50.0, 15.0]", "multistart.grid.theta_count=2",
          "multistart.grid.phi_range_deg=[-150.0, 90.0]", "multistart.grid.phi_count=5"]


def test_every_public_name_is_importable_documented_and_in_api_md():
    assert len(eqscan.__all__) == len(set(eqscan.__all__))
    for name in eqscan.__all__:
        obj = getattr(eqscan, name)
        if name != "__version__":
            assert inspect.getdoc(obj), name
            assert f"`{name}" in API_DOC or f".{name}(" in API_DOC, f"{name} not in docs/api.md"
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        eqscan.nope


@pytest.mark.parametrize("name, params", [
    ("load_config", ["path", "overrides"]),
    ("load_model", ["config", "aerodata"]),
    ("scan_equilibria", ["model", "controls_deg", "settings"]),
    ("continue_branches", ["model", "seeds", "settings"]),
    ("multistart_equilibria", ["model", "controls_deg", "settings", "branches"]),
    ("atlas_equilibria", ["model", "settings", "quiet"]),
    ("save_results", ["path", "model", "results", "overwrite"]),
    ("read_result", ["path"]),
    ("run_study", ["config", "out_path", "stages", "sweeps", "base_tree", "origin",
                   "overwrite", "resume", "quiet", "seeds", "branches_file", "limits",
                   "execution", "timings"]),
])
def test_signatures_are_pinned(name, params):
    assert list(inspect.signature(getattr(eqscan, name)).parameters) == params


def test_errors_and_status_codes_are_the_ones_raised_and_stored():
    from eqscan._settings import ConfigError
    from eqscan.solve.status import STATUS_MEANINGS
    assert eqscan.ConfigError is ConfigError and issubclass(eqscan.TableError, Exception)
    assert {int(s) for s in eqscan.Status} == set(STATUS_MEANINGS)
    with pytest.raises(eqscan.ConfigError, match="aircraft.x_cg = 2.0: out of range"):
        eqscan.load_config(None, ["aircraft.x_cg=2.0"])


def test_import_sets_float64_and_nothing_else():
    """In a fresh interpreter: x64 on, no matplotlib imported by ``import eqscan``, and the
    plot modules leave the backend a notebook chose alone."""
    code = ("import matplotlib; matplotlib.use('svg'); import sys, eqscan, jax; "
            "assert jax.config.jax_enable_x64; "
            "import eqscan.plot.scan, eqscan.plot.multistart; "
            "print(matplotlib.get_backend(), 'matplotlib.pyplot' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT, env={**__import__("os").environ,
                                                    "PYTHONPATH": str(ROOT)})
    assert out.stdout.split() == ["svg", "False"]
    code = "import sys, eqscan; print(sorted(m for m in ('matplotlib', 'h5py', 'eqscan.study') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT, env={**__import__("os").environ,
                                                    "PYTHONPATH": str(ROOT)})
    assert out.stdout.strip() == "[]"
    # the CLI's start does not load SciPy either (0.3-0.5 s): the clustering imports it
    code = ("import sys, eqscan.cli, eqscan.multistart.cluster as c, numpy as np; "
            "print('scipy' in sys.modules, end=' '); "
            "print(c.cluster_states(np.array([[0.0], [0.05], [1.0]]), 1.0, 0.1)[2].tolist())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT, env={**__import__("os").environ,
                                                    "PYTHONPATH": str(ROOT)})
    assert out.stdout.split(" ", 1) == ["False", "[2, 1]\n"]


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """Run examples/paper_study.py (the docs' worked example) in this process, coarse."""
    out = tmp_path_factory.mktemp("api") / "api.h5"
    config = tmp_path_factory.mktemp("cfg") / "paper.toml"
    config.write_text((ROOT / "configs" / "paper.toml").read_text())
    argv = sys.argv
    sys.argv = ["paper_study.py", str(config), str(out), *COARSE]
    try:
        ns = runpy.run_path(str(ROOT / "examples" / "paper_study.py"), run_name="__main__")
    finally:
        sys.argv = argv
    study = out.with_name("study.h5")
    eqscan.run_study(ns["config"], study, quiet=True)
    return ns, out, study


def _open(path, group):
    xr = pytest.importorskip("xarray")
    with xr.open_dataset(path, group=group, engine="h5netcdf") as ds:
        return ds.load()


def _without_timing(ds):
    ds.attrs.pop("timing", None)          # wall times differ from run to run
    return ds


@pytest.mark.slow
def test_to_xarray_equals_the_cli_file(example):
    xr = pytest.importorskip("xarray")
    ns, _, study = example
    pairs = [(ns["seeds"], "scan"), (ns["seeds"], "scan/equilibria"),
             (ns["branches"], "A"), (ns["branches"], "continuation/branches/B'/special_points"),
             (ns["found"], "multistart"), (ns["found"], "multistart/clusters")]
    for result, group in pairs:
        path = group if "/" in group or group in ("scan", "multistart") else \
            f"continuation/branches/{group}"
        mine = _without_timing(result.to_xarray(group))
        xr.testing.assert_identical(mine, _without_timing(_open(study, path)))
    assert ns["seeds"].to_xarray("scan/equilibria")["alpha_deg"].attrs["units"] == "deg"


@pytest.mark.slow
def test_labels_are_the_clis_and_seed_index_points_at_the_seed(example):
    ns, api_file, study = example
    seeds, branches = ns["seeds"], ns["branches"]
    with h5py.File(study, "r") as f:
        file_labels = sorted(f["continuation/branches"])
        eq_labels = [s.decode() for s in f["scan/equilibria/label"][()]]
        seed_of = {k: int(g.attrs["seed_index"]) for k, g in f["continuation/branches"].items()}
    assert sorted(branches.labels) == file_labels
    assert seeds.labels == eq_labels and sorted(seeds.labels)[0] == "A"
    for b in branches:
        assert eq_labels[b.seed_index] == b.label.rstrip("'") == eq_labels[seed_of[b.label]]
    A = branches["A"]
    row = seeds.labels.index("A")
    np.testing.assert_array_equal(seeds.table()["alpha_deg"][row], np.rad2deg(seeds.equilibria["y"][row, 0]))
    assert A.seed_index == row
    assert eqscan.read_result(api_file).groups()[:1] == ["continuation"]


