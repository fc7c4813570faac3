"""Two-parameter continuation of folds (LP) and Hopf points (HB), with their codim-2 points.

Problems are ``x' = f(x, p, *args)`` with ``p = (p1, p2)``. A curve is continued by the
pseudo-arclength core (:func:`continue_branch`) on a standard extended system in the
unknowns ``X`` with ``lam = p2`` (``A = f_x(x, p)``, border vectors ``c, d, w0`` fixed at
the start):

* fold (Moore & Spence 1980): ``X = (x, v, p1)``, ``f = 0``, ``A v = 0``, ``v . v = 1``;
* Hopf (Roose & Hlavacek 1985, in ``kappa = omega^2``): ``X = (x, v, kappa, p1)``,
  ``f = 0``, ``(A^2 + kappa I) v = 0``, ``v . v = 1``, ``d . v = 0`` (``v`` is the unit vector
  of the real two-dimensional eigenspace of ``+-i omega`` orthogonal to ``d``). The system
  stays regular through a Bogdanov–Takens point, where ``kappa`` changes sign and the curve
  goes on as neutral saddles (``kappa < 0``, real pair ``+-sqrt(-kappa)``).

``v . v = 1`` (not ``c . v = 1`` with a fixed ``c``) keeps the systems regular wherever
``v`` turns: ``[A; 2 v^T]`` has full rank because ``v`` spans ``ker A``. ``d`` is the start's
``Im q`` rotated in the eigenspace by a fixed angle (pi/5): in normal forms ``Re q`` is the
Bogdanov–Takens eigenvector, and ``d`` orthogonal to it would let the fold curve
(``kappa = 0``, ``v`` that eigenvector) cross the Hopf system there.

Test functions, evaluated at every point; a sign change between two points is located by
regula falsi along the arclength of the curve (``locate_tol``):

========================  ==========================================================
fold curve                ``w`` solves ``[A^T v; w0^T 0] (w, g) = (0, 1)`` (left null vector)
``bogdanov_takens``       ``w . v / (|w| |v|)`` (the zero eigenvalue becomes a Jordan block)
``cusp``                  ``w . B(v, v) / (|w| |v|^2)`` (quadratic normal-form coefficient)
``zero_hopf``             ``prod_{i<j} (mu_i + mu_j)`` over the eigenvalues but the one nearest 0
                          (kept only if the pair summing to 0 is complex: else a neutral saddle)
hopf curve
``bogdanov_takens``       ``kappa``
``zero_hopf``             ``prod mu_i`` over the eigenvalues but the pair nearest ``+-sqrt(-kappa)``
``generalized_hopf``      the first Lyapunov coefficient ``l1`` (where ``kappa > 0``)
both
``branch_point``          ``det [G_Z; t^T]`` of the extended system (a branch point of the
                          curve), then refined on Moore's system as on one-parameter branches;
                          on Hopf curves only where ``kappa > 0``: on the neutral-saddle part
                          the system has branch points of its own, where ``d`` is orthogonal to
                          an eigenvector of ``+-sqrt(-kappa)``
========================  ==========================================================
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

import eqscan  # noqa: F401  (float64)
from eqscan._compile import jit
from eqscan.continuation.arclength import SolvedPoint, _checked_scale, _Solver, continue_branch
from eqscan.continuation.branch import Branch, EndStatus, SpecialPoint, StepStatus
from eqscan.continuation.diagram import join_branches
from eqscan.continuation.lyapunov import first_lyapunov, multilinear
from eqscan.continuation.settings import ContinuationSettings
from eqscan.continuation.special import _branch_point_newton, branch_point_guess, find_root


# ------------------------------------------------------------------ extended systems

@dataclass(frozen=True)
class FoldSystem:
    """``F(X, p2, (w0,), *args)`` = (f, A v, v.v - 1), ``X = (x, v, p1)`` (hashable: jit-static)."""

    f: Callable

    def split(self, X, p2):
        n = (X.shape[0] - 1) // 2
        return X[:n], X[n:2 * n], jnp.stack([X[-1], p2])

    def __call__(self, X, p2, border, *args):
        x, v, p = self.split(X, p2)
        a = jax.jacfwd(self.f)(x, p, *args)
        return jnp.concatenate([self.f(x, p, *args), a @ v, jnp.array([v @ v - 1.0])])


@dataclass(frozen=True)
class HopfSystem:
    """``F(X, p2, (d,), *args)`` = (f, (A^2 + kappa I) v, v.v - 1, d.v), ``X = (x, v, kappa, p1)``."""

    f: Callable

    def split(self, X, p2):
        n = (X.shape[0] - 2) // 2
        return X[:n], X[n:2 * n], jnp.stack([X[-1], p2])

    def __call__(self, X, p2, border, *args):
        x, v, p = self.split(X, p2)
        a = jax.jacfwd(self.f)(x, p, *args)
        return jnp.concatenate([self.f(x, p, *args), a @ (a @ v) + X[-2] * v,
                                jnp.array([v @ v - 1.0, border[0] @ v])])


@dataclass(frozen=True)
class StateEigenvalues:
    """Eigenvalues of ``f_x(x, p)`` at a point of an extended system (``eig_fn`` of the core)."""

    system: FoldSystem | HopfSystem

    def __call__(self, X, p2, border, *args):
        x, _, p = self.system.split(X, p2)
        return jnp.linalg.eigvals(jax.jacfwd(self.system.f)(x, p, *args))


# ------------------------------------------------------------------ results

@dataclass(frozen=True)
class Curve:
    """A fold or Hopf curve: N points in the ``(p1, p2)`` plane, states, eigenvalues, special points.

    ``omega`` (Hopf curves; NaN on fold curves and where ``kappa < 0``) in rad per unit time
    of ``f``; ``l1`` the first Lyapunov coefficient there (NaN elsewhere); ``tests`` the test
    functions per point; ``special``: start/end plus ``cusp``, ``bogdanov_takens``,
    ``zero_hopf``, ``generalized_hopf``, ``branch_point`` with ``lam = p2`` and ``detail``
    holding ``p1``, ``p2``, ``s`` (and ``omega``, ``l1`` on Hopf curves). ``branch`` is the
    core's branch of the extended system.
    """

    kind: str
    p: np.ndarray              # (N, 2)
    x: np.ndarray              # (N, n)
    omega: np.ndarray          # (N,)
    l1: np.ndarray             # (N,)
    eigenvalues: np.ndarray    # (N, n) complex, sorted
    n_unstable: np.ndarray     # (N,)
    tests: dict
    special: tuple[SpecialPoint, ...]
    branch: Branch

    def __len__(self) -> int:
        return self.p.shape[0]

    def special_of(self, kind: str) -> tuple[SpecialPoint, ...]:
        return tuple(q for q in self.special if q.kind == kind)


# ------------------------------------------------------------------ test functions

@functools.partial(jit, static_argnames=("system",))
def _fold_tests_one(system, X, p2, border, args):
    x, v, p = system.split(X, p2)
    g = lambda y: system.f(y, p, *args)  # noqa: E731
    a = jax.jacfwd(g)(x)
    n = x.shape[0]
    lhs = jnp.block([[a.T, v[:, None]], [border[0][None, :], jnp.zeros((1, 1))]])
    w = jnp.linalg.solve(lhs, jnp.append(jnp.zeros(n), 1.0))[:n]
    wn, vn = jnp.linalg.norm(w), jnp.linalg.norm(v)
    return {"bogdanov_takens": w @ v / (wn * vn),
            "cusp": w @ multilinear(g, x, v, v).real / (wn * vn ** 2)}


def _pair_sums_test(ev: np.ndarray, imag_tol: float = 0.0) -> tuple[float, bool]:
    """``prod_{i<j}(mu_i + mu_j)`` without the eigenvalue nearest 0; is the pair whose sum is
    nearest 0 complex (``|Im| > imag_tol``)?"""
    rest = np.delete(ev, np.argmin(np.abs(ev)))
    i, j = np.triu_indices(rest.size, 1)
    sums = rest[i] + rest[j]
    if not sums.size:
        return 1.0, False
    k = np.argmin(np.abs(sums))
    return float(np.prod(sums).real), bool(abs(rest[i[k]].imag) > imag_tol)


def _rest_product_test(ev: np.ndarray, kappa: float) -> float:
    """``prod mu_i`` without the two eigenvalues nearest the roots of ``mu^2 + kappa = 0``."""
    rest = np.delete(ev, np.argsort(np.abs(ev ** 2 + kappa))[:2])
    return float(np.prod(rest).real) if rest.size else 1.0


@functools.partial(jit, static_argnames=("system",))
def _bp_test_one(system, X, p2, t, x_scale, border, args):
    """``det [G_Z; t^T]`` in the scaled space of the curve."""
    def g(z):
        return system(z[:-1] * x_scale, z[-1], border, *args)
    z = jnp.append(X / x_scale, p2)
    return jnp.linalg.det(jnp.vstack([jax.jacfwd(g)(z), t]))


@dataclass(frozen=True)
class _Problem:
    """One curve problem: the system, its border vectors, user args and scales."""

    kind: str
    system: FoldSystem | HopfSystem
    border: tuple
    args: tuple
    x_scale: np.ndarray          # of X
    settings: ContinuationSettings

    def solver(self) -> _Solver:
        return _Solver(self.system, StateEigenvalues(self.system), self.x_scale,
                       (self.border, *self.args), self.settings)

    def state(self, X, p2):
        x, _, p = self.system.split(jnp.asarray(X), p2)
        return np.asarray(x), np.asarray(p)

    def tests(self, z, t, ev) -> dict:
        """All test functions at one point (scaled ``z``, unit tangent ``t``, eigenvalues)."""
        X, p2 = z[:-1] * self.x_scale, z[-1]
        bp = float(_bp_test_one(self.system, X, p2, t, self.x_scale, self.border, self.args))
        out = {"branch_point": bp if self.kind == "fold" or X[-2] > 0 else np.nan}
        if self.kind == "fold":
            out.update({k: float(v) for k, v in _fold_tests_one(
                self.system, X, p2, self.border, self.args).items()})
            out["zero_hopf"] = _pair_sums_test(ev)[0]
        else:
            kappa = float(X[-2])
            out["bogdanov_takens"] = kappa
            out["zero_hopf"] = _rest_product_test(ev, kappa)
            out["generalized_hopf"] = self.l1(X, p2)[0]
        return out

    def l1(self, X, p2) -> tuple[float, float]:
        kappa = float(X[-2])
        if kappa <= self.settings.imag_tol ** 2:
            return np.nan, np.nan
        x, p = self.state(X, p2)
        l1, omega = first_lyapunov(self.system.f, x, p, self.args, np.sqrt(kappa))
        return float(l1), float(omega)


# ------------------------------------------------------------------ locating codim-2 points

def _solved_points(branch: Branch, x_scale: np.ndarray) -> list[SolvedPoint]:
    """The points of a branch as solved points of the core (scaled space, unit tangents)."""
    z = np.column_stack([branch.x / x_scale, branch.lam])
    t = branch.tangent / np.append(x_scale, 1.0)
    return [SolvedPoint(z[i], t[i], branch.eigenvalues[i], branch.residual[i],
                        branch.newton_iters[i], StepStatus.OK) for i in range(len(branch))]


def _point(prob, kind, index, z, s, ok, residual, extra=()) -> SpecialPoint:
    X, p2 = z[:-1] * prob.x_scale, float(z[-1])
    x, p = prob.state(X, p2)
    detail = {"p1": float(p[0]), "p2": p2, "s": float(s), **dict(extra)}
    if prob.kind == "hopf":
        l1, omega = prob.l1(X, p2)
        detail.update(omega=omega, l1=l1)
    return SpecialPoint(kind, index, p2, x, "located" if ok else "not located", float(residual),
                        detail)


def _refine_branch_point(prob, pt, a, b, s, ds, index) -> SpecialPoint:
    """Moore's system from the estimate; kept if it converges within the interval."""
    cfg = prob.settings
    z0 = branch_point_guess(pt, a, b, s, ds)
    z, beta, sys_res, f_res = jax.device_get(_branch_point_newton(
        prob.system, z0, prob.x_scale, (prob.border, *prob.args), cfg.newton_tol,
        cfg.newton_max_iter))
    ok = bool(sys_res <= cfg.newton_tol and np.linalg.norm(z - z0) <= abs(ds))
    z = z if ok else z0
    return _point(prob, "branch_point", index, z, float(a.tangent @ (z - a.z)), ok,
                  f_res if ok else pt.residual, {"beta": float(beta) if ok else np.nan})


def _locate(prob, solver, pts, tests, i, name) -> SpecialPoint | None:
    """The root of test ``name`` between points ``i`` and ``i + 1``; None if it is spurious."""
    a, b = pts[i], pts[i + 1]
    ds = float(a.tangent @ (b.z - a.z))
    solve_at = solver.along(a, ((ds, b),))

    def psi(s):
        pt = solve_at(s)
        return prob.tests(pt.z, pt.tangent, pt.eigenvalues)[name], pt
    s, pt, ok = find_root(psi, (0.0, tests[i][name], a), (ds, tests[i + 1][name], b),
                          prob.settings.locate_tol, prob.settings.locate_max_iter)
    ok = ok and int(pt.status) == StepStatus.OK
    if name == "branch_point":
        return _refine_branch_point(prob, pt, a, b, s, ds, i)
    if name == "zero_hopf" and prob.kind == "fold" and not _pair_sums_test(
            pt.eigenvalues, prob.settings.imag_tol)[1]:
        return None          # a real pair +-mu: neutral saddle, not a zero-Hopf point
    return _point(prob, name, i, pt.z, s, ok, pt.residual)


def _curve(prob: _Problem, branch: Branch) -> Curve:
    """Test functions at every point, their sign changes located, the columns assembled."""
    pts = _solved_points(branch, prob.x_scale)
    tests = [prob.tests(p.z, p.tangent, p.eigenvalues) for p in pts]
    columns = {k: np.array([t[k] for t in tests]) for k in (tests[0] if tests else {})}
    solver = prob.solver()
    special = [_point(prob, q.kind, q.index, np.append(q.x / prob.x_scale, q.lam), 0.0,
                      q.status == "located", q.residual)
               for q in branch.special if q.kind in ("start", "end", "bound")]
    for name, v in columns.items():
        for i in np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0):
            found = _locate(prob, solver, pts, tests, int(i), name)
            special += [found] if found is not None else []
    special.sort(key=lambda q: (q.index, q.kind != "start", q.detail["s"]))
    states = [prob.state(X, p2) for X, p2 in zip(branch.x, branch.lam)]
    hopf = prob.kind == "hopf"
    kappa = branch.x[:, -2] if hopf else np.full(len(branch), np.nan)
    omega = np.sqrt(np.where(kappa > 0, kappa, np.nan))
    return Curve(prob.kind, np.array([p for _, p in states]).reshape(-1, 2),
                 np.array([x for x, _ in states]).reshape(len(branch), -1), omega,
                 columns["generalized_hopf"] if hopf else np.full(len(branch), np.nan),
                 branch.eigenvalues, branch.n_unstable, columns, tuple(special), branch)


# ------------------------------------------------------------------ entry points

def _curve_settings(settings: ContinuationSettings) -> ContinuationSettings:
    """The core's own one-parameter tests do not apply to an extended system: off."""
    return dataclasses.replace(settings, detect_folds=False, detect_hopf=False,
                               detect_branch_points=False, hopf_l1=False)


def _p1_stop(p1_bounds):
    if p1_bounds is None:
        return None
    lo, hi = (float(b) for b in p1_bounds)
    if not lo < hi:
        raise ValueError(f"p1_bounds = {p1_bounds!r}: expected (lo, hi) with lo < hi")

    def stop(X, p2):
        return None if lo <= X[-1] <= hi else f"p1 = {X[-1]:.10g} left p1_bounds = ({lo!r}, {hi!r})"
    return stop


def _trace(prob: _Problem, X0: np.ndarray, p2: float, p1_bounds, both_ways: bool) -> Curve:
    s = prob.settings
    kw = dict(args=(prob.border, *prob.args), eig_fn=StateEigenvalues(prob.system),
              stop_fn=_p1_stop(p1_bounds), x_scale=prob.x_scale)
    fwd = continue_branch(prob.system, X0, p2, s, **kw)
    if fwd.end_status == EndStatus.START_FAILED:
        raise ValueError(f"{prob.kind} curve: the start is not a {prob.kind} point: {fwd.end_reason}")
    if not both_ways:
        return _curve(prob, fwd)
    back = continue_branch(prob.system, fwd.x[0], fwd.lam[0],
                           dataclasses.replace(s, direction=-s.direction), **kw)
    return _curve(prob, join_branches(back.reversed(), fwd, prob.x_scale, shared=True))


def _start(f, x0, p0, args, x_scale):
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    p0 = np.asarray(p0, dtype=float).reshape(-1)
    if p0.shape != (2,):
        raise ValueError(f"p0 = {p0!r}: expected the two parameters (p1, p2)")
    a = np.asarray(jax.jacfwd(f)(jnp.asarray(x0), jnp.asarray(p0), *args))
    return x0, p0, a, _checked_scale(x_scale, x0.size)


def continue_fold(f: Callable, x0, p0, settings: ContinuationSettings, *, args: tuple = (),
                  x_scale=None, p1_bounds=None, both_ways: bool = True) -> Curve:
    """The fold curve of ``x' = f(x, p, *args)`` in ``p = (p1, p2)`` through the fold ``(x0, p0)``.

    ``(x0, p0)`` is a fold in ``p1`` at fixed ``p2`` (e.g. a located ``fold`` of a one-parameter
    branch in ``p1``); it is corrected at fixed ``p2``. The curve is continued in ``p2``
    (``settings``: steps, ``lam_min``/``lam_max`` bound ``p2``; ``p1_bounds`` bounds ``p1``),
    both ways unless ``both_ways`` is False. ``x_scale`` (n,) weights ``x``.
    """
    x0, p0, a, scale = _start(f, x0, p0, args, x_scale)
    u, _, vt = np.linalg.svd(a)
    v0, w0 = vt[-1], u[:, -1]
    prob = _Problem("fold", FoldSystem(f), (jnp.asarray(w0),), tuple(args),
                    np.concatenate([scale, np.ones(x0.size + 1)]), _curve_settings(settings))
    return _trace(prob, np.concatenate([x0, v0, p0[:1]]), p0[1], p1_bounds, both_ways)


def continue_hopf(f: Callable, x0, p0, settings: ContinuationSettings, *, args: tuple = (),
                  omega=None, x_scale=None, p1_bounds=None, both_ways: bool = True) -> Curve:
    """The Hopf curve of ``x' = f(x, p, *args)`` through the Hopf point ``(x0, p0)``.

    As :func:`continue_fold`; ``omega`` picks the pair ``+-i omega`` (default: the complex
    pair nearest the imaginary axis).
    """
    x0, p0, a, scale = _start(f, x0, p0, args, x_scale)
    ev, vec = np.linalg.eig(a)
    upper = np.flatnonzero(ev.imag > 0)
    if not upper.size:
        raise ValueError(f"continue_hopf: no complex eigenvalue at the start (eigenvalues {ev})")
    k = (upper[np.argmin(np.abs(ev[upper].real))] if omega is None
         else upper[np.argmin(np.abs(ev[upper] - 1j * float(omega)))])
    q = vec[:, k] * np.exp(-0.5j * np.angle(np.sum(vec[:, k] ** 2)))   # Re q orthogonal to Im q
    c, d = q.real / np.linalg.norm(q.real), q.imag / np.linalg.norm(q.imag)
    c, d = np.cos(np.pi / 5) * c + np.sin(np.pi / 5) * d, np.cos(np.pi / 5) * d - np.sin(np.pi / 5) * c
    prob = _Problem("hopf", HopfSystem(f), (jnp.asarray(d),), tuple(args),
                    np.concatenate([scale, np.ones(x0.size + 2)]), _curve_settings(settings))
    X0 = np.concatenate([x0, c, [ev[k].imag ** 2, p0[0]]])
    return _trace(prob, X0, p0[1], p1_bounds, both_ways)
