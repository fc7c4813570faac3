"""Many multistart cases in one lane pool (eqscan.multistart.cases).

Evidence: a C-case job gives, per case, bitwise the result of that case run alone (a
manufactured family whose roots move with the case parameter, and the F-16 with other
controls, thrust and c.g.); a one-case job is the plain multistart_job; a job with other
case values does not compile again; `eqscan multistart --sweep` stacks the cases along
the sweep's named dimensions in a group that xarray opens and that agrees with the
per-case groups.
"""

import h5py
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan import cli
from eqscan.multistart.cases import Cases, multistart_cases_job
from eqscan.multistart.run import MultistartJob, MultistartSettings, System, multistart_job
from eqscan.multistart.starts import MultistartGrid, grid_starts
from eqscan.solve import batched
from eqscan.solve.batched import BatchSettings

# f(x; c) = (x0² − 1, x1³ − x1, x2 − c x0 x1): roots x0 = ±1, x1 ∈ {−1, 0, 1}, x2 = c x0 x1.
FAMILY = jnp.array([0.5, -1.25, 2.0])
STARTS = grid_starts({"a": (-2.4, 2.2, 5), "b": (-1.9, 2.1, 6), "c": (-2, 2, 4)})
SETTINGS = MultistartSettings(solve=BatchSettings(pool_size=64, tol=1e-12), chunk_size=70,
                              cluster_tol=1e-6, symmetric_tol=1e-8)


def _family(x, c):
    return jnp.stack([x[0] ** 2 - 1.0, x[1] ** 3 - x[1], x[2] - c * x[0] * x[1]])


def _systems(case_args):
    return [System(_family, (), np.ones(3), np.asarray, case_args=case_args, case=k)
            for k in range(case_args[0].shape[0])]


def _assert_same_case(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for part in ("per_start", "clusters"):
        assert a[part].keys() == b[part].keys()
        for key in a[part]:
            np.testing.assert_array_equal(a[part][key], b[part][key], err_msg=f"{part}.{key}")
    assert a["status_counts"] == b["status_counts"]
    assert a["timing"].keys() == b["timing"].keys()


def test_family_in_one_pool_equals_each_case_alone():
    together = MultistartJob(_systems((FAMILY,)), STARTS, SETTINGS).run()
    assert len(together) == 3
    for k, c in enumerate(np.asarray(FAMILY)):
        alone = MultistartJob(_systems((FAMILY[k:k + 1],))[0], STARTS, SETTINGS).run()
        _assert_same_case(together[k], alone)
        roots = np.array([(a, b, c * a * b) for a in (-1.0, 1.0) for b in (-1.0, 0.0, 1.0)])
        found = together[k]["clusters"]["x"]
        assert len(found) == 6
        assert all(np.max(np.abs(found - r), axis=1).min() <= 1e-10 for r in roots)


SMALL = MultistartSettings(
    grid=MultistartGrid(v_range_ft_s=(180.0, 330.0), v_count=2, alpha_range_deg=(20.0, 50.0),
                        alpha_count=3, beta_range_deg=(-15.0, 15.0), beta_count=2,
                        omega_range_rad_s=(0.0, 0.8), omega_count=2,
                        theta_range_deg=(-50.0, 15.0), theta_count=2,
                        phi_range_deg=(-150.0, 90.0), phi_count=5),
    chunk_size=200)
CASES = Cases(np.array([[0.0, 0.0, 0.0], [2.0, -3.0, 5.0], [0.0, 0.0, 0.0]]), [0.2, 0.2, 0.3],
              {"x_cg": [0.35, 0.35, 0.30]})


@pytest.fixture(scope="module")
def f16_cases(aero, aircraft):
    return multistart_cases_job(aero, aircraft, CASES, SMALL).run()


def test_f16_cases_in_one_pool_equal_single_case_runs(f16_cases, aero, aircraft):
    import dataclasses
    for k, result in enumerate(f16_cases):
        plane = dataclasses.replace(aircraft, x_cg=float(CASES.aircraft["x_cg"][k]))
        settings = dataclasses.replace(SMALL, thrust_fraction=float(CASES.thrust_fraction[k]))
        alone = multistart_job(aero, plane, CASES.controls_deg[k], settings).run()
        _assert_same_case(result, alone)
        np.testing.assert_array_equal(result["clusters"]["eig"], alone["clusters"]["eig"])
        assert result["thrust_N"] == pytest.approx(CASES.thrust_fraction[k] * aircraft.T_max_N)
        assert np.all(result["clusters"]["residual_rhs"] <= 1e-9)
    assert len(f16_cases[0]["clusters"]["count"]) > 0
    # other thrust and c.g. move the equilibria: the cases are really different problems
    assert not np.array_equal(f16_cases[0]["per_start"]["x"], f16_cases[2]["per_start"]["x"])


def test_new_case_values_do_not_compile_again(f16_cases, aero, aircraft):
    before = batched._advance._cache_size()
    other = Cases.grid({"de_deg": [-4.0, 1.0], "thrust_fraction": [0.15]}, (1.0, 0.0, -2.0))
    out = multistart_cases_job(aero, aircraft, other, SMALL).run()
    assert [r["settings"].thrust_fraction for r in out] == [0.15, 0.15]
    assert [r["controls_deg"][1] for r in out] == [-4.0, 1.0]
    assert batched._advance._cache_size() == before


def test_cases_are_validated():
    with pytest.raises(ValueError, match="controls_deg"):
        Cases(np.zeros((2, 2)), [0.2, 0.2])
    with pytest.raises(ValueError, match="thrust_fraction"):
        Cases(np.zeros((2, 3)), [0.2, 0.2, 0.2])
    with pytest.raises(ValueError, match="not a numeric Aircraft field"):
        Cases(np.zeros((1, 3)), [0.2], {"wing_colour": [1.0]})
    with pytest.raises(ValueError, match="multiply"):
        Cases(np.zeros((3, 3)), 0.2, dims=(("a", [1, 2]),))
    g = Cases.grid({"x_cg": [0.3, 0.35], "dr_deg": [-5.0, 0.0, 5.0]}, (1.0, 2.0, 0.0), 0.25)
    assert g.shape == (2, 3) and g.size == 6 and g.units == ("cbar", "deg")
    np.testing.assert_array_equal(g.controls_deg[:, 2], [-5, 0, 5, -5, 0, 5])
    np.testing.assert_array_equal(g.aircraft["x_cg"], [0.3] * 3 + [0.35] * 3)


@pytest.mark.slow
def test_multistart_sweep_stacks_cases_along_named_dims(tmp_path):
    xr = pytest.importorskip("xarray")
    cfg = tmp_path / "ms.toml"
    cfg.write_text('[multistart.grid]\nv_count = 2\nalpha_count = 3\nbeta_count = 2\n'
                   'omega_count = 2\ntheta_count = 2\nphi_count = 3\n'
                   '[controls]\nde_deg = [0.0, -2.0]\n')
    out = tmp_path / "ms.h5"
    assert cli.main(["multistart", str(cfg), "-o", str(out), "-q", "--no-figures",
                     "--sweep", "aircraft.x_cg=0.3:0.35:2"]) == 0
    with h5py.File(out, "r") as f:
        assert sorted(f["cases"]) == [f"case{i:04d}" for i in range(4)]
        per_case = [f[f"cases/case{i:04d}/multistart/clusters/alpha_rad"][()] for i in range(4)]
    ds = xr.open_dataset(out, group="multistart_cases", engine="h5netcdf")
    assert ds["n_equilibria"].dims == ("sw_aircraft_x_cg", "control")
    np.testing.assert_array_equal(ds["sw_aircraft_x_cg"], [0.3, 0.35])
    np.testing.assert_array_equal(ds["de_deg"].values, [[0.0, -2.0], [0.0, -2.0]])
    for i, alpha in enumerate(per_case):
        cell = ds["alpha_rad"].values.reshape(4, -1)[i]
        assert ds["n_equilibria"].values.reshape(4)[i] == len(alpha)
        np.testing.assert_array_equal(cell[:len(alpha)], alpha)
        assert np.all(np.isnan(cell[len(alpha):]))
    assert ds["eig_real"].dims == ("sw_aircraft_x_cg", "control", "equilibrium", "mode")
    ds.close()
