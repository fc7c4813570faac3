"""A finished multistart, completed: deflation's new equilibria added, the completeness report.

:func:`augment` takes what :meth:`~eqscan.multistart.run.MultistartJob.finish` returned and,
when ``settings.deflation.enabled``, runs :func:`~eqscan.multistart.deflation.deflation_restarts`
on the job's own system and solver settings. New equilibria become rows of the cluster
table after the multistart's own, with ``count`` 0 (no plain start reached them),
``representative`` −1, ``spread`` 0 and ``found_by`` = 1 (0: the multistart); the job's
``describe`` (SI columns, eigenvalues, stability for the aircraft) is then run again on the
whole table. ``result["completeness"]`` is always added
(:func:`~eqscan.multistart.completeness.completeness_report`, deflation's additions counted).
"""

from __future__ import annotations

import time

import numpy as np

from eqscan.multistart.cluster import cluster_states, is_symmetric
from eqscan.multistart.completeness import completeness_report
from eqscan.multistart.deflation import deflation_restarts
from eqscan.multistart.run import _cluster_coords

FOUND_BY = {0: "multistart", 1: "deflation"}


def merged_clusters(system, clusters: dict, added: dict, symmetric_tol: float) -> dict:
    """The cluster table with deflation's roots appended (module docstring); the model's
    descriptive columns (SI, eigenvalues) are dropped, to be recomputed on all rows."""
    k, m = len(clusters["count"]), len(added["x"])
    sym = np.zeros(m, bool)
    if system.symmetric_index is not None and m:
        sym = is_symmetric(np.asarray(added["x"]) / system.x_scale, *system.symmetric_index,
                           symmetric_tol)
    out = {"x": np.concatenate([clusters["x"], added["x"]]),
           "count": np.concatenate([clusters["count"], np.zeros(m, np.int64)]),
           "representative": np.concatenate([clusters["representative"],
                                             np.full(m, -1, np.int64)]),
           "residual": np.concatenate([clusters["residual"], added["residual"]]),
           "spread": np.concatenate([clusters["spread"], np.zeros(m)]),
           "symmetric": np.concatenate([np.asarray(clusters["symmetric"], bool), sym]),
           "found_by": np.concatenate([np.zeros(k, np.int64), np.ones(m, np.int64)])}
    return out


def augment(job, result: dict, k: int = 0) -> dict:
    """``result`` (case ``k`` of ``job``, a :class:`~eqscan.multistart.run.MultistartJob`)
    with deflation (when enabled) and ``completeness`` (module docstring)."""
    s, system = job.settings, job.systems[k]
    added = {}
    if s.deflation.enabled:
        t0 = time.perf_counter()
        d = deflation_restarts(system, result["per_start"], result["clusters"],
                               s.deflation, solve=s.solve, cluster_tol=s.cluster_tol)
        result["clusters"] = merged_clusters(system, result["clusters"], d, s.symmetric_tol)
        if job.describe is not None:
            job.describe(result, k)
        result["deflation"] = d
        result["timing"]["deflation_s"] = time.perf_counter() - t0
        added["deflation"] = len(d["x"])
    result["completeness"] = completeness_report(result["per_start"], result["clusters"], added)
    return result


def note_continuation(result: dict, check: dict | None, system, cluster_tol: float) -> dict:
    """Count in ``result["completeness"]`` the equilibria that the continuation's branches
    hold at this thrust and the multistart (with deflation) missed: the cross-check's
    branch points that the solver refined and no cluster matched, distinct within
    ``cluster_tol`` (``added_continuation``). Returns ``result``."""
    if check is None or "completeness" not in result:
        return result
    p = check["branch_points"]
    missed = np.asarray(p["x"])[np.asarray(p["refined"], bool) & ~np.asarray(p["found"], bool)]
    n = len(cluster_states(*_cluster_coords(system, missed), cluster_tol)[2]) if len(missed) else 0
    rep = result["completeness"]
    rep["added_continuation"] = int(n)
    rep["added_total"] = int(sum(v for k, v in rep.items()
                                 if k.startswith("added_") and k != "added_total"))
    return result
