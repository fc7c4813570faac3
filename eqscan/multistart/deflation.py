"""Deflation: restart failed starts with the known equilibria divided out of the residual.

Farrell, Birkisson & Funke (2015), "Deflation techniques for finding distinct solutions of
nonlinear partial differential equations", SIAM J. Sci. Comput. 37(4), A2026–A2045.
With known roots r_1 … r_R of f, the *deflated* residual is

    g(X) = M(X) f(X),   M(X) = ∏_i ( 1 / ‖X − r_i‖^p + σ ),

(their shifted deflation operator, power p, shift σ). Every root of g is a root of f other
than the r_i: near a simple root r_i, |f| ≥ c ‖X − r_i‖ while M ~ ‖X − r_i‖^(−p), so
|g| ≥ c ‖X − r_i‖^(1−p) stays away from zero for p ≥ 1 (p = 2 by default). The shift σ > 0 keeps M → σ^R (not 0) far from every r_i, so g does not get a
spurious "root at infinity". Distances are taken in scaled unknowns z = X / x_scale; a
2π-periodic unknown enters through the chord 2 sin(ΔX/2) (smooth, ≈ ΔX near 0, and the
same for ΔX and ΔX + 2π), so a root is deflated in every one of its periodic images.

:func:`deflation_restarts` solves g from starts that ended at a local minimum of |f|
(``Status.LOCAL_MIN``), in rounds (the roots found in one round are deflated in the next),
on the same batched solver as the multistart; each candidate is *polished* on the
undeflated f and kept only if it converges there to ``max |f| <= tol`` and is, after
``system.canonical``, farther than ``cluster_tol`` from every known root and from the other
new ones. Known roots are data of the compiled residual (padded to a capacity of 8, 16,
32 … with unit factors), so deflating more roots never recompiles below that capacity.

Limits: a root that is a second representation of a known one which ``canonical`` maps to
it but the chord distance does not (the F-16's Euler-angle twin (θ, φ) ↔ (π − θ, φ + π))
is not deflated; the solver may converge to it, and the polish step then drops it as
known. Deflation changes the basins of the remaining roots, so the number of restarts
that found a new root says nothing about its basin under f.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from eqscan._settings import check_settings, setting
from eqscan.multistart.cluster import cluster_states
from eqscan.solve.batched import BatchSettings, solve_batch
from eqscan.solve.status import Status

_MIN_CAPACITY = 8
_FAR = 1e20     # padding root: d^-p underflows to ~0 (never inf or NaN, whatever x is)


@dataclass(frozen=True)
class DeflationSettings:
    """Settings of :func:`deflation_restarts` (TOML table ``[multistart.deflation]``)."""

    enabled: bool = setting(False, doc="restart the local-minimum starts with the found "
                                       "equilibria deflated (docs/multistart.md)")
    max_restarts: int = setting(512, lo=1, hi=1 << 24,
                                doc="most starts restarted per round (a seeded sample of "
                                    "the local-minimum starts when there are more)")
    rounds: int = setting(2, lo=1, hi=100, doc="rounds; each deflates the roots found before")
    power: float = setting(2.0, lo=1.0, hi=8.0, doc="p of M = prod(1/|X - r|^p + shift)")
    shift: float = setting(1.0, lo=0.0, hi=1e6, doc="shift of M (> 0: no root at infinity)")
    seed: int = setting(0, lo=0, doc="seed of the sample of restarted starts")

    def __post_init__(self):
        check_settings(self, "multistart.deflation.")


def _capacity(n_roots: int) -> int:
    cap = _MIN_CAPACITY
    while cap < n_roots:
        cap *= 2
    return cap


def _scaled_difference(x, root, x_scale, periodic: tuple[int, ...]):
    """(X − r) / x_scale, periodic entries as the chord 2 sin(ΔX / 2) (module docstring)."""
    d = x - root
    if periodic:
        idx = jnp.asarray(periodic)
        d = d.at[idx].set(2.0 * jnp.sin(0.5 * d[idx]))
    return d / x_scale


@functools.lru_cache(maxsize=32)
def _deflated_residual(residual, periodic: tuple[int, ...]):
    """g(X, *args, roots, weights, x_scale, power, shift) of ``residual``, one function
    object per (residual, periodic) so that the batched solver compiles it once (the cache
    holds the residual itself, so its key cannot be reused by another function)."""
    def g(x, *args):
        *base, roots, weights, x_scale, power, shift = args
        def factor(root, w):
            d2 = jnp.sum(_scaled_difference(x, root, x_scale, periodic) ** 2)
            return w * (d2 ** (-0.5 * power) + shift) + (1.0 - w)
        m = jnp.prod(jnp.stack([factor(roots[i], weights[i]) for i in range(roots.shape[0])]))
        return m * residual(x, *base)
    return g


def deflation_factor(x, roots, x_scale, periodic=(), *, power=2.0, shift=1.0) -> np.ndarray:
    """M(X) (module docstring) at the rows of ``x`` (N, n), on the host (for tests and
    reports): ∏_i (‖(X − r_i)/x_scale‖^(−p) + shift), periodic unknowns by their chord."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    d = x[:, None, :] - np.asarray(roots, dtype=float).reshape(1, -1, x.shape[1])
    d[..., list(periodic)] = 2.0 * np.sin(0.5 * d[..., list(periodic)])
    d2 = np.sum((d / np.asarray(x_scale, dtype=float)) ** 2, axis=-1)
    return np.prod(d2 ** (-0.5 * power) + shift, axis=1)


def deflated_system(system, roots, *, power: float = 2.0, shift: float = 1.0):
    """The :class:`~eqscan.multistart.run.System` of g = M f (module docstring), roots
    (R, n) deflated; same unknowns, scales, domain and canonical map as ``system``.

    The roots, their padding weights, x_scale, p and σ are trailing ``args`` (traced), so
    the same compiled lane pool solves it for any roots up to the padded capacity.
    """
    roots = np.asarray(roots, dtype=float).reshape(-1, len(system.x_scale))
    cap = _capacity(len(roots))
    padded = np.full((cap, roots.shape[1]), _FAR)    # unused slots: factor exactly 1, finite
    padded[:len(roots)] = roots
    weights = (np.arange(cap) < len(roots)).astype(float)
    g = _deflated_residual(system.residual, tuple(system.periodic))
    args = (*system.args, jnp.asarray(padded), jnp.asarray(weights),
            jnp.asarray(system.x_scale, dtype=float), jnp.float64(power), jnp.float64(shift))
    return dataclasses.replace(system, residual=g, args=args)


def _distance_to(system, x, known) -> np.ndarray:
    """Chebyshev distance in X / x_scale (periodic wrapped) of each row of x to ``known``."""
    from eqscan.multistart.run import _wrapped_distance   # run imports this module's settings
    if len(known) == 0:
        return np.full(len(x), np.inf)
    return _wrapped_distance(system, np.asarray(x)[:, None, :],
                             np.asarray(known)[None, :, :]).min(axis=1)


def _solve(system, x0, solve: BatchSettings):
    return solve_batch(system.residual, x0, system.args, settings=solve,
                       in_range=system.in_range, x_scale=system.x_scale)


def _restart_sample(per_start: dict, settings: DeflationSettings) -> np.ndarray:
    """Indices of the LOCAL_MIN starts to restart (a seeded sample when too many), sorted."""
    idx = np.flatnonzero(np.asarray(per_start["status"]) == Status.LOCAL_MIN)
    if len(idx) > settings.max_restarts:
        rng = np.random.default_rng(settings.seed)
        idx = np.sort(rng.choice(idx, settings.max_restarts, replace=False))
    return idx


def _new_roots(system, x_polished, known, cluster_tol):
    """Distinct new roots among polished candidates: (label per candidate, −1 = known;
    position of each new root's representative, its first candidate)."""
    x = system.canonical(x_polished) if len(x_polished) else np.zeros((0, len(system.x_scale)))
    fresh = np.flatnonzero(_distance_to(system, x, known) > cluster_tol)
    labels = np.full(len(x), -1, np.int64)
    if not fresh.size:
        return labels, np.zeros(0, np.int64)
    from eqscan.multistart.run import _cluster_coords     # the multistart's own embedding
    raw, _, _ = cluster_states(*_cluster_coords(system, x[fresh]), cluster_tol)
    labels[fresh] = raw
    return labels, np.array([fresh[np.flatnonzero(raw == k)[0]] for k in range(raw.max() + 1)])


def _one_round(system, x0, known, settings, solve, cluster_tol):
    """Deflated solves from x0, polish on f, new distinct roots: (roots (K, n) canonical,
    their max |f| (K,), new root per start (−1: none), deflated status per start)."""
    d = _solve(deflated_system(system, known, power=settings.power, shift=settings.shift),
               x0, solve)
    label = np.full(len(x0), -1, np.int64)
    cand = np.flatnonzero(d.status == Status.CONVERGED)
    if cand.size:
        p = _solve(system, d.x[cand], solve)
        ok = np.flatnonzero((p.status == Status.CONVERGED) & (p.residual_norm <= solve.tol))
        lab, reps = _new_roots(system, p.x[ok], known, cluster_tol)
        label[cand[ok]] = lab
        if reps.size:
            return (system.canonical(p.x[ok[reps]]), p.residual_norm[ok[reps]], label,
                    d.status)
    return np.zeros((0, x0.shape[1])), np.zeros(0), label, d.status


def deflation_restarts(system, per_start: dict, clusters: dict, settings: DeflationSettings,
                       *, solve: BatchSettings = BatchSettings(), cluster_tol: float = 1e-4
                       ) -> dict:
    """New equilibria of ``system`` from deflated restarts of the LOCAL_MIN starts.

    ``per_start``/``clusters`` as :meth:`eqscan.multistart.run.MultistartJob.finish`
    returns them (``per_start["starts"]`` are mapped by ``system.to_unknowns``). Each round
    solves g = M f (:func:`deflated_system`, all roots known so far) from the starts that
    have not yet found a new root, then polishes on f (module docstring). Returns
    ``{"x" (K, n) new roots (canonical), "residual" (K,) max |f| after polishing,
    "found_by" (K,) restarts that reached each, "round" (K,) first round that found it,
    "starts" (M,) indices of the restarted starts, "found" (M,) new root reached (−1: none),
    "status" (M,) deflated-solve status of the last round the start ran,
    "n_local_min" (all LOCAL_MIN starts), "n_restarts" (M,)}``.
    """
    idx = _restart_sample(per_start, settings)
    n = len(system.x_scale)
    known = np.asarray(clusters["x"], dtype=float).reshape(-1, n)
    x0 = system.to_unknowns(np.asarray(per_start["starts"])[idx]) if idx.size else np.zeros((0, n))
    found = np.full(len(idx), -1, np.int64)
    status = np.full(len(idx), -1, np.int8)
    new, residual, rounds = np.zeros((0, n)), np.zeros(0), np.zeros(0, np.int64)
    for r in range(settings.rounds):
        todo = np.flatnonzero(found < 0)
        if not todo.size:
            break
        roots, res, label, st = _one_round(system, x0[todo], np.concatenate([known, new]),
                                           settings, solve, cluster_tol)
        status[todo] = st
        found[todo[label >= 0]] = label[label >= 0] + len(new)
        new, residual = np.concatenate([new, roots]), np.concatenate([residual, res])
        rounds = np.concatenate([rounds, np.full(len(roots), r, np.int64)])
    return {"x": new, "residual": residual,
            "found_by": np.bincount(found[found >= 0], minlength=len(new)).astype(np.int64),
            "round": rounds, "starts": idx.astype(np.int64), "found": found, "status": status,
            "n_local_min": int(np.count_nonzero(np.asarray(per_start["status"])
                                                == Status.LOCAL_MIN)),
            "n_restarts": int(len(idx))}
