"""Deflation (Farrell et al. 2015) and the completeness estimates, on problems with known answers."""

import eqscan  # noqa: F401  (float64)
from eqscan._compile import jit
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._settings import ConfigError
from eqscan.multistart.completeness import (chao1_unseen, completeness_report,
                                            good_turing_missing_mass, smallest_basin_seen)
from eqscan.multistart.deflation import (DeflationSettings, deflated_system, deflation_factor,
                                         deflation_restarts)
from eqscan.multistart.run import MultistartSettings, System, run_core
from eqscan.solve.batched import BatchSettings
from eqscan.solve.status import Status

# f(x) = (u² − 1/4)(u² + δ), u = x − 3/2: roots x = 1 and x = 2; |f| has a local minimum
# at x = 3/2 (f = −δ/4). Starts on [−0.5, 1.7] reach x = 1 or stall at 3/2, never x = 2.
DELTA = 0.05
ROOTS = np.array([[1.0], [2.0]])
STARTS = np.linspace(-0.5, 1.7, 23)[:, None]
SETTINGS = MultistartSettings(solve=BatchSettings(pool_size=64, tol=1e-12), chunk_size=64,
                              cluster_tol=1e-6)


def _f(x, delta):
    u = x[0] - 1.5
    return jnp.stack([(u * u - 0.25) * (u * u + delta)])


def _system(periodic=()):
    return System(_f, (jnp.float64(DELTA),), np.ones(1), lambda s: np.asarray(s),
                  lambda x: jnp.all(jnp.abs(x) <= 10.0), periodic=periodic)


@pytest.fixture(scope="module")
def plain():
    return run_core(_system(), STARTS, SETTINGS)


@pytest.fixture(scope="module")
def deflated(plain):
    return deflation_restarts(_system(), plain["per_start"], plain["clusters"],
                              DeflationSettings(enabled=True), solve=SETTINGS.solve,
                              cluster_tol=SETTINGS.cluster_tol)


def test_plain_starts_miss_the_small_basin_root(plain):
    assert np.allclose(plain["clusters"]["x"], ROOTS[:1], atol=1e-10)
    assert plain["status_counts"]["local_minimum_of_residual"] > 0


def test_deflation_finds_the_missed_root_and_it_is_a_true_root(deflated, plain):
    assert deflated["x"].shape == (1, 1)
    assert deflated["x"][0, 0] == pytest.approx(2.0, abs=1e-10)
    f = np.asarray(_f(jnp.asarray(deflated["x"][0]), DELTA))
    assert np.max(np.abs(f)) <= SETTINGS.solve.tol and deflated["residual"][0] <= 1e-12
    assert deflated["found_by"][0] == np.count_nonzero(deflated["found"] == 0) >= 1
    local = np.flatnonzero(plain["per_start"]["status"] == Status.LOCAL_MIN)
    assert np.array_equal(deflated["starts"], local) and deflated["n_restarts"] == local.size


def test_deflation_never_returns_a_known_root(plain):
    every = {"x": ROOTS, "count": np.array([plain["clusters"]["count"][0], 0])}
    again = deflation_restarts(_system(), plain["per_start"], every, DeflationSettings(),
                               solve=SETTINGS.solve, cluster_tol=SETTINGS.cluster_tol)
    assert again["x"].shape == (0, 1) and np.all(again["found"] == -1)
    # every start of the grid, root 1 deflated: whatever converges is root 2, never root 1
    per_start = {"starts": STARTS, "status": np.full(len(STARTS), Status.LOCAL_MIN, np.int8)}
    out = deflation_restarts(_system(), per_start, {"x": ROOTS[:1]}, DeflationSettings(),
                             solve=SETTINGS.solve, cluster_tol=SETTINGS.cluster_tol)
    assert np.allclose(out["x"], ROOTS[1:], atol=1e-10)


def test_deflated_residual_is_the_factor_times_f_with_periodic_chords():
    roots = np.array([[1.0], [2.5]])
    x = np.array([[0.0], [0.3], [1.7], [2.5 + 2 * np.pi + 0.1]])     # 0: where padding sat
    for periodic in ((), (0,)):
        g = deflated_system(_system(periodic), roots, power=3.0, shift=0.5)
        got = np.asarray(jit(jax.vmap(lambda xi: g.residual(xi, *g.args)))(x))[:, 0]
        f = np.asarray(jax.vmap(lambda xi: _f(xi, DELTA))(x))[:, 0]
        M = deflation_factor(x, roots, np.ones(1), periodic, power=3.0, shift=0.5)
        assert np.all(np.isfinite(got)) and np.allclose(got, M * f, rtol=1e-12)
        d = np.abs(x - roots.T) if not periodic else np.abs(2 * np.sin((x - roots.T) / 2))
        assert np.allclose(M, np.prod(d ** -3.0 + 0.5, axis=1), rtol=1e-12)
    # periodic: the image 2π away is deflated like the root itself
    near = deflation_factor([[2.5 + 2 * np.pi + 1e-3]], roots, np.ones(1), (0,))
    assert near[0] > 1e5


def test_sampled_restarts_are_seeded_and_bounded(plain):
    s = DeflationSettings(max_restarts=2, seed=3, rounds=1)
    a = deflation_restarts(_system(), plain["per_start"], plain["clusters"], s,
                           solve=SETTINGS.solve, cluster_tol=SETTINGS.cluster_tol)
    b = deflation_restarts(_system(), plain["per_start"], plain["clusters"], s,
                           solve=SETTINGS.solve, cluster_tol=SETTINGS.cluster_tol)
    assert a["n_restarts"] == 2 and np.array_equal(a["starts"], b["starts"])
    assert set(a["starts"]) <= set(np.flatnonzero(plain["per_start"]["status"] == 2))
    with pytest.raises(ConfigError, match="multistart.deflation.power"):
        DeflationSettings(power=0.5)


# ------------------------------------------------------------------ completeness estimates
def _sample(p, n, seed):
    rng = np.random.default_rng(seed)
    return np.bincount(rng.choice(len(p), n, p=p), minlength=len(p))


def test_good_turing_is_unbiased_to_within_its_known_bias_on_a_known_population():
    # 4 basins of 0.2 and 40 of 0.005; E[f1/N] = Σ p (1−p)^(N−1) exactly
    p, n = np.concatenate([np.full(4, 0.2), np.full(40, 0.005)]), 300
    gt, missing = [], []
    for seed in range(200):
        c = _sample(p, n, seed)
        gt.append(good_turing_missing_mass(c[c > 0]))
        missing.append(p[c == 0].sum())
        rep = completeness_report({"status": np.zeros(n, np.int8)}, {"count": c})
        assert missing[-1] <= rep["good_turing_bound_95"]
    se = np.std(gt) / np.sqrt(len(gt))
    assert abs(np.mean(gt) - np.sum(p * (1 - p) ** (n - 1))) <= 4 * se
    assert abs(np.mean(gt) - np.mean(missing)) <= 1.0 / n + 4 * se
    assert np.mean(missing) == pytest.approx(np.sum(p * (1 - p) ** n), abs=4 * se)


def test_chao1_recovers_the_number_of_equally_likely_classes():
    est = [np.count_nonzero(c) + chao1_unseen(c[c > 0])
           for c in (np.bincount(np.random.default_rng(s).integers(0, 60, 100), minlength=60)
                     for s in range(200))]
    assert np.mean(est) == pytest.approx(60, rel=0.1)


def test_every_class_seen_many_times_means_nothing_missing(deflated, plain):
    rep = completeness_report(plain["per_start"], plain["clusters"],
                              {"deflation": len(deflated["x"])})
    assert rep["f1"] == 0 and rep["good_turing_missing"] == 0.0 and rep["chao1_unseen"] == 0.0
    assert rep["n_converged"] + rep["local_minimum_of_residual"] == rep["n_starts"] == 23
    assert rep["added_deflation"] == rep["added_total"] == 1
    assert rep["basin_fraction_95"] == pytest.approx(smallest_basin_seen(rep["n_converged"]))
    assert (1 - rep["basin_fraction_95"]) ** rep["n_converged"] == pytest.approx(0.05)
    assert chao1_unseen([1, 1, 1, 5]) == 3.0 and chao1_unseen([1, 1, 2, 2]) == 1.0


def test_the_stage_adds_deflated_clusters_flagged_and_writes_the_report(tmp_path):
    import dataclasses

    import h5py
    import xarray as xr

    from eqscan.io.completeness_file import read_completeness
    from eqscan.io.multistart_file import read_multistart, write_multistart
    from eqscan.multistart.augment import augment, note_continuation
    from eqscan.multistart.run import MultistartJob
    s = dataclasses.replace(SETTINGS, deflation=DeflationSettings(enabled=True))
    job = MultistartJob(_system(), STARTS, s)
    out = augment(job, job.run())
    c = out["clusters"]
    assert c["found_by"].tolist() == [0, 1] and c["count"][1] == 0
    assert np.allclose(c["x"], ROOTS, atol=1e-10) and c["representative"][1] == -1
    rep = out["completeness"]
    assert rep["added_deflation"] == 1 and rep["n_clusters"] == 1
    # two refined branch points the clusters missed (the same state) and one found: one added
    check = {"branch_points": {"x": np.array([[2.5], [2.5 + 1e-9], [1.0]]),
                               "refined": np.array([True, True, True]),
                               "found": np.array([False, False, True])}}
    note_continuation(out, check, job.system, s.cluster_tol)
    assert rep["added_continuation"] == 1 and rep["added_total"] == 2
    out.update(controls_deg=np.zeros(3), thrust_N=0.0, T_max_N=1.0, reference_speed_mps=1.0,
               settings=s)
    c.update(stable=np.ones(2, bool), n_unstable=np.zeros(2, np.int64),
             residual_rhs=c["residual"], eig=np.zeros((2, 1), complex),
             eig_per_s=np.zeros((2, 1), complex),
             **{k: np.zeros(2) for k in ("V_mps", "p_radps", "q_radps", "r_radps")})
    path = tmp_path / "ms.h5"
    with h5py.File(path, "w") as f:
        write_multistart(f, out)
    with h5py.File(path, "r") as f:
        back = read_completeness(f)
        assert back["added_deflation"] == 1 and back["basins"].tolist() == [rep["basins"][0]]
        assert f["multistart/deflation"].attrs["n_new"] == 1
    assert read_multistart(path)["clusters"]["found_by"].tolist() == [0, 1]
    ds = xr.open_dataset(path, group="multistart/deflation/restarts", engine="h5netcdf")
    assert ds.sizes["row"] == out["deflation"]["n_restarts"]
    assert sorted(set(ds["found"].values.tolist())) == [-1, 1]
