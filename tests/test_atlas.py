"""The atlas: a manufactured family with known roots and folds over a 2-D grid, resuming,
one case against the plain multistart, and bad [atlas] input (docs/atlas.md)."""

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._settings import ConfigError
from eqscan.atlas.core import (AtlasFamily, Found, Outcome, PerCaseMultistart, atlas_plan,
                               run_in_memory)
from eqscan.atlas.settings import AtlasSettings, multistart_cases
from eqscan.multistart.completeness import completeness_report, report_numbers
from eqscan.multistart.run import MultistartSettings, System, run_core
from eqscan.solve.batched import BatchSettings

P1 = np.linspace(-0.9, 1.1, 5)      # x1² = p1: two roots for p1 > 0, fold at p1 = 0
P2 = np.linspace(-3.0, 3.0, 5)      # x2³ − 3 x2 = p2: three roots for |p2| < 2, folds at ±2
SOLVE = BatchSettings(method="newton", pool_size=64, tol=1e-12)
MS = MultistartSettings(chunk_size=64, solve=SOLVE, cluster_tol=1e-6)


def _residual(x, p):
    return jnp.stack([x[0] ** 2 - p[0] + 0.1 * (x[1] ** 3 - 3 * x[1] - p[1]) ** 2,
                      x[1] ** 3 - 3 * x[1] - p[1]])


def _exact_roots(p1, p2):
    """Every real root: x2 of the cubic, then x1 = ±√p1 (the first row vanishes with the second)."""
    x2 = [r.real for r in np.roots([1.0, 0.0, -3.0, -p2]) if abs(r.imag) < 1e-9]
    x1 = [np.sqrt(p1), -np.sqrt(p1)] if p1 > 0 else []
    return np.array([(a, b) for a in x1 for b in x2]).reshape(-1, 2)


def _blend(a, b, s):
    return (a[0] + s * (b[0] - a[0]),)


def _family(axes, starts=None, batched=True, in_range=None):
    """The manufactured family; ``batched``: with its cases as one table of data, so the
    tracking Newton solves of a chunk share one solve (else one solve per target case);
    ``in_range``: the model's range (the multistart and the tracking stay inside it)."""
    grid = np.array(np.meshgrid(*axes, indexing="ij")).reshape(len(axes), -1).T
    starts = (np.array(np.meshgrid(np.linspace(-2, 2, 5), np.linspace(-3, 3, 7)))
              .reshape(2, -1).T if starts is None else starts)

    def system_at(j):
        return System(_residual, (jnp.asarray(grid[j]),), np.ones(2), lambda s: s, in_range)

    def multistart_one(j):
        r = run_core(system_at(j), starts, MS)
        return {"x": r["clusters"]["x"], "count": r["clusters"]["count"],
                "completeness": report_numbers(completeness_report(r["per_start"],
                                                                   r["clusters"]))}

    def describe(j, x):
        stable = (x[:, 0] > 0) & (3 * x[:, 1] ** 2 - 3 > 0) if len(x) else np.zeros(0, bool)
        return {"stable": stable, "spin": np.zeros(len(x), bool)}

    def case_system(j):
        return System(_residual, (), np.ones(2), lambda s: s, in_range,
                      case_args=(jnp.asarray(grid),), case=j)

    return AtlasFamily(system_at, _blend, lambda cases: PerCaseMultistart(cases, multistart_one),
                       describe, SOLVE, 1e-6, case_system if batched else None)


SETTINGS = AtlasSettings(multistart_stride=2, track_group=4)   # several chunks per round


@pytest.fixture(scope="module")
def manufactured():
    return run_in_memory(_family((P1, P2)), (P1, P2), SETTINGS)


def test_every_root_at_every_grid_point(manufactured):
    """Multistarts at 9 of 25 cases plus tracking find exactly the exact roots everywhere."""
    a = manufactured
    for i1, p1 in enumerate(P1):
        for i2, p2 in enumerate(P2):
            exact = _exact_roots(p1, p2)
            got = a["x"][i1, i2][a["present"][i1, i2]]
            assert len(got) == len(exact), (p1, p2, got)
            for r in exact:
                assert np.min(np.max(np.abs(got - r), axis=1)) < 1e-9
    assert a["left_pending"] == 0
    # the cases without a multistart got theirs by continuation only
    assert np.all(a["counts"]["n_multistart"][~a["multistarted"]] == 0)
    assert a["counts"]["n_continuation"].sum() > 0


def test_folds_located_between_grid_points(manufactured):
    """Every equilibrium missing at a neighbour ends at a fold located at p1 = 0 or p2 = ±2."""
    a = manufactured
    folds, tracks = a["folds"], a["tracks"]
    assert np.all(tracks["outcome"] != Outcome.UNRESOLVED)
    assert np.any(tracks["outcome"] == Outcome.FOLD)
    exact = np.where(folds["dimension"] == 0, 0.0, np.sign(folds["value"]) * 2.0)
    np.testing.assert_allclose(folds["value"], exact, atol=1e-6)
    assert set(np.round(folds["value"][folds["dimension"] == 1], 6)) == {-2.0, 2.0}
    # each fold lies between the grid points of its edge
    for d, v, i, j in zip(folds["dimension"], folds["value"], folds["src_case"], folds["dst_case"]):
        lo_hi = sorted(((P1, P2)[d][np.unravel_index(c, (5, 5))[d]] for c in (i, j)))
        assert lo_hi[0] < v < lo_hi[1]


def test_centre_multistart_alone_reaches_every_root():
    """With one multistart (the centre) every other root is found by continuation and counted."""
    axes = (P1[2:], P2[1:4])                # p1 > 0, |p2| < 2: six roots everywhere
    a = run_in_memory(_family(axes), axes, AtlasSettings(multistart_stride=0))
    assert np.all(a["counts"]["n_equilibria"] == 6)
    assert a["counts"]["n_multistart"].sum() == 6 and a["multistarted"].sum() == 1
    assert np.all(a["found_by"][a["present"] & ~a["multistarted"][..., None]]
                  != Found.MULTISTART)


def test_one_case_equals_plain_multistart():
    """An atlas of one case is that case's multistart (same states, same order)."""
    axes = (np.array([0.5]), np.array([1.0]))
    fam = _family(axes)
    a = run_in_memory(fam, axes, SETTINGS)
    plain = fam.multistart([0]).compute_block(0)["x"]
    np.testing.assert_array_equal(a["x"][0, 0][a["present"][0, 0]], plain)
    assert a["tracks"]["src_case"].size == 0


def _drive(plan, store: dict, stop_after: int | None = None):
    """Drive a plan with a dict as checkpoint store; raise after ``stop_after`` new chunks."""
    done = 0
    try:
        stage = next(plan)
        while True:
            blocks = []
            for i in range(stage.n_chunks):
                if (stage.name, i) not in store:
                    if stop_after is not None and done == stop_after:
                        raise KeyboardInterrupt
                    store[(stage.name, i)] = stage.compute(i)
                    done += 1
                blocks.append(store[(stage.name, i)])
            stage = plan.send(blocks)
    except StopIteration as end:
        return end.value


def test_resume_equals_uninterrupted(manufactured):
    """Interrupted after k chunks and resumed from the saved chunks: the same atlas."""
    fam, store = _family((P1, P2)), {}
    for k in (3, 7):
        with pytest.raises(KeyboardInterrupt):
            _drive(atlas_plan(fam, (P1, P2), SETTINGS), store, stop_after=k)
    resumed = _drive(atlas_plan(fam, (P1, P2), SETTINGS), store)
    for key in ("x", "present", "found_by", "source_case"):
        np.testing.assert_array_equal(resumed[key], manufactured[key])
    for group in ("tracks", "folds", "counts"):
        for key, value in manufactured[group].items():
            np.testing.assert_array_equal(resumed[group][key], value)


def test_chunking_and_batching_do_not_change_the_atlas(manufactured):
    """One target case per chunk, solved one solve per case, gives the atlas of four
    targets per chunk in one batched solve: the same equilibria in the same order, the
    same tracks and folds."""
    one = run_in_memory(_family((P1, P2), batched=False), (P1, P2),
                        dataclasses.replace(SETTINGS, track_group=1))
    np.testing.assert_array_equal(one["present"], manufactured["present"])
    np.testing.assert_allclose(one["x"], manufactured["x"], rtol=0, atol=1e-12)
    for key in ("found_by", "source_case", "sheet"):
        np.testing.assert_array_equal(one[key], manufactured[key])
    for key, value in manufactured["tracks"].items():
        np.testing.assert_array_equal(one["tracks"][key], value)
    np.testing.assert_allclose(one["folds"]["value"], manufactured["folds"]["value"], atol=1e-9)


def test_a_branch_leaving_the_models_range_is_not_unresolved():
    """With the range x2 < 1.9 the largest root of the cubic (√3 at p2 = 0, 1.97 at
    p2 = 1.5) leaves it between those grid points: those tracks end as 'leaves model
    range', nothing is unresolved, no second multistart runs, and every exact root inside
    the range is found at every grid point."""
    fam = _family((P1, P2), in_range=lambda x: x[1] < 1.9)
    a = run_in_memory(fam, (P1, P2), SETTINGS)
    t = a["tracks"]
    left = t["outcome"] == Outcome.LEFT_RANGE
    assert np.any(left) and not np.any(t["outcome"] == Outcome.UNRESOLVED)
    assert a["multistarted"].sum() == 9
    p2 = lambda c: P2[np.unravel_index(c, (5, 5))[1]]
    assert {(p2(i), p2(j)) for i, j in zip(t["src_case"][left], t["dst_case"][left])} == {
        (0.0, 1.5)}
    for i1, p1 in enumerate(P1):
        for i2, v in enumerate(P2):
            exact = _exact_roots(p1, v)
            exact = exact[exact[:, 1] < 1.9]
            got = a["x"][i1, i2][a["present"][i1, i2]]
            assert len(got) == len(exact), (p1, v, got)


def test_multistart_cases_include_both_ends():
    assert multistart_cases((5, 5), 2) == [0, 2, 4, 10, 12, 14, 20, 22, 24]
    assert multistart_cases((4,), 2) == [0, 2, 3]
    assert multistart_cases((5, 3), 0) == [7]


@pytest.mark.parametrize("tree, key", [
    ({"dimensions": [{"key": "controls.dx_deg", "range": "-1:1:3"}]}, "atlas.dimensions[0].key"),
    ({"dimensions": [{"key": "controls.de_deg", "range": "-1:1"}]}, "atlas.dimensions[0].range"),
    ({"dimensions": [{"key": "controls.de_deg", "values": [1.0, 0.0, 2.0]}]},
     "atlas.dimensions[0].values"),
    ({"dimensions": [{"key": "controls.de_deg", "values": [0.0, 40.0]}]},
     "atlas.dimensions[0].values"),
    ({"dimensions": [{"key": "controls.de_deg", "range": "-1:1:3", "values": [1.0]}]},
     "atlas.dimensions[0].range"),
    ({"multistart_stride": -1}, "atlas.multistart_stride"),
    ({"dimension": []}, "atlas.dimension"),
])
def test_bad_atlas_config_names_the_key(tree, key):
    from eqscan.config.loader import build_config
    from eqscan.config.schema import StudyConfig
    with pytest.raises(ConfigError) as err:
        build_config(StudyConfig, {"atlas": tree}, origin="atlas.toml")
    assert key in str(err.value) and "atlas.toml" in str(err.value)


def _write(atlas, path):
    import h5py
    from eqscan.io.atlas_file import Dimension, write_atlas
    dims = [Dimension("p1", tuple(P1), "1", "p1"), Dimension("p2", tuple(P2), "1", "p2")]
    with h5py.File(path, "w") as f:
        write_atlas(f, atlas, dims)
    return dims


def _datasets(path) -> dict:
    import h5py
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) else None)
    return out


def test_resume_after_an_exception_through_the_checkpoint_store(manufactured, tmp_path):
    """The orchestrator's driver on a real ChunkStore: an exception after k chunks, then
    --resume, gives a file equal dataset by dataset to the uninterrupted run's."""
    from eqscan.atlas_study import drive_plan
    from eqscan.io.checkpoint import ChunkStore

    def failing(plan, k):
        count = [0]

        def wrap(stage):
            def compute(i):
                count[0] += 1
                if count[0] > k:
                    raise RuntimeError("stopped")
                return stage.compute(i)
            return dataclasses.replace(stage, compute=compute)
        stage = plan.send(None)
        while True:
            blocks = yield wrap(stage)
            stage = plan.send(blocks)
    store = ChunkStore(tmp_path / "a.h5.partial", config="manufactured")
    with pytest.raises(RuntimeError, match="stopped"):
        drive_plan(failing(atlas_plan(_family((P1, P2)), (P1, P2), SETTINGS), 12), store,
                   quiet=True)
    resumed = drive_plan(atlas_plan(_family((P1, P2)), (P1, P2), SETTINGS), store, resume=True,
                         quiet=True)
    _write(resumed, tmp_path / "resumed.h5")
    _write(manufactured, tmp_path / "plain.h5")
    a, b = _datasets(tmp_path / "resumed.h5"), _datasets(tmp_path / "plain.h5")
    assert sorted(a) == sorted(b) and len(a) > 30
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_atlas_to_xarray_is_the_files_group(manufactured, tmp_path):
    xr = pytest.importorskip("xarray")
    from eqscan.results import Atlas
    dims = _write(manufactured, tmp_path / "a.h5")
    atlas = Atlas(manufactured, tuple(dims))
    with xr.open_dataset(tmp_path / "a.h5", group="atlas", engine="h5netcdf") as ds:
        xr.testing.assert_identical(atlas.to_xarray(), ds.load())
        assert ds.n_equilibria.sel(p1=P1[-1], p2=0.0).item() == 6
    got = atlas.equilibria(4, 2)["x"]
    assert len(got) == 6


@pytest.mark.parametrize("name, shape, stride", [("atlas", (21, 21), 10),
                                                 ("atlas_small", (3, 3), 1)])
def test_shipped_atlas_configs_load(name, shape, stride):
    """configs/atlas.toml: the paper's case over 21 x 21 (de, dr) at T/T_max = 0.2."""
    from pathlib import Path

    from eqscan.config.loader import load_config
    from eqscan.config.schema import StudyConfig
    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / f"{name}.toml",
                      StudyConfig)
    assert cfg.atlas.shape == shape and cfg.atlas.multistart_stride == stride
    assert [d.key for d in cfg.atlas.dimensions] == ["controls.de_deg", "controls.dr_deg"]
    assert cfg.multistart.thrust_fraction == 0.2


def test_the_multistarts_completeness_reports_are_in_the_file(manufactured, tmp_path):
    """Each multistarted case's completeness report (the same numbers as a plain run of its
    multistart) is in /atlas as ms_<name>; the other cases hold NaN."""
    import h5py
    _write(manufactured, tmp_path / "a.h5")
    fam = _family((P1, P2))
    ran = manufactured["multistarted"].reshape(-1)
    assert 0 < ran.sum() < ran.size
    with h5py.File(tmp_path / "a.h5", "r") as f:
        n_conv = f["atlas/ms_n_converged"][()].reshape(-1)
        gt = f["atlas/ms_good_turing_missing"][()].reshape(-1)
    assert np.all(np.isnan(n_conv[~ran])) and np.all(np.isnan(gt[~ran]))
    for j in np.flatnonzero(ran):
        want = fam.multistart([int(j)]).compute_block(0)["completeness"]
        np.testing.assert_equal([n_conv[j], gt[j]],     # NaN = NaN: no start converged
                                [want["n_converged"], want["good_turing_missing"]])
    assert np.nanmax(n_conv) > 0          # some multistarted case has roots (p1 > 0)


def test_atlas_shard_is_refused_with_the_reason(tmp_path, capsys):
    """eqscan atlas --shard: one error before any work (a round needs the rounds before it)."""
    from eqscan.cli import main
    config = str(Path(__file__).resolve().parents[1] / "configs" / "atlas.toml")
    assert main(["atlas", config, "--shard", "0/2", "-o", str(tmp_path / "a.h5"), "-q"]) == 2
    assert "no static shares" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())
