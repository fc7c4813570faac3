"""Pseudo-arclength continuation of ``f(x, lam) = 0`` (Keller 1977; Allgower & Georg 1990, ch. 2).

Work is done in the scaled unknowns ``z = (u, lam)``, ``u = x / x_scale``, where arclength is
Euclidean. From a point ``z_k`` with unit tangent ``t_k`` (the null vector of the Jacobian
``G_z = [f_x diag(x_scale) | f_lam]``) one step of length ``ds`` is

* Euler predictor ``z_p = z_k + ds t_k``;
* Newton corrector on the bordered system ``f(z) = 0, t_k . (z - z_k) = ds``,
  i.e. ``[G_z; t_k^T] dz = -[f; t_k . z - t_k . z_p]``;
* new tangent: the null vector of ``G_z`` at the new point, signed so that ``t . t_k > 0``;
* eigenvalues of ``f_x`` (or of ``eig_fn``) at the new point.

These four are one jitted call (:func:`corrector`) compiled once per ``(f, eig_fn)``
and shapes; settings and ``args`` are traced, so changing them does not recompile. Pass the
same function object ``f`` each time to reuse the compilation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import eqscan  # noqa: F401  (float64)
from eqscan._traced import jit_of
from eqscan.continuation.branch import (STEP_STATUS_MEANING, Branch, EndStatus, SpecialPoint,
                                        StepStatus)
from eqscan.continuation.settings import ContinuationSettings
from eqscan.continuation.special import find_root, scan_interval


class SolvedPoint(NamedTuple):
    """One corrected point, scaled space; ``status`` is a :class:`StepStatus` of the corrector."""

    z: Any             # (n + 1,) (x / x_scale, lam)
    tangent: Any       # (n + 1,) unit null vector of G_z
    eigenvalues: Any   # (m,) complex, sorted by real part
    residual: Any      # () ||f||_inf
    iterations: Any    # () Newton updates made
    status: Any        # () StepStatus


def _residual_and_jacobian(f, z, x_scale, args):
    """``r = f(x, lam)`` and ``G_z = dr/dz`` (n, n + 1) in one forward-mode pass."""
    def g(z):
        r = f(z[:-1] * x_scale, z[-1], *args)
        return r, r
    jac, r = jax.jacfwd(g, has_aux=True)(z)
    return r, jac


def _null_vector(jac, t_ref):
    """Unit ``t`` with ``G_z t = 0``: last column of the complete QR of ``G_z^T``; ``t . t_ref >= 0``."""
    q, _ = jnp.linalg.qr(jac.T, mode="complete")
    t = q[:, -1]
    return jnp.where(t @ t_ref < 0, -t, t)


def _newton(f, z0, border, target, fix_lam, x_scale, args, tol, max_iter, extra_iter):
    """Newton on ``f(z) = 0, border . z = target`` until ``||f||_inf <= tol``, then ``extra_iter`` more.

    With ``fix_lam`` the lam component is held exactly at ``target`` (``border`` must be e_lam).
    Returns ``(z, r, G_z, iterations)``; the Jacobian is the one at the returned ``z``.
    The loop's first pass evaluates ``r`` and ``G_z`` at ``z0`` (no update), so the
    program holds one copy of the model's Jacobian (two took twice as long to compile).
    """
    def project(z):
        return z.at[-1].set(jnp.where(fix_lam, target, z[-1]))

    def cond(state):
        _, r, jac, it, extra, fresh = state
        finite = jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(jac))
        pending = (jnp.max(jnp.abs(r)) > tol) | (extra < extra_iter)
        return fresh | (pending & finite & (it < max_iter))

    def body(state):
        z, r, jac, it, extra, fresh = state
        lhs = jnp.vstack([jac, border])
        rhs = jnp.append(r, border @ z - target)
        z = jnp.where(fresh, z, project(z - jnp.linalg.solve(lhs, rhs)))
        extra = extra + (~fresh & (jnp.max(jnp.abs(r)) <= tol))
        r, jac = _residual_and_jacobian(f, z, x_scale, args)
        return z, r, jac, it + (~fresh).astype(it.dtype), extra, jnp.bool_(False)

    z0 = project(z0)
    n = z0.shape[0] - 1
    start = (z0, jnp.zeros(n), jnp.zeros((n, n + 1)), jnp.int32(0), jnp.int32(0), jnp.bool_(True))
    z, r, jac, it, _, _ = jax.lax.while_loop(cond, body, start)
    return z, r, jac, it


def _eigenvalues(f, eig_fn, z, jac, x_scale, args):
    """Eigenvalues of ``f_x = G_z[:, :n] / x_scale`` (or ``eig_fn(x, lam, *args)``), sorted."""
    if eig_fn is None:
        ev = jnp.linalg.eigvals(jac[:, :-1] / x_scale)
    else:
        ev = eig_fn(z[:-1] * x_scale, z[-1], *args)
    return jnp.sort(jnp.asarray(ev, jnp.complex128))


def _solve_point_impl(f, eig_fn, z_guess, border, target, fix_lam, t_ref, x_scale, args,
                      tol, max_iter, extra_iter) -> SolvedPoint:
    """Corrector + tangent + eigenvalues at one point (the one jitted call per step)."""
    z, r, jac, it = _newton(f, z_guess, border, target, fix_lam, x_scale, args,
                            tol, max_iter, extra_iter)
    residual = jnp.max(jnp.abs(r))
    finite = jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(jac))
    jac = jnp.where(finite, jac, 0.0)
    tangent = _null_vector(jac, t_ref)
    status = jnp.where(~finite | ~jnp.all(jnp.isfinite(tangent)), StepStatus.CORRECTOR_NONFINITE,
                       jnp.where(residual <= tol, StepStatus.OK, StepStatus.CORRECTOR_MAX_ITER))
    ev = _eigenvalues(f, eig_fn, z, jac, x_scale, args)
    return SolvedPoint(z, tangent, ev, residual, it, status)


def corrector(f, eig_fn) -> Callable:
    """The jitted corrector of ``(f, eig_fn)``, called with the arguments of
    :func:`_solve_point_impl` after those two (:func:`eqscan._traced.jit_of`: one per
    process; for module-level functions, everything else in ``args``, kept traced across
    processes, so a warm run does not trace the model again)."""
    return jit_of(_solve_point_impl, "corrector", f, eig_fn)


@dataclass(frozen=True)
class _Solver:
    """Host-side handle on the jitted corrector for one problem."""

    f: Callable
    eig_fn: Callable | None
    x_scale: np.ndarray
    args: Any
    settings: ContinuationSettings

    def _solve(self, z_guess, border, target, fix_lam, t_ref, extra_iter) -> SolvedPoint:
        s = self.settings
        # fixed dtypes (no weak Python scalars) so that every call hits one compilation
        target, fix_lam = np.float64(target), np.bool_(fix_lam)
        out = corrector(self.f, self.eig_fn)(z_guess, border, target, fix_lam, t_ref,
                                             self.x_scale, self.args, s.newton_tol,
                                             s.newton_max_iter, extra_iter)
        return SolvedPoint(*jax.device_get(out))

    def step(self, pt: SolvedPoint, ds: float, z_guess=None, polish: bool = False) -> SolvedPoint:
        """Corrector on ``t . (z' - z) = ds`` (t, z of ``pt``) from ``z_guess`` (default ``z + ds t``)."""
        z_guess = pt.z + ds * pt.tangent if z_guess is None else z_guess
        target = pt.tangent @ pt.z + ds
        return self._solve(z_guess, pt.tangent, target, False, pt.tangent, int(polish))

    def along(self, pt: SolvedPoint, known: tuple = ()) -> Callable[[float], SolvedPoint]:
        """``solve_at(s)``: polished corrector at arclength ``s`` from ``pt`` (for locating).

        The guess is the nearest point solved so far (``pt``, ``known`` = ``((s, point), ...)``,
        then earlier calls) moved along ``pt``'s tangent; near a branch point, where Newton
        converges only linearly, this keeps the corrector within ``newton_max_iter``.
        """
        solved = [(0.0, pt), *known]

        def solve_at(s: float) -> SolvedPoint:
            s_near, near = min(solved, key=lambda item: abs(item[0] - s))
            new = self.step(pt, s, near.z + (s - s_near) * pt.tangent, polish=True)
            if new.status == StepStatus.OK:
                solved.append((s, new))
            return new
        return solve_at

    def at_lam(self, z_guess: np.ndarray, lam: float, t_ref: np.ndarray) -> SolvedPoint:
        """Newton in x at fixed ``lam`` (exactly), one polishing iteration after convergence."""
        border = np.zeros_like(z_guess)
        border[-1] = 1.0
        return self._solve(z_guess, border, lam, True, t_ref, 1)

    def to_x(self, z: np.ndarray) -> np.ndarray:
        return z[:-1] * self.x_scale


@dataclass
class _Track:
    """Columns of the branch being built (host-side, mutable while marching)."""

    points: list[SolvedPoint] = field(default_factory=list)
    ds: list[float] = field(default_factory=list)
    status: list[int] = field(default_factory=list)
    special: list[SpecialPoint] = field(default_factory=list)

    def add(self, pt: SolvedPoint, ds: float, status: StepStatus) -> None:
        self.points.append(pt)
        self.ds.append(float(ds))
        self.status.append(int(status))


def _attempt(solver: _Solver, pt: SolvedPoint, ds: float):
    """Try steps from ``pt``, shrinking ``ds`` on failure: ``(new | None, ds, shrunk, status)``."""
    s = solver.settings
    cos_max = math.cos(math.radians(s.max_turn_deg))
    shrunk = False
    while True:
        new = solver.step(pt, ds)
        status = int(new.status)
        if status == StepStatus.OK and new.tangent @ pt.tangent < cos_max:
            status = StepStatus.TURN_TOO_LARGE
        if status == StepStatus.OK:
            return new, ds, shrunk, status
        ds, shrunk = ds * s.shrink, True
        if ds < s.ds_min:
            return None, ds, shrunk, status


def _next_ds(ds: float, shrunk: bool, iterations: int, s: ContinuationSettings) -> float:
    """Grow after a fast first-try corrector, otherwise keep the step (see settings docstring)."""
    if not shrunk and iterations <= s.fast_newton_iter:
        return min(ds * s.grow, s.ds_max)
    return ds


def _crossed_bound(pt: SolvedPoint, s: ContinuationSettings):
    """``(bound, EndStatus)`` if ``pt`` lies beyond a lam bound, else None."""
    lam = pt.z[-1]
    if lam > s.lam_max:
        return s.lam_max, EndStatus.LAM_MAX
    if lam < s.lam_min:
        return s.lam_min, EndStatus.LAM_MIN
    return None


def _finish_on_bound(solver, track, pt, new, ds, bound, code):
    """Locate the bound crossing on ``[pt, new]`` and end with a point exactly at ``lam = bound``."""
    s, solve_at = solver.settings, solver.along(pt, ((ds, new),))

    def lam_gap(arc):
        sol = solve_at(arc)
        return sol.z[-1] - bound, sol

    _, near, _ = find_root(lam_gap, (0.0, pt.z[-1] - bound, pt), (ds, new.z[-1] - bound, new),
                           s.locate_tol, s.locate_max_iter)
    on = solver.at_lam(near.z, bound, pt.tangent)
    if on.status != StepStatus.OK:
        return EndStatus.BOUND_FAILED, (f"could not converge the point at lam = {bound!r} "
                                        f"({STEP_STATUS_MEANING[int(on.status)]}, "
                                        f"||f|| = {on.residual:.3g})")
    arc = float(pt.tangent @ (on.z - pt.z))
    track.special += scan_interval(solver, pt, on, arc, len(track.points) - 1)
    track.add(on, arc, StepStatus.BOUND)
    return code, f"reached lam = {bound!r} ({'lam_max' if code == EndStatus.LAM_MAX else 'lam_min'})"


def _march(solver: _Solver, track: _Track, stop_fn) -> tuple[EndStatus, str]:
    """Step from the last point of ``track`` until a stop condition; returns the end status and reason."""
    s = solver.settings
    ds = s.ds
    for _ in range(s.max_steps):
        pt = track.points[-1]
        new, ds, shrunk, status = _attempt(solver, pt, ds)
        if new is None:
            return EndStatus.DS_MIN, (f"step fell below ds_min = {s.ds_min!r} at lam = "
                                      f"{pt.z[-1]:.10g}; last failure: {STEP_STATUS_MEANING[status]}")
        if not np.all(np.isfinite(new.eigenvalues)):
            return EndStatus.NONFINITE, f"non-finite eigenvalues at lam = {new.z[-1]:.10g}"
        crossed = _crossed_bound(new, s)
        if crossed is not None:
            return _finish_on_bound(solver, track, pt, new, ds, *crossed)
        track.special += scan_interval(solver, pt, new, ds, len(track.points) - 1)
        track.add(new, ds, StepStatus.STEP_REDUCED if shrunk else StepStatus.OK)
        reason = None if stop_fn is None else stop_fn(solver.to_x(new.z), float(new.z[-1]))
        if reason is not None:
            return EndStatus.STOP_FN, f"stop_fn: {reason}"
        ds = _next_ds(ds, shrunk, int(new.iterations), s)
    return EndStatus.MAX_STEPS, f"took max_steps = {s.max_steps} steps"


def _end_point(kind: str, index: int, pt: SolvedPoint, solver: _Solver) -> SpecialPoint:
    return SpecialPoint(kind, index, float(pt.z[-1]), solver.to_x(pt.z), "located",
                        float(pt.residual))


def _assemble(solver: _Solver, track: _Track, m: int, code: EndStatus, reason: str) -> Branch:
    """Stack the host columns into a :class:`Branch` and add the start and end points."""
    s, pts = solver.settings, track.points
    n = solver.x_scale.shape[0]
    z = np.array([p.z for p in pts]).reshape(-1, n + 1)
    ev = np.array([p.eigenvalues for p in pts], dtype=complex).reshape(-1, m)
    n_unstable = np.sum(ev.real > s.unstable_tol, axis=1)
    special = list(track.special)
    if pts:
        last = "bound" if code in (EndStatus.LAM_MIN, EndStatus.LAM_MAX) else "end"
        special = [_end_point("start", 0, pts[0], solver), *special,
                   _end_point(last, len(pts) - 1, pts[-1], solver)]
    return Branch(
        lam=z[:, -1], x=z[:, :-1] * solver.x_scale,
        tangent=np.array([p.tangent for p in pts]).reshape(-1, n + 1) * np.append(solver.x_scale, 1.0),
        ds=np.array(track.ds), newton_iters=np.array([int(p.iterations) for p in pts], dtype=int),
        residual=np.array([float(p.residual) for p in pts]),
        step_status=np.array(track.status, dtype=int), n_unstable=n_unstable,
        stable=n_unstable == 0, eigenvalues=ev, special=tuple(special),
        end_reason=reason, end_status=int(code))


def _checked_scale(x_scale, n: int) -> np.ndarray:
    scale = np.ones(n) if x_scale is None else np.asarray(x_scale, dtype=float)
    if scale.shape != (n,) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(f"x_scale = {x_scale!r}: expected {n} finite positive numbers")
    return scale


def _scaled_direction(tangent, x_scale: np.ndarray) -> np.ndarray:
    """Unit vector of ``tangent`` (units of ``(x, lam)``) in the scaled space ``(x / x_scale, lam)``."""
    t = np.asarray(tangent, dtype=float).reshape(-1)
    if t.shape != (x_scale.size + 1,) or not np.all(np.isfinite(t)) or not np.any(t):
        raise ValueError(f"tangent0 = {tangent!r}: expected {x_scale.size + 1} finite numbers, not all 0")
    t = t / np.append(x_scale, 1.0)
    return t / np.linalg.norm(t)


def continue_branch(f: Callable, x0, lam0: float, settings: ContinuationSettings, *,
                    args: tuple = (), eig_fn: Callable | None = None,
                    stop_fn: Callable | None = None, x_scale=None, tangent0=None) -> Branch:
    """Continue the equilibria ``f(x, lam, *args) = 0`` from ``(x0, lam0)`` by pseudo-arclength.

    ``x0`` (n,) is first corrected by Newton at fixed ``lam0``; if that fails the branch is
    empty with ``end_status = START_FAILED``. The branch leaves with ``sign(dlam/ds) =
    settings.direction`` and ends at a lam bound (last point exactly on it), after
    ``max_steps`` steps, when the step falls below ``ds_min``, at non-finite eigenvalues, or
    when ``stop_fn(x, lam)`` (host-side) returns a reason string instead of None. Folds,
    Hopf points and branch points are detected between points and located (see
    :mod:`eqscan.continuation.special`). ``eig_fn(x, lam, *args)`` (m,) replaces the default
    ``eigvals(df/dx)`` for stability; ``x_scale`` (n,) weights the arclength norm,
    ``||(dx / x_scale, dlam)||_2``. ``f`` and ``eig_fn`` are static to the compiled kernel.

    ``tangent0`` (n + 1,), in the units of ``(x, lam)``, replaces ``direction``: the start is
    then corrected on the hyperplane through ``(x0, lam0)`` normal to it (not at fixed lam),
    and the branch leaves along it. This starts a branch anywhere, e.g. a switched branch
    next to a branch point where it is tangent to ``lam = const``.
    """
    x0, lam0 = np.asarray(x0, dtype=float).reshape(-1), float(lam0)
    if not settings.lam_min <= lam0 <= settings.lam_max:
        raise ValueError(f"lam0 = {lam0!r}: outside [lam_min, lam_max] = "
                         f"[{settings.lam_min!r}, {settings.lam_max!r}]")
    solver = _Solver(f, eig_fn, _checked_scale(x_scale, x0.size), args, settings)
    z0 = np.append(x0 / solver.x_scale, lam0)
    if tangent0 is None:
        t_ref = np.append(np.zeros(x0.size), float(settings.direction))
        start = solver.at_lam(z0, lam0, t_ref)
    else:
        t_ref = _scaled_direction(tangent0, solver.x_scale)
        start = solver._solve(z0, t_ref, t_ref @ z0, False, t_ref, 1)
    track, m = _Track(), start.eigenvalues.shape[0]
    if start.status != StepStatus.OK or not np.all(np.isfinite(start.eigenvalues)):
        why = (STEP_STATUS_MEANING[int(start.status)] if start.status != StepStatus.OK
               else "non-finite eigenvalues")
        reason = (f"start point did not converge at lam0 = {lam0!r}: {why}, "
                  f"||f||_inf = {start.residual:.3g}")
        return _assemble(solver, track, m, EndStatus.START_FAILED, reason)
    track.add(start, 0.0, StepStatus.START)
    code, reason = _march(solver, track, stop_fn)
    return _assemble(solver, track, m, code, reason)

