"""Multilinear forms by autodiff and the first Lyapunov coefficient of a Hopf point.

For ``x' = f(x)`` with ``A = f_x(x*)`` the Taylor expansion is
``f(x* + u) = A u + B(u, u)/2 + C(u, u, u)/6 + ...``; ``B`` and ``C`` are nested
forward-mode directional derivatives (real directions), extended to complex vectors by
multilinearity: with ``u = u_r + i u_i``, each argument splits into its real and imaginary
parts and the 2^k real evaluations are summed with weights ``i^(number of imaginary parts)``.

First Lyapunov coefficient (Kuznetsov 2004, *Elements of Applied Bifurcation Theory*, 3rd ed.,
eq. (3.20) and sec. 10.2): with ``A q = i omega q``, ``A^T p = -i omega p``, ``<q, q> = 1``,
``<p, q> = 1`` (``<a, b> = conj(a)^T b``),

    l1 = Re[ <p, C(q, q, conj q)> - 2 <p, B(q, A^{-1} B(q, conj q))>
             + <p, B(conj q, (2 i omega I - A)^{-1} B(q, q))> ] / (2 omega).

``l1 < 0``: supercritical (stable cycles born), ``l1 > 0``: subcritical. In Kuznetsov's
complex coordinate ``x = z q + conj(z q)`` the normal form is ``z' = (beta + i omega) z +
c1 z |z|^2`` and ``l1 = Re c1 / omega``. In Cartesian coordinates, for
``x' = -omega y + f(x, y)``, ``y' = omega x + g(x, y)`` (``|x|^2 = 2 |z|^2``) this is
``l1 = 2 a / omega`` with ``a`` of Guckenheimer & Holmes (1983), eq. (3.4.11)
(``a = Re c1`` of ``r' = beta r + a r^3``); MatCont uses the same normalisation.
"""

from __future__ import annotations

import functools
import itertools

import jax
import jax.numpy as jnp

import eqscan  # noqa: F401  (float64)
from eqscan._compile import jit


def _real_form(g, x, dirs):
    """``d^k g(x + sum t_j d_j) / dt_1 ... dt_k`` at 0 for real directions ``dirs``."""
    if not dirs:
        return g(x)
    inner = functools.partial(_real_form, g, dirs=dirs[1:])
    return jax.jvp(lambda w: inner(w), (x,), (dirs[0],))[1]


def multilinear(g, x, *vectors):
    """The k-linear form ``D^k g(x)[v_1, ..., v_k]`` for complex (or real) ``vectors``."""
    parts = [((jnp.real(v), 1.0), (jnp.imag(v), 1j)) for v in vectors]
    total = 0.0
    for choice in itertools.product(*parts):
        weight = functools.reduce(lambda a, b: a * b, (w for _, w in choice), 1.0 + 0j)
        total = total + weight * _real_form(g, x, tuple(d for d, _ in choice))
    return total


def _hopf_vectors(a, omega_hint):
    """``(q, p, omega)``: eigenvalue pair nearest to ``i omega_hint`` (``omega_hint`` > 0)."""
    ev, vec = jnp.linalg.eig(a)
    k = jnp.argmin(jnp.abs(ev - 1j * omega_hint))
    q = vec[:, k] / jnp.linalg.norm(vec[:, k])
    ev_t, vec_t = jnp.linalg.eig(a.T)
    p = vec_t[:, jnp.argmin(jnp.abs(ev_t - jnp.conj(ev[k])))]
    p = p / jnp.conj(jnp.vdot(p, q))
    return q, p, jnp.abs(ev[k].imag)


@functools.partial(jit, static_argnames=("f",))
def first_lyapunov(f, x, lam, args, omega_hint):
    """``(l1, omega)`` of ``x' = f(x, lam, *args)`` at a Hopf point ``x`` (``lam`` any PyTree).

    ``omega_hint`` > 0 picks the eigenvalue pair (nearest to ``i omega_hint``); Kuznetsov's
    eq. (3.20), see the module docstring.
    """
    def g(y):
        return f(y, lam, *args)

    a = jax.jacfwd(g)(x)
    q, p, omega = _hopf_vectors(a, omega_hint)
    qb = jnp.conj(q)
    eye = jnp.eye(x.shape[0])
    h11 = jnp.linalg.solve(a + 0j, multilinear(g, x, q, qb))
    h20 = jnp.linalg.solve(2j * omega * eye - a, multilinear(g, x, q, q))
    c = (jnp.vdot(p, multilinear(g, x, q, q, qb)) - 2 * jnp.vdot(p, multilinear(g, x, q, h11))
         + jnp.vdot(p, multilinear(g, x, qb, h20)))
    return c.real / (2 * omega), omega
