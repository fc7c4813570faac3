"""Multistart baselines a reviewer accepts, on the same residual and the same starts as eqscan.

* ``scipy_fd`` — ``scipy.optimize.least_squares`` (MINPACK LM, 2-point Jacobian) per start
  on the same residual, jitted once and called per evaluation;
* ``scipy_jac`` — the same loop given the exact Jacobian, ``jax.jacfwd`` of that residual,
  jitted, called per start;
* ``optimistix_lm`` / ``optimistix_newton`` — ``optimistix.least_squares`` with
  ``LevenbergMarquardt`` and ``optimistix.root_find`` with ``Newton`` under ``jax.vmap``
  (``throw=False``) over batches of starts, in the scaled unknowns z = X / x_scale that
  eqscan's solver uses.

Every method is judged by one criterion, eqscan's: a start has *converged* when
max |f(X)| ≤ ``tol`` at its final X. Converged states are clustered by
:func:`eqscan.multistart.run.classify` (the multistart's own clustering), and the
clusters of each method are matched with eqscan's (scaled Chebyshev distance, angles
wrapped, ≤ ``match_tol``): how many of eqscan's unique equilibria each finds from the
same starts, and the time per start and per equilibrium found. eqscan's own rate is
whatever :func:`eqscan.multistart.run.solve_starts` does now (this module never
re-implements the solver). optimistix is optional (``pip install "eqscan[bench]"``).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

from eqscan.multistart import run as ms
from eqscan.solve.status import Status

OPTX_BATCH = 1024       # starts per vmapped optimistix call on CPU (fixed shape: one compile)


def _per_start(system: ms.System, x, residual_max, tol) -> dict:
    """The per-start dict :func:`eqscan.multistart.run.classify` reads: converged when
    max|f| ≤ tol at a final X inside ``system.in_range`` (as eqscan's solver requires)."""
    x, res = np.asarray(x, float), np.asarray(residual_max, float)
    conv = np.isfinite(res) & (res <= tol)
    if system.in_range is not None and len(x):
        conv &= np.asarray(jax.vmap(system.in_range)(jnp.asarray(x)))
    return {"x": x, "residual": np.where(np.isfinite(res), res, np.inf),
            "status": np.where(conv, Status.CONVERGED, Status.MAX_ITER).astype(np.int8)}


def scipy_loop(system: ms.System, x0s, tol, jac: bool) -> dict:
    """``least_squares`` (MINPACK LM) per start on the jitted residual; ``jac``: the exact
    Jacobian (jitted jacfwd) or MINPACK's 2-point differences."""
    fun, jac_fn = exact_jacobian_fns(system)
    fun(x0s[0]), jac_fn(x0s[0])                                 # compile outside the loop
    jac, x_scale = (jac_fn if jac else "2-point"), system.x_scale
    xs, res, times = [], [], []
    for x0 in x0s:
        t0 = time.perf_counter()
        r = least_squares(fun, x0, jac=jac, method="lm", x_scale=x_scale, xtol=1e-12,
                          ftol=1e-12, gtol=1e-12, max_nfev=2000)
        times.append(time.perf_counter() - t0)
        xs.append(r.x)
        res.append(np.max(np.abs(r.fun)) if np.all(np.isfinite(r.fun)) else np.inf)
    return {"per_start": _per_start(system, np.array(xs), np.array(res), tol), "total_s": float(np.sum(times)),
            "median_start_s": float(np.median(times)), "n_starts": len(x0s)}


def exact_jacobian_fns(system: ms.System):
    """(fun, jac) for SciPy: the JAX residual and its jacfwd, jitted, on host vectors."""
    f = jax.jit(lambda x: system.residual(x, *system.case_residual_args))
    J = jax.jit(jax.jacfwd(lambda x: system.residual(x, *system.case_residual_args)))
    return (lambda x: np.asarray(f(jnp.asarray(x)))), (lambda x: np.asarray(J(jnp.asarray(x))))


def have_optimistix() -> str | None:
    """optimistix's version, or None where it is not installed (the rows are left out)."""
    try:
        import optimistix
    except ImportError:
        return None
    return optimistix.__version__


def optimistix_solver(system: ms.System, method: str, tol: float, max_steps: int):
    """Jitted ``solve(z0 (B, n)) -> (X (B, n), max|f| (B,))``: optimistix under vmap."""
    import optimistix as optx
    scale = jnp.asarray(system.x_scale)

    def f(z, args):
        return system.residual(z * scale, *args)

    def one(z0):
        if method == "lm":
            sol = optx.least_squares(f, optx.LevenbergMarquardt(rtol=1e-12, atol=1e-14), z0,
                                     system.case_residual_args, max_steps=max_steps,
                                     throw=False)
        else:
            sol = optx.root_find(f, optx.Newton(rtol=1e-12, atol=1e-14), z0,
                                 system.case_residual_args,
                                 max_steps=max_steps, throw=False)
        x = sol.value * scale
        return x, jnp.max(jnp.abs(system.residual(x, *system.case_residual_args)))
    return jax.jit(jax.vmap(one))


def optimistix_batched(system: ms.System, x0s, method: str, tol: float, max_steps: int = 100,
                       batch: int = OPTX_BATCH) -> dict:
    """optimistix over all starts in vmapped batches of ``batch`` (last one padded);
    the compile (first call) is timed apart."""
    solve = optimistix_solver(system, method, tol, max_steps)
    z0 = np.asarray(x0s, float) / system.x_scale
    n, b = z0.shape[0], min(batch, z0.shape[0])
    pad = np.concatenate([z0, np.repeat(z0[-1:], (-n) % b, axis=0)])
    t0 = time.perf_counter()
    jax.block_until_ready(solve(jnp.asarray(pad[:b])))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    outs = [jax.device_get(solve(jnp.asarray(pad[i:i + b]))) for i in range(0, pad.shape[0], b)]
    wall = time.perf_counter() - t0
    x = np.concatenate([o[0] for o in outs])[:n]
    r = np.concatenate([o[1] for o in outs])[:n]
    return {"per_start": _per_start(system, x, r, tol), "total_s": wall, "compile_s": compile_s,
            "n_starts": n, "batch": b, "max_steps": max_steps}


def clusters_of(system: ms.System, per_start: dict, settings: ms.MultistartSettings) -> np.ndarray:
    """Unique equilibria (K, n) of the converged starts, by the multistart's clustering."""
    return ms.classify(system, dict(per_start), settings)["x"]


def matched(system: ms.System, found: np.ndarray, reference: np.ndarray, match_tol: float) -> int:
    """How many of ``reference``'s equilibria (K, n) are within ``match_tol`` of one found."""
    if len(found) == 0 or len(reference) == 0:
        return 0
    d = np.stack([ms._wrapped_distance(system, found, r) for r in reference])   # (K_ref, K)
    return int(np.sum(d.min(axis=1) <= match_tol))


def summarise(name: str, run: dict, system, settings, reference, match_tol) -> dict:
    """Rates per start and per equilibrium found, and the match with eqscan's set."""
    ps, n, wall = run["per_start"], run["n_starts"], run["total_s"]
    eqs = clusters_of(system, ps, settings)
    k = matched(system, eqs, reference, match_tol)
    out = {"method": name, "n_starts": n, "total_s": wall, "per_start_s": wall / n,
           "solves_per_s": n / wall,
           "converged_fraction": float(np.mean(ps["status"] == Status.CONVERGED)),
           "unique_equilibria": int(len(eqs)), "of_eqscan_found": k,
           "s_per_equilibrium_found": wall / k if k else None}
    out.update({key: run[key] for key in ("compile_s", "batch", "max_steps", "median_start_s")
                if key in run})
    return out
