"""Group converged states into distinct equilibria.

Two states are *the same equilibrium* when ``max_i |x_i - y_i| / scale_i <= tol``
(Chebyshev distance in scaled units). The states are quantised into cubes of side ``tol``
(in scaled units); a cluster is a connected set of occupied cubes that touch (differ by at
most one cube in every coordinate). Hence any two states within ``tol`` of each other
share a cluster, and states in different clusters are more than ``tol`` apart; a cluster
may be wider than ``tol`` only if the states chain across it, which does not happen for
well-separated equilibria solved to a residual far below ``tol``.

Cost: a sort of the N cube indices, then a k-d tree over the K distinct cubes
(K << N when many starts reach the same equilibria), so O(N log N): 1e6 states in 8
coordinates take about 3 s in 50 clusters, 6 s when all are distinct (2-core CPU).
"""

from __future__ import annotations

import numpy as np


def cluster_states(x, scale, tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cluster the rows of ``x`` (N, n); ``scale`` (n,) or scalar, ``tol`` > 0 (scaled units).

    Returns ``labels`` (N,) in 0..K-1, ``centres`` (K, n) (mean state of each cluster) and
    ``counts`` (K,). Clusters are numbered by descending count, ties by the lexicographic
    order of their centres, so the result does not depend on the order of the rows.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"cluster_states: x must have shape (N, n), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("cluster_states: x holds non-finite states (pass converged ones)")
    if not tol > 0:
        raise ValueError(f"cluster_states: tol = {tol!r}: expected a positive number")
    n_pts, n = x.shape
    if n_pts == 0:
        return np.zeros(0, np.int64), np.zeros((0, n)), np.zeros(0, np.int64)
    scale = np.broadcast_to(np.asarray(scale, dtype=float), (n,))
    if not np.all(scale > 0):
        raise ValueError(f"cluster_states: scale = {scale!r}: expected positive numbers")
    q = np.floor(x / scale / tol)
    if np.abs(q).max() >= 2.0**52:
        raise ValueError(f"cluster_states: tol = {tol!r} is too small for states of size "
                         f"{np.abs(x / scale).max():.3g} (scaled)")
    from scipy.sparse import coo_matrix      # here, not at import: 0.3 s of every CLI start
    from scipy.sparse.csgraph import connected_components
    cubes, cube_of = np.unique(q, axis=0, return_inverse=True)
    pairs = _touching(cubes)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(cubes), len(cubes)))
    _, comp_of_cube = connected_components(graph, directed=False)
    return _ordered(x, comp_of_cube[cube_of.ravel()])


def _touching(cubes: np.ndarray) -> np.ndarray:
    """Index pairs (P, 2) of distinct cubes at Chebyshev distance 1."""
    from scipy.spatial import cKDTree
    tree = cKDTree(cubes)
    # a nearest-other-cube query first: far cheaper than all pairs when few cubes touch
    dist, _ = tree.query(cubes, k=2, distance_upper_bound=1.5, p=np.inf, workers=-1)
    near = np.flatnonzero(dist[:, 1] <= 1.0) if len(cubes) > 1 else np.zeros(0, np.int64)
    lists = tree.query_ball_point(cubes[near], r=1.0, p=np.inf, workers=-1)
    src = np.repeat(near, [len(v) for v in lists])
    dst = np.concatenate([np.asarray(v, np.int64) for v in lists]) if len(near) else src
    return np.stack([src, dst], axis=1).astype(np.int64)


def _ordered(x: np.ndarray, raw: np.ndarray):
    """Relabel clusters by descending count, then lexicographic centre."""
    k = raw.max() + 1
    counts = np.bincount(raw, minlength=k)
    centres = np.stack([np.bincount(raw, weights=col, minlength=k) for col in x.T], 1)
    centres /= counts[:, None]
    order = np.lexsort(tuple(centres[:, j] for j in reversed(range(x.shape[1]))) + (-counts,))
    rank = np.empty(k, np.int64)
    rank[order] = np.arange(k)
    return rank[raw], centres[order], counts[order]


def is_symmetric(x, idx_beta: int, idx_p: int, idx_r: int, tol: float) -> np.ndarray:
    """Symmetric (longitudinal) equilibria: ``|beta|, |p|, |r| <= tol`` for each row of
    ``x`` (N, n), in the units of ``x``; returns a boolean array (N,)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    return np.all(np.abs(x[:, [idx_beta, idx_p, idx_r]]) <= tol, axis=1)
