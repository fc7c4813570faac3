"""Branch switching at simple branch points, from the algebraic bifurcation equation.

At a simple branch point ``z* = (x*, lam*)`` of ``G(z) = f(x, lam) = 0`` (scaled space, see
:mod:`eqscan.continuation.arclength`) the Jacobian ``G_z`` (n, n + 1) has rank n - 1: a
two-dimensional right null space spanned by orthonormal ``phi_1, phi_2`` and a left null
vector ``psi``. Every branch through ``z*`` leaves along ``t = a phi_1 + b phi_2`` with

    psi . G_zz[t, t] = c11 a^2 + 2 c12 a b + c22 b^2 = 0,    c_ij = psi . G_zz[phi_i, phi_j],

the algebraic bifurcation equation (Keller 1977; Allgower & Georg 1990, sec. 8.3; AUTO's and
BifurcationKit's switching at a simple BP). ``C = [[c11, c12], [c12, c22]]`` is indefinite at
a simple (transcritical or pitchfork) branch point; with ``C = Q diag(l_-, l_+) Q^T``,
``l_- < 0 < l_+``, the two solutions on the unit circle are ``Q (sqrt(l_+), +-sqrt(-l_-))``
normalised. The second derivatives are forward-over-forward autodiff directional
derivatives, ``G_zz[u, v] = d/dt d/ds G(z* + s u + t v)``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

import eqscan  # noqa: F401  (float64)
from eqscan._compile import jit


@functools.partial(jit, static_argnames=("f",))
def _bifurcation_coefficients(f, z, x_scale, args):
    """``(phi (2, n + 1), C (2, 2), singular values of G_z)`` at ``z`` (scaled space)."""
    def g(z):
        return f(z[:-1] * x_scale, z[-1], *args)

    u, sv, vt = jnp.linalg.svd(jax.jacfwd(g)(z))
    phi, psi = vt[-2:], u[:, -1]

    def second(a, b):
        return jax.jvp(lambda w: jax.jvp(g, (w,), (a,))[1], (z,), (b,))[1]

    c = jnp.array([[psi @ second(phi[i], phi[j]) for j in range(2)] for i in range(2)])
    return phi, c, sv


@dataclass(frozen=True)
class BranchDirections:
    """The two branch directions at a branch point (unit vectors, scaled space).

    ``simple`` is False when ``C`` is not indefinite (not a simple branch point; then
    ``directions`` is empty). ``rank_gap`` = sigma_{n-1} / sigma_{n-2} of ``G_z``
    (small at a branch point, whose ``G_z`` has rank n - 1).
    """

    directions: np.ndarray   # (2, n + 1) or (0, n + 1)
    coefficients: np.ndarray  # (2, 2) C
    simple: bool
    rank_gap: float


def branch_directions(f, z, x_scale, args=()) -> BranchDirections:
    """Solve the algebraic bifurcation equation at the branch point ``z`` (scaled space)."""
    phi, c, sv = (np.asarray(a) for a in jax.device_get(
        _bifurcation_coefficients(f, jnp.asarray(z), jnp.asarray(x_scale), args)))
    c = 0.5 * (c + c.T)
    sv = np.sort(sv)
    rank_gap = float(sv[0] / sv[1]) if sv.size > 1 and sv[1] > 0 else float(sv[0] == 0)
    lam, q = np.linalg.eigh(c)
    if not lam[0] < 0 < lam[1]:
        return BranchDirections(np.zeros((0, z.size)), c, False, rank_gap)
    ab = q @ np.array([[np.sqrt(lam[1]), np.sqrt(lam[1])], [np.sqrt(-lam[0]), -np.sqrt(-lam[0])]])
    t = (ab / np.linalg.norm(ab, axis=0)).T @ phi
    return BranchDirections(t / np.linalg.norm(t, axis=1, keepdims=True), c, True, rank_gap)


def nearest_direction(directions: np.ndarray, tangent: np.ndarray) -> int:
    """Index of the direction most nearly parallel (either sign) to ``tangent``."""
    t = tangent / np.linalg.norm(tangent)
    return int(np.argmax(np.abs(directions @ t)))
