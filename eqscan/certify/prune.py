"""Branch and prune for F(x) = 0, x ∈ ℝ², over boxes: exclusion, Krawczyk uniqueness, bisection.

The core takes *any* interval function ``fn(lo, hi, label) -> Enclosure`` over a batch of
boxes (N, 2) with an integer label per box (the F-16 problem uses it for the root p₁/p₂)
and decides each box:

* **excluded** when 0 ∉ F_i(X) for some i, with F(X) the natural enclosure intersected
  with the mean-value form F(c) + J(X)(X − c) where F is C¹ on X; or when the function is
  provably undefined on X (``empty``: e.g. no real root of the quadratic);
* **Krawczyk** (where F is C¹ on X): with c = mid X, Y = mid(J(X))⁻¹,
  K(X) = c − Y F(c) + (I − Y J(X))(X − c). K ∩ X = ∅ proves X holds no zero; K ⊂ int X
  proves X holds exactly one, and it lies in K ∩ X (Krawczyk 1969, Moore 1977);
* otherwise the box is cut in two across its wider side, down to ``min_width``
  (``min_width_flagged`` for a box whose function reports a reason bit: a formula may fail
  there, bisecting further buys little); smaller boxes are reported **undecided** with the
  function's reason bits.

Every interval operation is outward (:mod:`eqscan.certify.interval`), so the statements
hold for the exact F whose enclosures ``fn`` returns. The host loop (:func:`branch_and_prune`)
runs generations of boxes through one jitted step in fixed-size chunks (one compilation).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._compile import jit
from eqscan._settings import check_settings, setting
from eqscan.certify import interval as iv
from eqscan.certify.interval import Interval

EXCLUDED_NO_DOMAIN = 1   # the function is undefined on the whole box (e.g. Δ < 0)
EXCLUDED_F0 = 2          # 0 ∉ F_0(X)
EXCLUDED_F1 = 3          # 0 ∉ F_1(X)
EXCLUDED_KRAWCZYK = 4    # K(X) ∩ X = ∅
UNIQUE = 5               # K(X) ⊂ int X: exactly one zero
UNDECIDED = 6            # none of the above at the minimal size (or past the box budget)
_SPLIT = 0               # internal: bisect further
STATUS_MEANINGS = {EXCLUDED_NO_DOMAIN: "excluded_no_domain", EXCLUDED_F0: "excluded_f0",
                   EXCLUDED_F1: "excluded_f1", EXCLUDED_KRAWCZYK: "excluded_krawczyk",
                   UNIQUE: "unique", UNDECIDED: "undecided"}
REASON_BUDGET = 1 << 30  # reason bit set by the host loop when max_boxes stopped the bisection


class Enclosure(NamedTuple):
    """What an interval function returns for N boxes.

    F: Interval (N, 2) ⊇ F(X); J: Interval (N, 2, 2) ⊇ ∂F_i/∂x_j over X (used only where
    ``smooth``); empty: (N,) bool, F provably undefined on all of X; smooth: (N,) bool, F is
    defined and C¹ on all of X; reason: (N,) int32 bits of the problem (reported).
    """

    F: Interval
    J: Interval
    empty: jax.Array
    smooth: jax.Array
    reason: jax.Array


@dataclasses.dataclass(frozen=True)
class PruneSettings:
    """Bisection limits of the branch and prune."""

    min_width: float = setting(1.0 / 64, lo=1e-12, doc="boxes this narrow (both sides, in "
                               "the unknowns' units) are not bisected further")
    min_width_flagged: float = setting(1.0 / 8, lo=1e-12, doc="boxes with a reason bit "
                                       "(a formula may fail there) are not bisected below "
                                       "this width (the larger of the two applies)")
    max_boxes: int = setting(2_000_000, lo=1, doc="stop bisecting past this many live boxes")
    chunk: int = setting(512, lo=1, hi=1 << 20, doc="boxes per compiled call")

    def __post_init__(self):
        check_settings(self, "certify.prune.")


def _matvec(Y, x: Interval) -> Interval:
    """Y (N, 2, 2) point matrix times an interval vector (N, 2)."""
    return Interval.point(Y[..., 0]) * x[:, None, 0] + Interval.point(Y[..., 1]) * x[:, None, 1]


def _inverse_mid(J: Interval):
    """Y = mid(J)⁻¹ (closed form), zeros where singular or non-finite (no claim then)."""
    m = J.mid
    det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
    adj = jnp.stack([jnp.stack([m[:, 1, 1], -m[:, 0, 1]], -1),
                     jnp.stack([-m[:, 1, 0], m[:, 0, 0]], -1)], -2)
    Y = adj / det[:, None, None]
    ok = jnp.isfinite(Y).all((-2, -1)) & (det != 0)
    return jnp.where(ok[:, None, None], Y, 0.0), ok


def krawczyk(enc: Enclosure, at_c: Enclosure, X: Interval):
    """(K (N, 2), mean-value enclosure of F (N, 2), whether K is usable)."""
    c = Interval.point(X.mid)
    dX = X - c
    Y, ok = _inverse_mid(enc.J)
    YJ = [_matvec(Y, enc.J[:, :, j]) for j in range(2)]          # columns of Y·J
    eye = jnp.eye(2)
    K = c - _matvec(Y, at_c.F)
    for j in range(2):
        K = K + (Interval.point(eye[:, j]) - YJ[j]) * dX[:, None, j]
    mvf = at_c.F
    for j in range(2):
        mvf = mvf + enc.J[:, :, j] * dX[:, None, j]
    usable = enc.smooth & at_c.smooth & ok
    return K, mvf, usable


def decide(enc: Enclosure, at_c: Enclosure, X: Interval):
    """Status per box (one of the codes above, or _SPLIT) and the Krawczyk box K."""
    K, mvf, usable = krawczyk(enc, at_c, X)
    F = iv.where(usable[:, None], iv.intersect(enc.F, mvf), enc.F)
    excl0, excl1 = ~F[:, 0].contains_zero(), ~F[:, 1].contains_zero()
    k_empty = jnp.any((K.hi < X.lo) | (K.lo > X.hi), axis=-1) & usable
    k_inside = jnp.all((K.lo > X.lo) & (K.hi < X.hi), axis=-1) & usable
    status = jnp.select([enc.empty, excl0, excl1, k_empty, k_inside],
                        [EXCLUDED_NO_DOMAIN, EXCLUDED_F0, EXCLUDED_F1, EXCLUDED_KRAWCZYK, UNIQUE],
                        _SPLIT)
    return status.astype(jnp.int32), K


def make_step(fn: Callable[..., Enclosure]):
    """The step ``(lo, hi, label, data) -> (status, reason, K_lo, K_hi)`` of the interval
    function ``fn(data, lo, hi, label) -> Enclosure`` (data: any PyTree, e.g. the fitted
    model). ``fn`` should be jitted itself (or made of jitted stages): boxes and their
    centres go through it in one call, the decision is a second compiled call. Kept apart,
    XLA compiles each much faster than one program holding both.
    """
    def step(lo, hi, label, data):
        mid = 0.5 * lo + 0.5 * hi
        both = fn(data, jnp.concatenate([lo, mid]), jnp.concatenate([hi, mid]),
                  jnp.concatenate([label, label]))
        return _decide_both(both, lo, hi)
    return step


@jit
def _decide_both(both: Enclosure, lo, hi):
    n = lo.shape[0]
    enc, at_c = (jax.tree_util.tree_map(lambda a: a[s], both)
                 for s in (slice(0, n), slice(n, 2 * n)))
    status, K = decide(enc, at_c, Interval(lo, hi))
    return status, enc.reason, K.lo, K.hi


@dataclasses.dataclass(frozen=True)
class PruneResult:
    """Every final box: lo, hi (M, 2), label, status, reason (M,), Krawczyk box of the
    unique ones (NaN elsewhere), and the number of generations and evaluations."""

    lo: np.ndarray
    hi: np.ndarray
    label: np.ndarray
    status: np.ndarray
    reason: np.ndarray
    k_lo: np.ndarray
    k_hi: np.ndarray
    generations: int
    n_evaluated: int

    def area(self, status: int, label: int | None = None) -> float:
        sel = self.status == status
        if label is not None:
            sel &= self.label == label
        return float(np.sum(np.prod(self.hi[sel] - self.lo[sel], axis=1)))


def _run_chunks(step, data, lo, hi, label, chunk):
    out = []
    for s in range(0, lo.shape[0], chunk):
        n = min(chunk, lo.shape[0] - s)
        pad = lambda a: np.concatenate([a[s:s + n], np.repeat(a[s:s + 1], chunk - n, axis=0)])
        res = step(pad(lo), pad(hi), pad(label), data)
        out.append([np.asarray(r)[:n] for r in res])
    return [np.concatenate(parts) for parts in zip(*out)]


#: where boxes are cut: slightly off the middle, so that zeros at simple rational points
#: (x = 0, β = 0, …) do not end up on a cut, where no box can hold them in its interior
SPLIT_FRACTION = 0.5 + 1.0 / 257


def _bisect(lo, hi, label):
    """Cut each box across its wider side (the first on ties) at SPLIT_FRACTION."""
    axis = np.argmax(hi - lo, axis=1)
    rows = np.arange(lo.shape[0])
    mid = lo[rows, axis] + SPLIT_FRACTION * (hi[rows, axis] - lo[rows, axis])
    hi_a, lo_b = hi.copy(), lo.copy()
    hi_a[rows, axis] = mid
    lo_b[rows, axis] = mid
    return (np.concatenate([lo, lo_b]), np.concatenate([hi_a, hi]),
            np.concatenate([label, label]))


def branch_and_prune(step, data, lo, hi, label, settings: PruneSettings = PruneSettings(),
                     progress: Callable[[int, int], None] | None = None) -> PruneResult:
    """Decide every box of the initial tiling lo, hi (N, 2), label (N,) and its descendants.

    ``step`` is :func:`make_step` of the interval function, ``data`` its first argument.
    ``progress(generation, live)`` is called once per generation.
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    label = np.asarray(label, np.int32)
    final = {k: [] for k in ("lo", "hi", "label", "status", "reason", "k_lo", "k_hi")}
    gen = n_eval = 0
    while lo.shape[0]:
        gen += 1
        if progress is not None:
            progress(gen, lo.shape[0])
        status, reason, k_lo, k_hi = _run_chunks(step, data, lo, hi, label, settings.chunk)
        n_eval += lo.shape[0]
        limit = np.where(reason != 0, max(settings.min_width, settings.min_width_flagged),
                         settings.min_width)
        small = np.max(hi - lo, axis=1) <= limit
        over = lo.shape[0] * 2 > settings.max_boxes
        split = status == _SPLIT
        status = np.where(split & (small | over), UNDECIDED, status)
        reason = np.where(split & over & ~small, reason | REASON_BUDGET, reason)
        done = status != _SPLIT
        unique = status == UNIQUE
        for key, val in (("lo", lo), ("hi", hi), ("label", label), ("status", status),
                         ("reason", reason), ("k_lo", np.where(unique[:, None], k_lo, np.nan)),
                         ("k_hi", np.where(unique[:, None], k_hi, np.nan))):
            final[key].append(val[done])
        lo, hi, label = _bisect(lo[~done], hi[~done], label[~done])
    cat = {k: np.concatenate(v) if v else np.zeros((0, 2) if k in ("lo", "hi", "k_lo", "k_hi")
                                                     else 0) for k, v in final.items()}
    return PruneResult(cat["lo"], cat["hi"], cat["label"].astype(np.int32),
                       cat["status"].astype(np.uint8), cat["reason"].astype(np.int64),
                       cat["k_lo"], cat["k_hi"], gen, n_eval)
