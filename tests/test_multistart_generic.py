"""Start generation and clustering of the multistart (model-independent parts)."""

import math

import eqscan  # noqa: F401  (float64)
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._settings import ConfigError
from eqscan.multistart.cluster import cluster_states, is_symmetric
from eqscan.multistart.starts import (MultistartGrid, StartChunks, grid_starts,
                                      omega_vertical_rates, sobol_starts)

BOX = {"a": (0.0, 1.0, 3), "b": (-2.0, 2.0, 5), "c": (10.0, 20.0, 2)}


# --------------------------------------------------------------------------- starts
def test_grid_has_every_combination_in_order():
    g = grid_starts(BOX)
    assert g.shape == (30, 3)
    for j, (lo, hi, m) in enumerate(BOX.values()):
        assert np.array_equal(np.unique(g[:, j]), np.linspace(lo, hi, m))
    assert len({tuple(r) for r in g}) == 30
    assert np.array_equal(g[:2], [[0.0, -2.0, 10.0], [0.0, -2.0, 20.0]])   # last fastest


def test_grid_chunks_reproduce_the_whole_grid():
    chunks = grid_starts(BOX, chunk=7)
    assert isinstance(chunks, StartChunks) and chunks.n_total == 30 and chunks.n_chunks == 5
    pieces = list(chunks)
    assert max(len(p) for p in pieces) == 7
    assert np.array_equal(np.concatenate(pieces), grid_starts(BOX))
    assert np.array_equal(np.concatenate(list(chunks)), np.concatenate(pieces))  # re-iterable
    doubled = chunks.map(lambda p: 2.0 * p)
    assert np.array_equal(np.concatenate(list(doubled)), 2.0 * grid_starts(BOX))


def test_grid_single_point_is_the_midpoint_and_bad_boxes_are_rejected():
    assert np.array_equal(grid_starts({"a": (1.0, 3.0, 1)}), [[2.0]])
    for bad in ({"a": (1.0, 0.0, 3)}, {"a": (0.0, 1.0, 0)}, {"a": (0.0, math.inf, 2)}, {}):
        with pytest.raises(ValueError):
            grid_starts(bad)


def test_sobol_count_range_chunking_and_seed():
    s = sobol_starts(BOX, 1000, seed=5)
    assert s.shape == (1000, 3)
    lo = np.array([v[0] for v in BOX.values()])
    hi = np.array([v[1] for v in BOX.values()])
    assert np.all((s >= lo) & (s <= hi))
    assert np.all(s.min(0) < lo + 0.01 * (hi - lo)) and np.all(s.max(0) > hi - 0.01 * (hi - lo))
    pieces = list(sobol_starts(BOX, 1000, seed=5, chunk=333))
    assert [len(p) for p in pieces] == [333, 333, 333, 1]
    assert np.array_equal(np.concatenate(pieces), s)
    assert np.array_equal(sobol_starts(BOX, 1000, seed=5), s)
    assert not np.allclose(sobol_starts(BOX, 1000, seed=6), s)


def test_multistart_grid_default_is_the_papers_63000_starts():
    g = MultistartGrid()
    assert g.n_starts == 6 * 7 * 5 * 6 * 5 * 10 == 63_000
    r = g.ranges()
    assert tuple(r) == MultistartGrid.NAMES
    assert r["alpha_rad"][:2] == pytest.approx((math.radians(-10.0), math.radians(80.0)))
    starts = g.starts()
    assert starts.shape == (63_000, 6)
    assert np.array_equal(np.concatenate(list(g.starts(chunk=10_000))), starts)
    phi = np.unique(starts[:, 5])
    assert len(phi) == 10 and np.allclose(np.diff(phi), math.radians(36.0))
    assert MultistartGrid(kind="sobol", n_sobol=100).starts().shape == (100, 6)


@pytest.mark.parametrize("bad", [dict(v_range_ft_s=(900.0, 200.0)), dict(alpha_count=0),
                                 dict(beta_range_deg=(-100.0, 30.0)), dict(kind="random"),
                                 dict(omega_range_rad_s=(0.0, math.nan))])
def test_multistart_grid_rejects_bad_values_by_key(bad):
    with pytest.raises(ConfigError, match="multistart." + next(iter(bad))):
        MultistartGrid(**bad)


def test_vertical_rates_are_the_earth_vertical_in_body_axes():
    rng = np.random.default_rng(0)
    w, th, ph = rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)
    p, q, r = omega_vertical_rates(w, th, ph)
    for k in range(50):   # body <- Earth: R_x(phi) R_y(theta) applied to |w| e_z
        ct, st, cp, sp = math.cos(th[k]), math.sin(th[k]), math.cos(ph[k]), math.sin(ph[k])
        ry = np.array([[ct, 0, -st], [0, 1, 0], [st, 0, ct]])
        rx = np.array([[1, 0, 0], [0, cp, sp], [0, -sp, cp]])
        np.testing.assert_allclose([p[k], q[k], r[k]], rx @ ry @ [0, 0, abs(w[k])], atol=1e-14)
    pj = omega_vertical_rates(jnp.asarray(w), jnp.asarray(th), jnp.asarray(ph))
    np.testing.assert_allclose(np.stack(pj), np.stack([p, q, r]), atol=1e-14)


# --------------------------------------------------------------------------- cluster
@pytest.fixture
def noisy_clusters():
    rng = np.random.default_rng(1)
    centres = rng.uniform(-5, 5, (20, 6))
    counts = rng.permutation(np.arange(1, 21)) * 7
    x = np.repeat(centres, counts, axis=0) + 1e-9 * rng.normal(size=(counts.sum(), 6))
    return centres, counts, x, rng


def test_cluster_counts_centres_and_order(noisy_clusters):
    centres, counts, x, _ = noisy_clusters
    labels, found, n = cluster_states(x, 1.0, 1e-6)
    order = np.argsort(-counts, kind="stable")
    assert np.array_equal(n, counts[order])
    np.testing.assert_allclose(found, centres[order], atol=1e-9)
    assert np.array_equal(np.bincount(labels), n)
    assert np.all(np.diff(n) <= 0)


def test_cluster_labels_do_not_depend_on_row_order(noisy_clusters):
    _, _, x, rng = noisy_clusters
    labels, centres, counts = cluster_states(x, 1.0, 1e-6)
    perm = rng.permutation(len(x))
    labels2, centres2, counts2 = cluster_states(x[perm], 1.0, 1e-6)
    assert np.array_equal(labels2, labels[perm]) and np.array_equal(counts2, counts)
    np.testing.assert_allclose(centres2, centres, rtol=0, atol=1e-13)  # sums reordered


def test_cluster_ties_are_ordered_by_centre_and_scale_is_used():
    x = np.array([[2.0, 0.0], [1.0, 5.0], [1.0, 0.0], [2.0, 0.0], [1.0, 5.0], [1.0, 0.0]])
    labels, centres, counts = cluster_states(x, 1.0, 1e-6)
    assert np.array_equal(centres, [[1.0, 0.0], [1.0, 5.0], [2.0, 0.0]])
    assert np.array_equal(labels, [2, 1, 0, 2, 1, 0]) and np.array_equal(counts, [2, 2, 2])
    # with scale 10 in the second coordinate, 5.0 and 0.0 differ by 0.5 scaled units
    _, _, merged = cluster_states(x, np.array([1.0, 10.0]), 0.6)
    assert np.array_equal(merged, [4, 2])


def test_cluster_within_tol_joined_beyond_two_tol_separated():
    tol = 1e-3
    x = np.array([[0.0], [0.9e-3], [1.8e-3], [10.0], [10.0 + 2.1e-3]])
    labels, _, counts = cluster_states(x, 1.0, tol)
    assert labels[0] == labels[1] == labels[2]            # chained within tol
    assert len({labels[0], labels[3], labels[4]}) == 3     # more than 2 tol apart
    assert np.array_equal(counts, [3, 1, 1])


def test_cluster_edge_cases():
    labels, centres, counts = cluster_states(np.zeros((0, 4)), 1.0, 1e-6)
    assert labels.shape == (0,) and centres.shape == (0, 4) and counts.shape == (0,)
    for args in ((np.array([[np.nan, 0.0]]), 1.0, 1e-6), (np.zeros((2, 2)), 1.0, 0.0),
                 (np.zeros((2, 2)), np.array([1.0, -1.0]), 1e-6), (np.zeros(3), 1.0, 1e-6)):
        with pytest.raises(ValueError):
            cluster_states(*args)


def test_is_symmetric_checks_beta_p_r():
    x = np.array([[300.0, 0.6, 1e-12, -1e-13, 0.2, 2e-12],
                  [300.0, 0.6, 0.01, 0.0, 0.2, 0.0],
                  [300.0, 0.6, 0.0, 0.0, 0.2, -0.3]])
    assert list(is_symmetric(x, idx_beta=2, idx_p=3, idx_r=5, tol=1e-9)) == [True, False, False]
