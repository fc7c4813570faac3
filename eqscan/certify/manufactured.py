"""A manufactured problem for the branch and prune, with known zeros (tests, docs).

Label 0: F = (x² + y² − 4, x − y), zeros (±√2, ±√2); label 1: F = (x² − 1, y − x/2),
zeros (±1, ±1/2). :func:`enclosure` is an interval function of the form
:func:`eqscan.certify.prune.make_step` takes; ``narrow`` (data) shrinks every enclosure
about its centre to that fraction of its width — no longer an enclosure, to show that the
certificate's checks can fail.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from eqscan._compile import jit
from eqscan.certify import dual as du
from eqscan.certify.dual import Dual
from eqscan.certify.interval import Interval
from eqscan.certify.prune import Enclosure, make_step

ROOTS = {0: [(math.sqrt(2), math.sqrt(2)), (-math.sqrt(2), -math.sqrt(2))],
         1: [(1.0, 0.5), (-1.0, -0.5)]}


def enclosure(narrow, lo, hi, label) -> Enclosure:
    """F and its interval Jacobian over boxes lo, hi (N, 2), label (N,); narrow: None or a
    factor in (0, 1)."""
    x, y = Dual.variable(lo[:, 0], hi[:, 0], 0, 2), Dual.variable(lo[:, 1], hi[:, 1], 1, 2)
    f0 = du.where(label == 0, du.square(x) + du.square(y) - 4.0, du.square(x) - 1.0)
    f1 = du.where(label == 0, x - y, y - x * 0.5)
    F = Interval(jnp.stack([f0.value.lo, f1.value.lo], -1), jnp.stack([f0.value.hi, f1.value.hi], -1))
    J = Interval(jnp.stack([f0.grad.lo, f1.grad.lo], -2), jnp.stack([f0.grad.hi, f1.grad.hi], -2))
    if narrow is not None:
        F = Interval(F.mid - narrow * F.width / 2, F.mid + narrow * F.width / 2)
    n = F.lo.shape[0]
    return Enclosure(F, J, jnp.zeros(n, bool), jnp.ones(n, bool), jnp.zeros(n, jnp.int32))


STEP = make_step(jit(enclosure))


def tiling():
    """[−3, 3]² in 5 × 5 tiles of 1.2 (no known zero on a tile edge), both labels."""
    e = np.linspace(-3, 3, 6)
    A, B = np.meshgrid(e[:-1], e[:-1], indexing="ij")
    lo = np.stack([A.ravel(), B.ravel()], 1)
    return np.concatenate([lo, lo]), np.concatenate([lo, lo]) + 1.2, np.repeat([0, 1], lo.shape[0])
