"""The F-16 atlas end to end (slow): ``eqscan atlas`` on two rudder settings writes /atlas,
the API's Atlas.to_xarray() is that group, every equilibrium is one of the complete model,
every fold is real (equilibria on one side of it, none on the other), and an atlas of one
case is the plain multistart."""

import dataclasses

import numpy as np
import pytest

import eqscan
from eqscan.atlas.f16 import TRACK_POOL, F16Case, tracking_system
from eqscan.cli import main
from eqscan.multistart.run import MultistartSettings, _wrapped_distance
from eqscan.solve.batched import solve_batch

pytestmark = pytest.mark.slow

TINY = """stages = ["multistart"]
[multistart]
thrust_fraction = 0.2
chunk_size = 256
[multistart.grid]
kind = "sobol"
n_sobol = 256
[atlas]
multistart_stride = 1
{dims}
"""
TRACK = dataclasses.replace(MultistartSettings().solve, pool_size=TRACK_POOL)  # the atlas'
DR = '[[atlas.dimensions]]\nkey = "controls.dr_deg"\nvalues = [-1.0, 1.0]\n'


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("atlas")
    (d / "tiny.toml").write_text(TINY.format(dims=DR))
    assert main(["atlas", str(d / "tiny.toml"), "-o", str(d / "tiny.h5"), "-q"]) == 0
    return d


def test_cli_file_equals_api_atlas(tiny):
    xr = pytest.importorskip("xarray")
    model = eqscan.load_model(tiny / "tiny.toml")
    atlas = eqscan.atlas_equilibria(model)
    with xr.open_dataset(tiny / "tiny.h5", group="atlas", engine="h5netcdf") as ds:
        xr.testing.assert_identical(atlas.to_xarray(), ds.load())
        assert list(ds.dr_deg.values) == [-1.0, 1.0] and ds.dr_deg.attrs["units"] == "deg"
        ok = ds.present.values > 0
        assert np.all(ds.residual_rhs.values[ok] < 1e-8)
    assert (tiny / "tiny_figures" / "atlas_counts.png").stat().st_size > 0


def _equilibria_near(aero, x, dr_deg, radius=0.5):
    """Distinct equilibria within ``radius`` (X / X_SCALE) of x at δr, from 64 starts near x."""
    system = tracking_system(aero, F16Case(eqscan.Aircraft(), np.array([0.0, 0.0, dr_deg]),
                                           MultistartSettings()))
    x0 = x + np.random.default_rng(0).normal(size=(64, 8)) * system.x_scale * 0.05
    r = solve_batch(system.residual, x0, system.args, in_range=system.in_range,
                    settings=TRACK, x_scale=system.x_scale)
    y = system.canonical(r.x[r.status == 0])
    y = y[_wrapped_distance(system, y, x) < radius] if len(y) else y
    distinct = []
    for z in y:
        if not any(np.max(np.abs((z - u) / system.x_scale)) < 1e-5 for u in distinct):
            distinct.append(z)
    return len(distinct)


def test_every_fold_is_real(tiny, aero):
    """Independent of the continuation: Newton near each located fold finds two equilibria a
    little on one side of it and none on the other."""
    a = eqscan.read_result(tiny / "tiny.h5").atlas()
    f = a["groups"]["folds"]["arrays"]
    names = ("v", "alpha_rad", "beta_rad", "p_hat", "q_hat", "r_hat", "theta_rad", "phi_rad")
    assert len(f["value"]) > 0
    for k in range(0, len(f["value"]), 2):
        x = np.array([f[n][k] for n in names])
        counts = sorted(_equilibria_near(aero, x, f["value"][k] + d) for d in (-0.02, 0.02))
        assert counts == [0, 2], (f["value"][k], counts)


def test_one_case_atlas_is_the_plain_multistart(tiny):
    model = eqscan.load_model(tiny / "tiny.toml")
    one = eqscan.atlas_equilibria(model, eqscan.AtlasSettings())
    plain = eqscan.multistart_equilibria(model)
    np.testing.assert_array_equal(one.equilibria()["x"], plain.clusters["x"])
    np.testing.assert_array_equal(one.equilibria()["stable"], plain.clusters["stable"])
    assert one.counts["n_equilibria"] == plain.n_equilibria
