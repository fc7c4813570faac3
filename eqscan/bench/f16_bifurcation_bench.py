"""Speed of the F-16 bifurcation study (opt-in section ``f16_bifurcation``; issue 10, item 7).

``python -m benchmarks --sections f16_bifurcation``: (a) the complete one-parameter diagram
in δe of the spin equilibrium A of configs/bifurcation.toml (fixed thrust, every branch,
switched ones included, with folds, Hopf points and l1 located), (b) the fold curve in
(δe, δr) from its first fold, each timed after compilation. Baselines of the same work with
SciPy: ``scipy.optimize.root`` (hybr, analytic Jacobian from the same jitted residual, called
point by point) at each δe value of the diagram, natural-parameter from the previous point
of its branch, with the eigenvalues of each point; and on the fold curve the fold system
(f = 0, J v = 0, v·v = 1 in (x, v, δe)) at each δr value of the curve.
"""

from __future__ import annotations

import time
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import root

import eqscan  # noqa: F401  (float64)
from eqscan.bench.timing import first_then_repeat
from eqscan.config.loader import build_config
from eqscan.config.schema import StudyConfig
from eqscan.continuation import aircraft_bifurcation as ab
from eqscan.continuation.equilibrium import make_problem

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "bifurcation.toml"


def _setup(aero):
    config = build_config(StudyConfig, tomllib.loads(CONFIG.read_text()), origin=str(CONFIG))
    s = config.bifurcation
    start = ab.make_starts(s, config.aircraft)[0]
    return s, ab.control_problem(make_problem(aero, config.aircraft), start, "de_deg")


def _scipy_diagram(cp, d) -> dict:
    f = jax.jit(ab.complete_model)
    jac = jax.jit(jax.jacfwd(ab.complete_model))
    n, ok, t0 = 0, 0, time.perf_counter()
    for b in d.branches:
        x = b.x[0]
        for lam in b.lam:
            r = root(lambda y: np.asarray(f(y, lam, cp.ctx)), x, method="hybr",
                     jac=lambda y: np.asarray(jac(y, lam, cp.ctx)), options={"xtol": 1e-12})
            np.linalg.eigvals(np.asarray(jac(r.x, lam, cp.ctx)))
            n += 1
            ok += bool(r.success and np.max(np.abs(r.fun)) <= 1e-9)
            x = r.x
    dt = time.perf_counter() - t0
    return {"n_points": n, "s": dt, "points_per_s": n / dt, "converged_fraction": ok / n,
            "note": "scipy root (hybr) per diagram point, jitted residual/Jacobian, eigvals"}


def _scipy_fold_curve(cp, c) -> dict:
    ctx, d2, _ = ab._second(cp, "dr_deg")
    g = jax.jit(ab.two_parameter_model)
    jac = jax.jit(jax.jacfwd(ab.two_parameter_model))
    n_x = c.x.shape[1]

    def system(X, p2):
        x, v, p1 = X[:n_x], X[n_x:2 * n_x], X[-1]
        p = jnp.array([p1, p2])
        return np.concatenate([np.asarray(g(x, p, ctx, d2)),
                               np.asarray(jac(x, p, ctx, d2)) @ v, [v @ v - 1.0]])
    J0 = np.asarray(jac(c.x[0], c.p[0], ctx, d2))
    X = np.concatenate([c.x[0], np.linalg.svd(J0)[2][-1], c.p[0, :1]])
    n, ok, t0 = 0, 0, time.perf_counter()
    for (p1, p2), x in zip(c.p, c.x):
        r = root(system, X, args=(p2,), method="hybr", options={"xtol": 1e-12})
        n += 1
        ok += bool(r.success and abs(r.x[-1] - p1) <= 1e-6)
        X = r.x
    dt = time.perf_counter() - t0
    return {"n_points": n, "s": dt, "points_per_s": n / dt, "converged_fraction": ok / n,
            "note": "scipy root (hybr, finite-difference Jacobian) on the fold system per curve point"}


def run(aero, *, quick: bool, log=print) -> dict:
    s, cp = _setup(aero)
    repeats = 1 if quick else 3
    box = {}
    log("f16_bifurcation: delta_e diagram of spin A (first call compiles) ...")

    def diagram():
        box["d"] = ab.control_diagram(cp, s)
    t_d = first_then_repeat(diagram, repeats)
    d = box["d"]
    n_pts = sum(len(b) for b in d.branches)
    (_, fold), *_ = ab.located_points(d, "fold")
    log("f16_bifurcation: (delta_e, delta_r) fold curve ...")

    def curve():
        box["c"] = ab.control_curve(cp, "fold", fold.x, fold.lam, "dr_deg", s)
    t_c = first_then_repeat(curve, repeats)
    c = box["c"]
    log("f16_bifurcation: SciPy baselines ...")
    sp_d, sp_c = _scipy_diagram(cp, d), _scipy_fold_curve(cp, c)
    return {
        "diagram": {"problem": "F-16 spin A in delta_e, fixed thrust", "depth": s.depth,
                    "n_branches": len(d.branches), "n_points": n_pts, **t_d,
                    "points_per_s": n_pts / t_d["min_s"],
                    "special_points": [p.kind for b in d.branches for p in b.special],
                    "scipy": sp_d, "speedup_vs_scipy": sp_d["s"] / t_d["min_s"]},
        "fold_curve": {"problem": "F-16 fold curve in (delta_e, delta_r)", "n_points": len(c),
                       **t_c, "points_per_s": len(c) / t_c["min_s"],
                       "special_points": [q.kind for q in c.special], "scipy": sp_c,
                       "speedup_vs_scipy": sp_c["s"] / t_c["min_s"]}}
