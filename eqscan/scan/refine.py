"""From crossing cells to verified equilibria of the 7th-order zero-gravity model.

1. Each candidate cell gives a start at its centre; Newton with an autodiff Jacobian
   solves σ_q = σ_r = 0 (Eq. 22) in (α, β) for the cell's root.
2. The result (or, where that Newton left the Δ > 0 region, the cell's own corner values)
   starts Newton on the full 7th-order reduced system, Eqs. (4)–(7), (10), (11) — the
   complete model of :mod:`eqscan.model.eom` at v = 1, C_W = 0, h = 0 with C_T from
   v̇ = 0 — in y = (α, β, p̂, q̂, r̂, δ_lc, δ_l). It has no square root, so it is smooth
   across the Δ = 0 border where the two roots meet.
   Both Newton solves run in a refilled lane pool (:func:`eqscan.solve.batched.solve_batch`,
   method ``"newton"``: the Newton direction by LU, one trial point per iteration,
   backtracking on |f|² after a rejected trial), so a candidate that cannot converge
   costs its own trials only, not a whole batch's; each candidate reads its controls
   (and σ-Newton its root) as case data, and trial points outside the box are rejected.
3. Accepted: max residual ≤ ``verify_tol``; duplicates merged (max |Δy| ≤ ``dedupe_tol``
   in (rad, 1, deg)); each labelled with the root p₁/p₂ its p̂ is nearest to, and with its
   7×7 Jacobian eigenvalues (LEF times at the reference speed ``eig_speed_mps``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._cache import cached, fit_key
from eqscan._traced import persistent_jit, prepare
from eqscan.background import Background
from eqscan._settings import check_settings, setting
from eqscan.model.aero import AeroModel, range_flags
from eqscan.model.aircraft import Aircraft
from eqscan.model.eom import (STATE_NAMES, Controls, lef_equilibrium_deg, rhs_speed_balanced,
                              static_lef)
from eqscan.scan.reduced import reduced_at_points, sigma
from eqscan.solve.batched import BatchSettings, prepare_batch, solve_batch
from eqscan.solve.status import Status

Y_NAMES = STATE_NAMES[1:8]       # α, β, p̂, q̂, r̂, δ_lc, δ_l: x without v, θ, φ


@dataclasses.dataclass(frozen=True)
class RefineSettings:
    """Newton refinement and acceptance of equilibria."""

    sigma_tol: float = setting(1e-13, lo=0.0, doc="Newton tolerance on max |σ|")
    newton_max_iter: int = setting(40, lo=1, hi=1000,
                                   doc="trials (f and J evaluations, rejected ones count) "
                                       "per candidate in each of the two Newton solves")
    verify_tol: float = setting(1e-10, lo=0.0, doc="max residual of the 7th-order system")
    dedupe_tol: float = setting(1e-7, lo=0.0, doc="max |Δy| for one equilibrium")
    symmetric_tol: float = setting(1e-8, lo=0.0, doc="|β|, |p̂|, |r̂| below: symmetric")
    eig_speed_mps: float = setting(120.0, lo=1.0, unit="m/s",
                                   doc="speed that sets the LEF time constants for eigenvalues")
    unstable_tol: float = setting(1e-9, lo=0.0, doc="Re(λ) above counts as unstable")

    def __post_init__(self):
        check_settings(self, "scan.refine.")


def _state10(y):
    return jnp.concatenate([jnp.ones(1), y, jnp.zeros(2)])


def reduced7_rhs(aero: AeroModel, P, y, u: Controls):
    """(α̇, β̇, ṗ, q̇, ṙ, δ̇_lc, δ̇_l) of the 7th-order reduced model, and C_T."""
    f, C_T = rhs_speed_balanced(aero, P, _state10(y), u, 0.0)
    return f[1:8], C_T


def make_refiner(aero: AeroModel, aircraft: Aircraft, settings: RefineSettings):
    """The refinement's four steps for one aircraft: ``sigma_newton(ab0, U, control,
    root, box)`` and ``newton7(y0, U, control, box)`` (lane-pool Newton, :func:`_solve`;
    each returns a :class:`~eqscan.solve.batched.BatchResult`), and the vmapped kernels
    ``start7(ab, u3, root)`` and ``describe(y, u3)``. Candidate i solves with the
    controls ``U[control[i]]``.

    The kernels are cached per table fit, so repeated scans compile once; the pools are
    kept per residual (the aircraft, the controls and the settings are data). Newton's trial
    points are kept inside the box ``box_rad`` = (α_min, β_min, α_max, β_max) passed at
    call time (the scan domain widened by 1°): outside it the tables are extrapolated and
    the trigonometry would alias far-away angles onto spurious "equilibria".
    """
    key = fit_key(aero)
    fns = cached("scan.refiner", key, lambda: _build_refiner(aero, key))
    params = refiner_params(aircraft, settings)
    refiner = {name: _with_params(fn, params) for name, fn in fns.items()}

    def sigma_newton(ab0, U, control, root, box, prepare_only=False):
        cases = (np.repeat(np.asarray(U, dtype=float), 2, axis=0),
                 np.tile(np.arange(2, dtype=np.int32), np.shape(U)[0]))
        return _solve(sigma_residual, ab0, (aero, params["P0"]),
                      _pool_settings(settings, settings.sigma_tol),
                      SIGMA_SCALE, cases, 2 * np.asarray(control) + np.asarray(root), box,
                      prepare_only)

    def newton7(y0, U, control, box, prepare_only=False):
        return _solve(reduced7_residual, y0, (aero, params["eq"]),
                      _pool_settings(settings, NEWTON7_TOL),
                      Y_SCALE, (np.asarray(U, dtype=float),), control, box, prepare_only)

    return {**refiner, "sigma_newton": sigma_newton, "newton7": newton7}


SIGMA_SCALE = np.array([0.1, 0.1])                              # (α, β) rad
Y_SCALE = np.array([0.1, 0.1, 0.01, 0.01, 0.01, 10.0, 10.0])    # y: rad, 1, deg
NEWTON7_TOL = 1e-14      # max |f| of the 7th-order system that ends its Newton


def _pool_settings(settings: RefineSettings, tol: float) -> BatchSettings:
    """A refinement pool's Newton: CONVERGED at max |f| <= ``tol``, at most
    ``newton_max_iter`` trials, out-of-box trials rejected within that budget."""
    return BatchSettings(method="newton", tol=tol, gtol=REFINE_GTOL,
                         max_iter=settings.newton_max_iter,
                         max_bad_trials=settings.newton_max_iter)


REFINE_GTOL = 1e-8       # LOCAL_MIN when |J^T f|_inf <= gtol |f|^2 (scaled)


def _solve(residual, x0, args, solve: BatchSettings, scale, case_args, case, box,
           prepare_only: bool):
    """Newton in a lane pool (:func:`eqscan.solve.batched.solve_batch`) from every row of
    ``x0``, start i solving ``residual(x, *args, *case_args[case[i]]) = 0`` with its
    trials inside ``box``; with ``prepare_only``, compile (or load) the pool and return."""
    options = dict(settings=solve, in_range=in_search_box, range_args=(jnp.asarray(box),),
                   x_scale=scale, case_args=case_args, case=np.asarray(case))
    if prepare_only:
        return prepare_batch(residual, np.asarray(x0, dtype=float), args, **options)
    return solve_batch(residual, np.asarray(x0, dtype=float), args, **options)


def sigma_residual(ab, aero: AeroModel, P, u3, root):
    """(σ_q, σ_r) of root ``root`` (0: p₁, 1: p₂) at ab = (α, β) rad, Eq. (22)."""
    return sigma(aero, P, Controls.from_vector(u3), root, ab)


def reduced7_residual(y, aero: AeroModel, P, u3):
    """The right-hand side of the 7th-order reduced model at y (:func:`reduced7_rhs`)."""
    return reduced7_rhs(aero, P, y, Controls.from_vector(u3))[0]


def start7_state(aero: AeroModel, P0, ab, u3, root):
    """The 7th-order start y = (α, β, p̂, q̂, r̂, δ_lc, δ_l) at ab = (α, β): root ``root``'s
    rates of the reduced model there and the LEF at its static equilibrium."""
    fr = reduced_at_points(aero, P0, ab[0], ab[1], Controls.from_vector(u3))
    lef_cmd, lef = lef_equilibrium_deg(P0, ab[0])
    return jnp.stack([ab[0], ab[1], fr.p[root], fr.q[root], fr.r[root], lef_cmd, lef])


def in_search_box(x, box):
    """(α, β) = x[:2] inside box = (α_min, β_min, α_max, β_max), closed."""
    return jnp.all((x[:2] >= box[:2]) & (x[:2] <= box[2:]))


def _with_params(fn, params):
    def call(*args):
        return fn(*args, params)
    call.prepare = lambda *args: prepare(fn, *args, params)
    return call


def refiner_params(aircraft: Aircraft, settings: RefineSettings) -> dict:
    """Groups at C_W = 0: as they are (P0), with static LEF rows (eq), with the LEF times
    at the reference speed (dyn, for eigenvalues). Passed to the jitted functions as data,
    so a sweep over the aircraft does not recompile."""
    P0 = aircraft.nondim(0.0)
    t_ref = 2 * settings.eig_speed_mps / aircraft.cbar_m
    P_dyn = dataclasses.replace(P0, k1=aircraft.lef_k1_s * t_ref, k3=aircraft.lef_k3_s * t_ref,
                                k6=aircraft.lef_k6_s * t_ref)
    return dict(P0=P0, eq=static_lef(P0), dyn=P_dyn)


def _build_refiner(aero: AeroModel, key: tuple | None = None):
    """The two vmapped kernels, kept traced across processes under ``key`` (the fit,
    :func:`eqscan._traced.persistent_jit`; None: plain jit)."""
    def start7(ab, u3, root, params):
        return start7_state(aero, params["P0"], ab, u3, root)

    def describe(y, u3, params):
        u = Controls.from_vector(u3)
        res, C_T = reduced7_rhs(aero, params["eq"], y, u)
        jac = jax.jacfwd(lambda z: reduced7_rhs(aero, params["dyn"], z, u)[0])(y)
        eig = jnp.linalg.eigvals(jac)
        fr = reduced_at_points(aero, params["P0"], y[0], y[1], u)
        root = jnp.argmin(jnp.abs(fr.p - y[2]))
        flags = range_flags(aero, y[0], y[1], y[6], u3[0], u3[1], u3[2])
        return dict(residual=jnp.max(jnp.abs(res)), C_T=C_T, eig=eig, root=root + 1,
                    delta=fr.delta, range_flags=flags)

    vm = lambda fn, axes: persistent_jit(jax.vmap(fn, in_axes=axes), f"refine_{fn.__name__}",
                                         key)
    return dict(start7=vm(start7, (0, 0, 0, None)), describe=vm(describe, (0, 0, None)))


def search_box(box_deg) -> jax.Array:
    """(α_min, β_min, α_max, β_max) in rad of the scan domain widened by 1° for Newton."""
    a0, a1, b0, b1 = box_deg
    return jnp.deg2rad(jnp.array([a0 - 1.0, b0 - 1.0, a1 + 1.0, b1 + 1.0]))


def dedupe(y: np.ndarray, groups: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the first member of every cluster (max |Δy| ≤ tol, same group)."""
    keep: list[int] = []
    for i in np.argsort(groups, kind="stable"):
        if not any(groups[k] == groups[i] and np.max(np.abs(y[k] - y[i])) <= tol for k in keep):
            keep.append(int(i))
    return np.sort(np.asarray(keep, dtype=int))


def inside_box(y: np.ndarray, box_deg) -> np.ndarray:
    """Rows of y whose (α, β) lie in the scan domain (closed)."""
    a, b = np.rad2deg(y[:, 0]), np.rad2deg(y[:, 1])
    eps = 1e-9
    return ((a >= box_deg[0] - eps) & (a <= box_deg[1] + eps)
            & (b >= box_deg[2] - eps) & (b <= box_deg[3] + eps))


def verified_unique(y: np.ndarray, residual: np.ndarray, control_index: np.ndarray,
                    settings: RefineSettings, box_deg) -> np.ndarray:
    """Indices of the rows of ``y`` that are equilibria (finite residual ≤ ``verify_tol``,
    (α, β) in the scan domain), one per equilibrium of each control index (:func:`dedupe`
    within ``dedupe_tol`` in (rad, 1, deg))."""
    idx = np.flatnonzero(np.isfinite(residual) & (residual <= settings.verify_tol)
                         & inside_box(y, box_deg))
    scale = np.array([1, 1, 1, 1, 1, 1e-3, 1e-3])  # LEF states in deg
    return idx[dedupe(y[idx] * scale, control_index[idx], settings.dedupe_tol)]


def refine_candidates(refiner, settings: RefineSettings, ab0: np.ndarray, U: np.ndarray,
                      control_index: np.ndarray, root_index: np.ndarray,
                      corner_y: np.ndarray, box_deg=(-20.0, 90.0, -30.0, 30.0)
                      ) -> dict[str, np.ndarray]:
    """Refine candidates (ab0 (N,2) rad, root 0/1, corner starts (N,7)) to equilibria.

    Returns the equilibrium table (one row per unique verified equilibrium), sorted by
    control index, root, α, β, and the count of candidates tried.
    """
    n = ab0.shape[0]
    if n == 0:
        return empty_table()
    box, u_of = search_box(box_deg), np.asarray(U, dtype=float)[control_index]
    ahead = _compile_ahead(refiner, U, u_of, control_index, root_index, corner_y, box)
    sol = refiner["sigma_newton"](ab0, U, control_index, root_index, box)
    ok_sigma = sol.status == Status.CONVERGED
    ahead["start7"].result()
    y_sigma = in_chunks(refiner["start7"], sol.x, u_of, root_index)
    y0 = np.where(ok_sigma[:, None] & np.all(np.isfinite(y_sigma), 1, keepdims=True),
                  y_sigma, corner_y)
    ahead["newton7"].result()
    sol7 = refiner["newton7"](y0, U, control_index, box)
    ahead["describe"].result()
    y, info = sol7.x, in_chunks(refiner["describe"], sol7.x, u_of)
    keep = verified_unique(y, info["residual"], control_index, settings, box_deg)
    order = np.lexsort((y[keep, 1], y[keep, 0], info["root"][keep], control_index[keep]))
    keep = keep[order]
    eig = info["eig"][keep]
    eig = eig[np.arange(len(keep))[:, None], np.argsort(-eig.real, axis=1)]
    n_unstable = np.sum(eig.real > settings.unstable_tol, axis=1)
    tol_s = settings.symmetric_tol
    yk = y[keep]
    symmetric = (np.abs(yk[:, 1]) < tol_s) & (np.abs(yk[:, 2]) < tol_s) & (np.abs(yk[:, 4]) < tol_s)
    return dict(control_index=control_index[keep], root=info["root"][keep].astype(np.int8),
                y=yk, C_T=info["C_T"][keep], residual=info["residual"][keep],
                delta=info["delta"][keep], eigenvalues=eig, n_unstable=n_unstable,
                stable=n_unstable == 0, symmetric=symmetric,
                range_flags=info["range_flags"][keep], sigma_status=sol.status[keep],
                n_candidates=np.array(n))


REFINE_CHUNK = 256       # rows per call of the vmapped kernels (the last chunk padded)


def in_chunks(kernel, *rows: np.ndarray):
    """``kernel`` over the rows of ``rows`` in chunks of :data:`REFINE_CHUNK` (the last
    padded by repeating its first row, so that every scan reuses the compiled kernel);
    the outputs (an array or a dict of arrays) concatenated, without the padding. (Host
    rows go to the device by ``device_put``: ``jnp.asarray`` compiles a copy per shape.)"""
    n = rows[0].shape[0]
    pad = lambda a: np.concatenate([a, np.repeat(a[:1], -n % REFINE_CHUNK, axis=0)])
    rows = [pad(np.asarray(a)) for a in rows]
    parts = [jax.device_get(kernel(*(jax.device_put(a[i:i + REFINE_CHUNK]) for a in rows)))
             for i in range(0, rows[0].shape[0], REFINE_CHUNK)]
    return jax.tree.map(lambda *p: np.concatenate(p)[:n], *parts)


def _compile_ahead(refiner, U, u_of, control_index, root_index, corner_y, box
                   ) -> dict[str, Background]:
    """start7, the 7th-order Newton's pool and describe compiled (or loaded from the
    caches) for these shapes, each in a thread of its own, while σ-Newton's pool compiles
    and runs: XLA compiles a program on one core. The candidates' arrays stand in for the
    intermediate results, which have their shapes and types."""
    rows = lambda a: jax.device_put(np.repeat(np.asarray(a)[:1], REFINE_CHUNK, axis=0))
    u3, root = rows(u_of), rows(root_index)
    y, ab = rows(corner_y), rows(np.asarray(corner_y)[:, :2])
    todo = {"start7": lambda: refiner["start7"].prepare(ab, u3, root),
            "newton7": lambda: refiner["newton7"](corner_y, U, control_index, box,
                                                  prepare_only=True),
            "describe": lambda: refiner["describe"].prepare(y, u3)}
    return {name: Background(lambda stop, fn=fn: fn(), f"eqscan-compile-{name}")
            for name, fn in todo.items()}


def empty_table() -> dict[str, np.ndarray]:
    return dict(control_index=np.zeros(0, int), root=np.zeros(0, np.int8), y=np.zeros((0, 7)),
                C_T=np.zeros(0), residual=np.zeros(0), delta=np.zeros(0),
                eigenvalues=np.zeros((0, 7), complex), n_unstable=np.zeros(0, int),
                stable=np.zeros(0, bool), symmetric=np.zeros(0, bool),
                range_flags=np.zeros(0, np.int32), sigma_status=np.zeros(0, np.int8),
                n_candidates=np.array(0))
