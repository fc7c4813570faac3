"""Detection and location of folds, Hopf points and branch points between two branch points.

On the interval from point ``a`` (arclength ``s = 0``) to point ``b`` (``s = ds``) the branch
is parametrised by ``s``: ``z(s)`` solves ``f(z) = 0, t_a . (z - z_a) = s``. Test functions:

* fold: ``psi(s) = dlam/ds``, the lam component of the unit tangent oriented along the branch.
  On a regular branch ``det [G_z; t^T]`` keeps its sign while ``dlam/ds`` is proportional to
  ``det f_x`` (Cramer's rule), so a sign change of ``dlam/ds`` is a fold (limit point) with a
  real eigenvalue of ``f_x`` through 0 (Allgower & Georg 1990, sec. 2.1; Kuznetsov 2004, sec. 10.2).
* Hopf: ``psi(s) = Re mu(s)`` for an eigenvalue with ``Im mu > imag_tol`` whose real part
  crosses ``unstable_tol`` between ``a`` and ``b`` (its conjugate crosses with it, so the
  number of unstable eigenvalues changes by 2); the root is ``Re mu = 0``, ``omega = Im mu``;
  with ``hopf_l1`` also the first Lyapunov coefficient ``l1`` of ``x' = f(x, lam)``
  (:func:`eqscan.continuation.lyapunov.first_lyapunov`; meaningful when the eigenvalues are
  those of ``f_x``).
* branch point: ``psi(s) = Re mu(s)`` for a real eigenvalue crossing while ``dlam/ds`` keeps its
  sign; with ``eig_fn`` = eigenvalues of ``f_x`` the branch is then singular there. The
  corrector may hop between the crossing branches near it, so the root of ``psi`` is only an
  estimate, refined by Newton on the extended system of Moore (1980)
  ``G(z) + beta phi = 0, G_z(z)^T phi = 0, phi . phi_0 = 1`` (regular at a simple branch point,
  where ``beta = 0`` and ``phi`` spans the left null space of ``G_z``).
* user point (AUTO's UZ): ``psi(s) = lam(s) - lam_user`` for each value of ``user_lam``; the
  located point is then corrected at exactly ``lam = lam_user``.

Eigenvalues of ``a`` and ``b`` are paired by minimum total distance (Hungarian assignment);
inside the interval the crossing eigenvalue is the one nearest to the linear interpolation
of its end values. Roots are found by the Illinois variant of regula falsi, to ``locate_tol``
in ``s``.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

import eqscan  # noqa: F401  (float64)
from eqscan._compile import jit
from eqscan.continuation.branch import SpecialPoint, StepStatus
from eqscan.continuation.lyapunov import first_lyapunov


def find_root(fun: Callable, lo: tuple, hi: tuple, tol: float, max_iter: int):
    """Root of ``fun(s) -> (value, payload)`` bracketed by ``lo = (s, value, payload)`` and ``hi``.

    Illinois regula falsi (Dowell & Jarratt 1971): superlinear, never leaves the bracket.
    Returns ``(s, payload, converged)``; an unbracketed interval returns ``hi`` unconverged.
    """
    (a, fa, pa), (b, fb, pb) = lo, hi
    if fa == 0:
        return a, pa, True
    if fb == 0 or np.sign(fa) == np.sign(fb):
        return b, pb, fb == 0
    c, pc, side = b, pb, 0
    for _ in range(max_iter):
        c_old, c = c, (a * fb - b * fa) / (fb - fa)
        if not min(a, b) < c < max(a, b):
            c = 0.5 * (a + b)
        fc, pc = fun(c)
        if not np.isfinite(fc):
            return c, pc, False
        if fc == 0 or abs(c - c_old) <= tol or abs(b - a) <= tol:
            return c, pc, True
        if np.sign(fc) == np.sign(fb):
            b, fb, pb = c, fc, pc
            fa, side = (fa / 2 if side == 1 else fa), 1
        else:
            a, fa, pa = c, fc, pc
            fb, side = (fb / 2 if side == -1 else fb), -1
    return c, pc, False


def eigen_crossings(ev_a: np.ndarray, ev_b: np.ndarray, unstable_tol: float, imag_tol: float):
    """Paired eigenvalues ``(mu_a, mu_b)`` whose real parts cross ``unstable_tol``.

    Returns ``(complex_pairs, real_pairs)``: the first holds the member with ``Im > imag_tol``
    of each complex-conjugate pair (a Hopf candidate), the second the real eigenvalues.
    """
    from scipy.optimize import linear_sum_assignment  # here: scipy.optimize takes 0.4 s to import
    rows, cols = linear_sum_assignment(np.abs(ev_a[:, None] - ev_b[None, :]))
    complex_pairs, real_pairs = [], []
    for mu_a, mu_b in zip(ev_a[rows], ev_b[cols]):
        if (mu_a.real > unstable_tol) == (mu_b.real > unstable_tol):
            continue
        if mu_a.imag > imag_tol and mu_b.imag > imag_tol:
            complex_pairs.append((mu_a, mu_b))
        elif abs(mu_a.imag) <= imag_tol and abs(mu_b.imag) <= imag_tol:
            real_pairs.append((mu_a, mu_b))
    return complex_pairs, real_pairs


def _tracked(ev: np.ndarray, mu_a: complex, mu_b: complex, frac: float) -> complex:
    """The eigenvalue of ``ev`` nearest to ``mu_a + frac (mu_b - mu_a)``."""
    return ev[np.argmin(np.abs(ev - (mu_a + frac * (mu_b - mu_a))))]


def _special(kind, index, s, pt, ok, x_scale, detail) -> SpecialPoint:
    located = ok and int(pt.status) == StepStatus.OK
    return SpecialPoint(kind, index, float(pt.z[-1]), pt.z[:-1] * x_scale,
                        "located" if located else "not located", float(pt.residual),
                        {"s": float(s), **detail})


def _locate_fold(solver, solve_at, a, b, ds, index) -> SpecialPoint:
    def psi(s):
        pt = solve_at(s)
        return pt.tangent[-1], pt
    s, pt, ok = find_root(psi, (0.0, a.tangent[-1], a), (ds, b.tangent[-1], b),
                          solver.settings.locate_tol, solver.settings.locate_max_iter)
    return _special("fold", index, s, pt, ok, solver.x_scale, {"t_lam": float(pt.tangent[-1])})


def _locate_crossing(pair, solve_at, a, b, ds, settings):
    """Root of ``Re mu(s)`` for the eigenvalue going from ``pair[0]`` to ``pair[1]``: ``(s, pt, ok, mu)``."""
    mu_a, mu_b = pair

    def psi(s):
        pt = solve_at(s)
        return _tracked(pt.eigenvalues, mu_a, mu_b, s / ds).real, pt
    s, pt, ok = find_root(psi, (0.0, mu_a.real, a), (ds, mu_b.real, b),
                          settings.locate_tol, settings.locate_max_iter)
    return s, pt, ok, _tracked(pt.eigenvalues, mu_a, mu_b, s / ds)


def _locate_hopf(solver, pair, solve_at, a, b, ds, index) -> SpecialPoint:
    s, pt, ok, mu = _locate_crossing(pair, solve_at, a, b, ds, solver.settings)
    detail = {"omega": float(abs(mu.imag)), "re": float(mu.real)}
    if solver.settings.hopf_l1:
        l1, _ = first_lyapunov(solver.f, pt.z[:-1] * solver.x_scale, pt.z[-1], solver.args,
                               abs(mu.imag))
        detail["l1"] = float(l1)
    return _special("hopf", index, s, pt, ok, solver.x_scale, detail)


@functools.partial(jit, static_argnames=("f",))
def _branch_point_newton(f, z0, x_scale, args, tol, max_iter):
    """Newton on ``(G(z) + beta phi, G_z^T phi, phi . phi_0 - 1) = 0`` from ``z0``, ``beta = 0``.

    ``phi_0`` is the left singular vector of ``G_z(z0)`` of the smallest singular value.
    Returns ``(z, beta, ||system||_inf, ||f(z)||_inf)``.
    """
    n = z0.shape[0] - 1

    def g(z):
        return f(z[:-1] * x_scale, z[-1], *args)

    phi0 = jnp.linalg.svd(jax.jacfwd(g)(z0))[0][:, -1]

    def system(w):
        z, phi, beta = w[:n + 1], w[n + 1:-1], w[-1]
        return jnp.concatenate([g(z) + beta * phi, jax.jacfwd(g)(z).T @ phi,
                                jnp.array([phi @ phi0 - 1.0])])

    def cond(state):
        _, r, it = state
        return (jnp.max(jnp.abs(r)) > tol) & jnp.all(jnp.isfinite(r)) & (it < max_iter)

    def body(state):
        w, r, it = state
        w = w - jnp.linalg.solve(jax.jacfwd(system)(w), r)
        return w, system(w), it + 1

    w0 = jnp.concatenate([z0, phi0, jnp.zeros(1)])
    w, r, _ = jax.lax.while_loop(cond, body, (w0, system(w0), 0))
    return w[:n + 1], w[-1], jnp.max(jnp.abs(r)), jnp.max(jnp.abs(g(w[:n + 1])))


def branch_point_guess(pt, a, b, s: float, ds: float) -> np.ndarray:
    """``pt.z`` if finite, else the chord point at ``s`` between ``a`` and ``b`` (scaled space).

    The estimate can land exactly on the branch point, where the corrector's matrix
    ``[G_z; t^T]`` is singular and its solve not finite; Moore's system needs only a nearby start.
    """
    if np.all(np.isfinite(pt.z)):
        return pt.z
    return a.z + (s / ds) * (b.z - a.z) if ds else a.z


def _locate_branch_point(solver, pair, solve_at, a, b, ds, index) -> SpecialPoint:
    """Estimate on the interval, then refine on the extended system; keep it if it stays near."""
    s_cfg = solver.settings
    s, pt, ok, mu = _locate_crossing(pair, solve_at, a, b, ds, s_cfg)
    z0 = branch_point_guess(pt, a, b, s, ds)
    z, beta, sys_res, f_res = jax.device_get(_branch_point_newton(
        solver.f, z0, solver.x_scale, solver.args, s_cfg.newton_tol, s_cfg.newton_max_iter))
    if sys_res <= s_cfg.newton_tol and np.linalg.norm(z - z0) <= ds:
        return SpecialPoint("branch_point", index, float(z[-1]), z[:-1] * solver.x_scale,
                            "located", float(f_res),
                            {"s": float(a.tangent @ (z - a.z)), "beta": float(beta)})
    return _special("branch_point", index, s, pt, False, solver.x_scale,
                    {"eigenvalue": float(mu.real)})


def _locate_user(solver, lam_user, solve_at, a, b, ds, index) -> SpecialPoint:
    """The point at ``lam = lam_user`` between ``a`` and ``b``, corrected at exactly that lam."""
    def gap(s):
        pt = solve_at(s)
        return pt.z[-1] - lam_user, pt
    s, near, ok = find_root(gap, (0.0, a.z[-1] - lam_user, a), (ds, b.z[-1] - lam_user, b),
                            solver.settings.locate_tol, solver.settings.locate_max_iter)
    on = solver.at_lam(near.z, lam_user, a.tangent)
    return _special("user", index, s, on, ok, solver.x_scale, {"target": float(lam_user)})


def scan_interval(solver, a, b, ds: float, index: int) -> list[SpecialPoint]:
    """Special points between consecutive points ``a`` (index ``index``) and ``b``, by arclength.

    ``a`` and ``b`` are solved points (fields ``z``, ``tangent``, ``eigenvalues``, ``residual``,
    ``status``, scaled space) ``ds`` apart; ``solver`` gives ``f``, ``args``, ``x_scale``,
    ``settings`` and ``along(a, known)``, the corrector at arclength ``s`` from ``a``.
    """
    cfg, solve_at = solver.settings, solver.along(a, ((ds, b),))
    found = []
    turned = (a.tangent[-1] > 0) != (b.tangent[-1] > 0)
    if turned and cfg.detect_folds:
        found.append(_locate_fold(solver, solve_at, a, b, ds, index))
    complex_pairs, real_pairs = eigen_crossings(a.eigenvalues, b.eigenvalues,
                                                cfg.unstable_tol, cfg.imag_tol)
    if cfg.detect_hopf:
        found += [_locate_hopf(solver, p, solve_at, a, b, ds, index) for p in complex_pairs]
    if cfg.detect_branch_points:
        # the real eigenvalue through 0 at a fold is the fold itself
        found += [_locate_branch_point(solver, p, solve_at, a, b, ds, index)
                  for p in real_pairs[int(turned):]]
    found += [_locate_user(solver, lam, solve_at, a, b, ds, index) for lam in cfg.user_lam
              if (a.z[-1] - lam) * (b.z[-1] - lam) < 0 or b.z[-1] == lam]
    return sorted(found, key=lambda p: p.detail["s"])
