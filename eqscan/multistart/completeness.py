"""How complete is one multistart? Start outcomes, basins, and the chance of a missed equilibrium.

Treat the converged starts as N draws from the "population" of equilibria, each drawn with
the probability p_k of its basin (the fraction of converged starts that reach it). With
f_1 the number of equilibria reached by exactly one start and f_2 by exactly two:

* **Good–Turing** (Good 1953): the probability that the next converged start reaches an
  equilibrium not yet seen, the *missing mass* M_0 = Σ_{unseen} p_k, is estimated by
  f_1 / N. Its bias is E[f_1/N] − E[M_0] = Σ p_k² (1 − p_k)^(N−1) ≥ 0, at most 1/N; with
  probability ≥ 1 − δ, M_0 ≤ f_1/N + (2√2 + √3) √(ln(3/δ)/N) (McAllester & Schapire 2000).
* **Chao1** (Chao 1984): the number of equilibria never seen is at least about
  f_1² / (2 f_2) (bias-corrected f_1 (f_1 − 1) / 2 when f_2 = 0; Chao 1987, 2005). It is
  a *lower* bound in expectation, nearly unbiased when the unseen basins are about as
  small as the ones seen once.
* **Smallest basin surely seen**: a basin of fraction q of the converged starts is missed
  by all N with probability (1 − q)^N; ``basin_fraction_95`` = 1 − 0.05^(1/N) (≈ 3/N) is
  the smallest q missed with probability at most 5 %.

Assumptions and their limits (docs/multistart.md): the starts are independent draws, but a
grid is deterministic and a Sobol' set is a low-discrepancy sequence, so the formulas are
heuristics for them (a basin that falls between grid points can have p_k > 0 and never be
hit at any N). Only converged starts count: what the local-minimum, max-iteration and
diverged starts would have reached is unknown, so a large ``local_min`` count is itself a
warning. Roots with no basin at all under the solver (reachable only by deflation or
continuation) are invisible to f_1; what deflation and continuation added is therefore
reported beside the estimates, and any addition means the plain estimate was optimistic.
"""

from __future__ import annotations

import numpy as np

from eqscan.solve.status import Status, status_counts


def good_turing_missing_mass(counts, n_draws: int | None = None) -> float:
    """f_1 / N (module docstring); ``counts`` (K,) draws per seen class, N = their sum
    unless given. NaN when N = 0 (no information)."""
    counts = np.asarray(counts, dtype=np.int64)
    n = int(counts.sum()) if n_draws is None else int(n_draws)
    return float(np.count_nonzero(counts == 1)) / n if n > 0 else float("nan")


def chao1_unseen(counts) -> float:
    """Estimated number of classes never seen: f_1² / (2 f_2), or f_1 (f_1 − 1) / 2 when
    f_2 = 0 (module docstring). 0 when no class was seen exactly once."""
    counts = np.asarray(counts, dtype=np.int64)
    f1, f2 = np.count_nonzero(counts == 1), np.count_nonzero(counts == 2)
    if f2 > 0:
        return float(f1 * f1 / (2.0 * f2))
    return float(f1 * (f1 - 1) / 2.0)


def smallest_basin_seen(n_draws: int, miss_probability: float = 0.05) -> float:
    """Basin fraction q with (1 − q)^N = ``miss_probability``; 1 when N = 0."""
    return 1.0 - miss_probability ** (1.0 / n_draws) if n_draws > 0 else 1.0


def completeness_report(per_start: dict, clusters: dict, added: dict | None = None) -> dict:
    """Outcomes of the starts, basin sizes, what other methods added, the estimates above.

    ``per_start["status"]`` (N,) codes of :mod:`eqscan.solve.status`; ``clusters["count"]``
    (K,) basins of the plain starts (clusters found only by another method have count 0
    and are not used by the estimates); ``added`` ``{method: number of new equilibria}``
    (e.g. ``{"deflation": 1, "continuation": 0}``). Returns a flat dict of numbers:
    ``n_starts``, each status count, ``n_converged``, ``n_clusters`` (plain), ``basin_min``,
    ``basin_median``, ``basin_max``, ``f1``, ``f2``, ``good_turing_missing``,
    ``good_turing_bound_95`` (the 95 % upper bound of the missing mass),
    ``chao1_unseen``, ``basin_fraction_95``, ``added_<method>``, ``added_total``, and
    ``basins`` (K,) the plain basin counts, largest first.
    """
    status = np.asarray(per_start["status"])
    counts = np.asarray(clusters["count"], dtype=np.int64)
    basins = np.sort(counts[counts > 0])[::-1]
    n_conv = int(np.count_nonzero(status == Status.CONVERGED))
    out = {"n_starts": int(status.size), **status_counts(status), "n_converged": n_conv,
           "n_clusters": int(basins.size),
           "basin_min": int(basins.min()) if basins.size else 0,
           "basin_median": float(np.median(basins)) if basins.size else 0.0,
           "basin_max": int(basins.max()) if basins.size else 0,
           "f1": int(np.count_nonzero(basins == 1)), "f2": int(np.count_nonzero(basins == 2)),
           "good_turing_missing": good_turing_missing_mass(basins, n_conv),
           "good_turing_bound_95": _mcallester_schapire(basins, n_conv, 0.05),
           "chao1_unseen": chao1_unseen(basins),
           "basin_fraction_95": smallest_basin_seen(n_conv)}
    for method, n in (added or {}).items():
        out[f"added_{method}"] = int(n)
    out["added_total"] = int(sum((added or {}).values()))
    out["basins"] = basins
    return out


def _mcallester_schapire(basins, n: int, delta: float) -> float:
    """Upper bound of the missing mass at confidence 1 − δ, capped at 1 (NaN when N = 0)."""
    if n <= 0:
        return float("nan")
    bound = good_turing_missing_mass(basins, n) + (2 * 2 ** 0.5 + 3 ** 0.5) * np.sqrt(
        np.log(3.0 / delta) / n)
    return float(min(1.0, bound))


def report_numbers(report: dict) -> dict[str, float]:
    """The scalar entries of a :func:`completeness_report` (``basins`` left out), e.g. for
    one row per case of an atlas."""
    return {k: float(v) for k, v in report.items() if np.ndim(v) == 0}
