"""From crossing cells to verified equilibria of the 7th-order zero-gravity model.

1. Each candidate cell gives a start at its centre; Newton with an autodiff Jacobian
   solves σ_q = σ_r = 0 (Eq. 22) in (α, β) for the cell's root.
2. The result (or, where that Newton left the Δ > 0 region, the cell's own corner values)
   starts Newton on the full 7th-order reduced system, Eqs. (4)–(7), (10), (11) — the
   complete model of :mod:`eqscan.model.eom` at v = 1, C_W = 0, h = 0 with C_T from
   v̇ = 0 — in y = (α, β, p̂, q̂, r̂, δ_lc, δ_l). It has no square root, so it is smooth
   across the Δ = 0 border where the two roots meet.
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
from eqscan.solve.newton import newton
from eqscan.solve.status import Status

Y_NAMES = STATE_NAMES[1:8]       # α, β, p̂, q̂, r̂, δ_lc, δ_l: x without v, θ, φ


@dataclasses.dataclass(frozen=True)
class RefineSettings:
    """Newton refinement and acceptance of equilibria."""

    sigma_tol: float = setting(1e-13, lo=0.0, doc="Newton tolerance on max |σ|")
    newton_max_iter: int = setting(40, lo=1, hi=1000)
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
    """Jitted, vmapped functions (sigma_newton, newton7, start7, describe) for one aircraft.

    Cached per (table fit, aircraft, settings), so repeated scans compile once. Newton
    iterates are kept inside the box ``box_rad`` = (α_min, β_min, α_max, β_max) passed at
    call time (the scan domain widened by 1°): outside it the tables are extrapolated and
    the trigonometry would alias far-away angles onto spurious "equilibria".
    """
    key = fit_key(aero)
    key = None if key is None else (*key, settings)
    fns = cached("scan.refiner", key, lambda: _build_refiner(aero, settings, key))
    params = refiner_params(aircraft, settings)
    return {name: _with_params(fn, params) for name, fn in fns.items()}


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


def _build_refiner(aero: AeroModel, settings: RefineSettings, key: tuple | None = None):
    """The four vmapped kernels, kept traced across processes under ``key`` (the fit and
    the settings, :func:`eqscan._traced.persistent_jit`; None: plain jit)."""
    tol, it = settings.sigma_tol, settings.newton_max_iter

    def in_box(box):
        return lambda x: jnp.all((x[:2] >= box[:2]) & (x[:2] <= box[2:]))

    def sigma_newton(ab0, u3, root, box, params):
        f = lambda ab: sigma(aero, params["P0"], Controls.from_vector(u3), root, ab)
        return newton(f, ab0, tol=tol, max_iter=it, x_scale=jnp.array([0.1, 0.1]),
                      in_range=in_box(box))

    def newton7(y0, u3, box, params):
        f = lambda y: reduced7_rhs(aero, params["eq"], y, Controls.from_vector(u3))[0]
        return newton(f, y0, tol=1e-14, max_iter=it, in_range=in_box(box),
                      x_scale=jnp.array([0.1, 0.1, 0.01, 0.01, 0.01, 10.0, 10.0]))

    def start7(ab, u3, root, params):
        """7th-order start from (α, β) and the root's rates there."""
        fr = reduced_at_points(aero, params["P0"], ab[0], ab[1], Controls.from_vector(u3))
        lef_cmd, lef = lef_equilibrium_deg(params["P0"], ab[0])
        return jnp.stack([ab[0], ab[1], fr.p[root], fr.q[root], fr.r[root], lef_cmd, lef])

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
    return dict(sigma_newton=vm(sigma_newton, (0, 0, 0, None, None)),
                newton7=vm(newton7, (0, 0, None, None)),
                start7=vm(start7, (0, 0, 0, None)), describe=vm(describe, (0, 0, None)))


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
    # fixed-size chunks (the last one padded) so that every scan reuses the compiled solvers
    pad = lambda a: np.concatenate([a, np.repeat(a[:1], -n % REFINE_CHUNK, axis=0)])
    ab0, control_index, root_index, corner_y = map(pad, (ab0, control_index, root_index, corner_y))
    chunk = lambda i: (ab0[i:i + REFINE_CHUNK], U[control_index[i:i + REFINE_CHUNK]],
                       root_index[i:i + REFINE_CHUNK], corner_y[i:i + REFINE_CHUNK],
                       search_box(box_deg))
    ahead = _compile_ahead(refiner, *chunk(0))
    parts = [_refine_chunk(refiner, *chunk(i), ahead)
             for i in range(0, ab0.shape[0], REFINE_CHUNK)]
    sigma_status, y, info = (np.concatenate([p[0] for p in parts]),
                             np.concatenate([p[1] for p in parts]),
                             {k: np.concatenate([p[2][k] for p in parts]) for k in parts[0][2]})
    good = (np.isfinite(info["residual"]) & (info["residual"] <= settings.verify_tol)
            & inside_box(y, box_deg) & (np.arange(y.shape[0]) < n))
    idx = np.flatnonzero(good)
    scale = np.array([1, 1, 1, 1, 1, 1e-3, 1e-3])  # LEF states in deg
    keep = idx[dedupe(y[idx] * scale, control_index[idx], settings.dedupe_tol)]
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
                range_flags=info["range_flags"][keep], sigma_status=sigma_status[keep],
                n_candidates=np.array(n))


REFINE_CHUNK = 256


def _compile_ahead(refiner, ab0, u3, root_index, corner_y, box) -> dict[str, Background]:
    """start7, newton7 and describe compiled (or loaded from the caches) for one chunk's
    shapes, each in a thread of its own, while σ-Newton compiles and runs: XLA compiles a
    kernel on one core. The chunk's arrays stand in for the intermediate results, which
    have their shapes and types."""
    u3, root, y = jnp.asarray(u3), jnp.asarray(root_index), jnp.asarray(corner_y)
    args = {"start7": (jnp.asarray(ab0), u3, root), "newton7": (y, u3, box),
            "describe": (y, u3)}
    return {name: Background(lambda stop, name=name: refiner[name].prepare(*args[name]),
                             f"eqscan-compile-{name}") for name in args}


def _refine_chunk(refiner, ab0, u3, root_index, corner_y, box, ahead=None):
    """σ-Newton then 7th-order Newton for one chunk; returns (σ status, y, describe).
    ``ahead``: the kernels being compiled by :func:`_compile_ahead`, each waited for
    before its first call (so that none is compiled twice)."""
    def kernel(name):
        if ahead:
            ahead[name].result()
        return refiner[name]
    u3 = jnp.asarray(u3)
    sol = refiner["sigma_newton"](jnp.asarray(ab0), u3, jnp.asarray(root_index), box)
    ok_sigma = np.asarray(sol.status) == Status.CONVERGED
    y_sigma = np.asarray(kernel("start7")(sol.x, u3, jnp.asarray(root_index)))
    y0 = np.where(ok_sigma[:, None] & np.all(np.isfinite(y_sigma), 1, keepdims=True),
                  y_sigma, corner_y)
    sol7 = kernel("newton7")(jnp.asarray(y0), u3, box)
    info = {k: np.asarray(v) for k, v in kernel("describe")(sol7.x, u3).items()}
    return np.asarray(sol.status), np.asarray(sol7.x), info


def empty_table() -> dict[str, np.ndarray]:
    return dict(control_index=np.zeros(0, int), root=np.zeros(0, np.int8), y=np.zeros((0, 7)),
                C_T=np.zeros(0), residual=np.zeros(0), delta=np.zeros(0),
                eigenvalues=np.zeros((0, 7), complex), n_unstable=np.zeros(0, int),
                stable=np.zeros(0, bool), symmetric=np.zeros(0, bool),
                range_flags=np.zeros(0, np.int32), sigma_status=np.zeros(0, np.int8),
                n_candidates=np.array(0))
