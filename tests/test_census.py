"""Branch census: connectivity on a manufactured problem with a known fold; a small F-16 census."""

import dataclasses

import eqscan  # noqa: F401  (float64)
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan.continuation.arclength import continue_branch
from eqscan.continuation.branch import EndStatus
from eqscan.continuation.census import CensusBranch, census_connectivity
from eqscan.continuation.settings import ContinuationSettings
from eqscan.io.census_file import read_census, write_census
from eqscan.plot.census import plot_census

# f(x, λ) = ((x0² + λ − 1)(x0 − 3), x1 − x0). At λ* = 0 the equilibria are x0 = −1, 1, 3.
# −1 and 1 lie on the parabola x0² = 1 − λ, joined by its fold at λ = 1 (x0 = 0); x0 = 3 is
# the line of its own, the only branch that reaches the upper bound λ = 2 (the stand-in for
# C_W = 0, "zero gravity").
EQUILIBRIA = np.array([[-1.0, -1.0], [1.0, 1.0], [3.0, 3.0]])
LAM_MAX = 2.0


def _f(x, lam):
    return jnp.stack([(x[0] ** 2 + lam - 1.0) * (x[0] - 3.0), x[1] - x[0]])


def _both_ways(x0):
    s = ContinuationSettings(ds=0.05, ds_max=0.1, lam_min=-1.0, lam_max=LAM_MAX, max_steps=200)
    fwd = continue_branch(_f, x0, 0.0, s)
    back = continue_branch(_f, x0, 0.0, dataclasses.replace(s, direction=-1)).reversed()
    n = len(back)
    lam = np.concatenate([back.lam, fwd.lam[1:]])
    x = np.concatenate([back.x, fwd.x[1:]])
    folds = tuple(("fold", p.index + 0.5, float(p.lam), np.nan) for p in back.special_of("fold"))
    folds += tuple(("fold", p.index + n - 1 + 0.5, float(p.lam), np.nan)
                   for p in fwd.special_of("fold"))
    return lam, x, folds, fwd.end_status == EndStatus.LAM_MAX


@pytest.fixture(scope="module")
def census():
    branches = []
    for k, x0 in enumerate(EQUILIBRIA):
        lam, x, folds, top = _both_ways(x0)
        end = x[np.argmax(lam)] if top else np.zeros(0)
        branches.append(CensusBranch(f"lam@e{k}", k, "lam", lam, x, folds, bool(top), end))
    dist = lambda a, b: np.max(np.abs(a[:, None, :] - b[None, :, :]), axis=-1)
    seeds = np.array([[7.0, 7.0], [3.0, 3.0]])
    return census_connectivity(EQUILIBRIA, branches, 0.0, distance=dist, tol=1e-3,
                               seeds=seeds, seed_distance=lambda a, s: np.max(np.abs(s - a), 1))


def test_connectivity_is_as_constructed(census):
    assert census.component.tolist() == [0, 0, 1] and census.n_components == 2
    pairs = {(int(a), int(b)) for a, b in zip(census.edges["a"], census.edges["b"])}
    assert pairs == {(0, 1), (1, 0)}
    assert np.all(census.edges["n_folds"] == 1)
    for text in census.edges["folds"]:
        assert text.startswith("fold at ") and float(text.split(" at ")[1]) == pytest.approx(1.0, abs=1e-8)
    # every crossing of λ* = 0 is one of the three equilibria; each branch crosses at its own
    assert np.all(census.crossings["equilibrium"] >= 0)
    for i, b in enumerate(census.branches):
        assert b.equilibrium in census.crossings["equilibrium"][census.crossings["branch"] == i]


def test_only_the_line_reaches_the_bound_and_matches_its_seed(census):
    assert census.zero_gravity.tolist() == [False, False, True]
    assert census.zero_seed.tolist() == [-1, -1, 1]


def test_census_file_round_trip_xarray_and_graph(census, tmp_path):
    import h5py
    import xarray as xr
    path = tmp_path / "census.h5"
    with h5py.File(path, "w") as f:
        write_census(f, census, ("x0", "x1"), ("1", "1"), attrs={"parameter": "lam"})
    c = read_census(path)
    assert c["equilibria"]["component"].tolist() == [0, 0, 1]
    assert c["attrs"]["n_components"] == 2 and c["attrs"]["n_branches"] == 3
    assert [str(s) for s in c["edges"]["folds"]] == list(census.edges["folds"])
    assert len(c["points"]["value"]) == sum(len(b.value) for b in census.branches)
    ds = xr.open_dataset(path, group="census/edges", engine="h5netcdf")
    assert ds["a"].dims == ("row",) and ds.sizes["row"] == 2
    png = plot_census(path, tmp_path / "census.png")
    assert png.stat().st_size > 5000
    from eqscan.info import _census
    text = "\n".join(_census(path))
    assert "2 component(s)" in text and "m0 -> m1 along lam: fold at 1" in text


# ------------------------------------------------------------------ the F-16 (slow)
SMALL_TOML = """
stages = ["multistart"]
[multistart]
chunk_size = 200
[multistart.grid]
v_range_ft_s = [180.0, 330.0]
v_count = 2
alpha_range_deg = [20.0, 50.0]
alpha_count = 3
beta_range_deg = [-15.0, 15.0]
beta_count = 2
omega_range_rad_s = [0.0, 0.8]
omega_count = 2
theta_range_deg = [-50.0, 15.0]
theta_count = 2
phi_range_deg = [-150.0, 90.0]
phi_count = 5
"""


@pytest.mark.slow
def test_f16_census_every_equilibrium_on_its_own_branches_and_edges_both_ways(tmp_path, capsys):
    from eqscan.cli import main
    from eqscan.info import summary
    cfg = tmp_path / "census.toml"
    cfg.write_text(SMALL_TOML)
    out = tmp_path / "census.h5"
    assert main(["census", str(cfg), "-o", str(out), "-q"]) == 0
    c = read_census(out)
    cr, br, eqs = c["crossings"], c["branches"], c["equilibria"]
    k = len(eqs["component"])
    assert k >= 2 and len(br["label"]) == 2 * k
    for i in range(2 * k):      # each branch crosses T* at its own, refined, equilibrium
        home = (cr["branch"] == i) & (cr["equilibrium"] == br["equilibrium"][i])
        assert home.any() and np.all(cr["refined"][home]) and np.all(cr["distance"][home] <= 1e-4)
    matched = cr["equilibrium"] >= 0
    assert np.all(cr["distance"][matched] <= c["attrs"]["tol"])
    e = c["edges"]
    pairs = {(int(a), int(b), str(p)) for a, b, p in zip(e["a"], e["b"], e["parameter"])}
    assert all((b, a, p) in pairs for a, b, p in pairs)       # one curve, seen from both ends
    for a, b, _ in pairs:
        assert eqs["component"][a] == eqs["component"][b]
    zg = br["equilibrium"][br["zero_gravity"].astype(bool)]
    assert np.all(eqs["zero_gravity"][zg] == 1)
    assert "branch census at T* = 17.79 kN" in summary(out)
    assert (tmp_path / "census_figures" / "census_graph.png").stat().st_size > 5000


def test_census_command_rejects_bad_input_before_any_work(tmp_path, capsys):
    from eqscan.cli import main
    cfg = tmp_path / "c.toml"
    cfg.write_text("[controls]\nde_deg = [-5.0, 0.0]\n")
    assert main(["census", str(cfg), "-o", str(tmp_path / "o.h5")]) == 2
    assert "controls: the census is at one control setting" in capsys.readouterr().err
    not_ms = tmp_path / "x.h5"
    not_ms.write_text("no")
    assert main(["census", str(cfg), "--multistart", str(not_ms), "-o", str(tmp_path / "o.h5")]) == 2
    assert "not an HDF5 file" in capsys.readouterr().err
