"""Speed of the generic bifurcation machinery on manufactured problems (opt-in section).

``python -m benchmarks --sections bifurcation``: (a) a complete one-parameter diagram with
recursive branch switching, (b) a fold curve through a cusp, each timed after compilation
(first call apart). No baseline: the F-16 diagram and fold curve against SciPy/NumPy are
the application's benchmark (issue 10, item 7).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import eqscan  # noqa: F401  (float64)
from eqscan.bench.timing import first_then_repeat
from eqscan.continuation import ContinuationSettings, bifurcation_diagram, continue_fold

N_MODES = 4
_R = jnp.asarray(np.linalg.qr(np.random.default_rng(0).normal(size=(N_MODES, N_MODES)))[0])
_C = jnp.arange(1, N_MODES + 1) / 2.0


def pitchfork_chain(x, lam):
    """y = R x, y_i' = y_i (lam - i/2 - sum_{j<i} y_j^2 / 2) - y_i^3: pitchforks at lam = i/2 on
    the trivial branch; on side branch i a secondary pitchfork at lam = j - i/2 for each j > i."""
    y = _R @ x
    cum = 0.5 * jnp.concatenate([jnp.zeros(1), jnp.cumsum(y ** 2)[:-1]])
    return _R.T @ (y * (lam - _C - cum) - y ** 3)


def cusp_n(x, p):
    y = _R @ x
    return _R.T @ jnp.concatenate([jnp.array([p[0] + p[1] * y[0] - y[0] ** 3]), -y[1:] + y[0] ** 2])


def run(*, quick: bool, log=print) -> dict:
    s = ContinuationSettings(ds=0.05, ds_max=0.1, lam_min=-0.5, lam_max=2.9)
    depth = 1 if quick else 2
    log(f"bifurcation: {N_MODES}-mode pitchfork chain, depth {depth} ...")
    box = {}

    def diagram():
        box["d"] = bifurcation_diagram(pitchfork_chain, np.zeros(N_MODES), -0.5, s, depth=depth)
    t_d = first_then_repeat(diagram, 1 if quick else 3)
    d = box["d"]
    n_pts = sum(len(b) for b in d.branches)
    log("bifurcation: fold curve through a cusp ...")
    y1 = 1.0
    x0 = np.asarray(_R).T @ np.concatenate([[y1], np.full(N_MODES - 1, y1 ** 2)])
    sc = ContinuationSettings(ds=0.05, ds_max=0.2, lam_min=-1.0, lam_max=4.0)

    def curve():
        box["c"] = continue_fold(cusp_n, x0, (-2 * y1 ** 3, 3 * y1 ** 2), sc)
    t_c = first_then_repeat(curve, 1 if quick else 3)
    c = box["c"]
    return {"diagram": {"problem": f"{N_MODES}-mode pitchfork chain (manufactured)", "depth": depth,
                        "n_branches": len(d.branches), "n_points": n_pts, **t_d,
                        "points_per_s": n_pts / t_d["min_s"]},
            "fold_curve": {"problem": f"cusp in {N_MODES}-D (manufactured)", "n_points": len(c),
                           "special_points": [q.kind for q in c.special], **t_c,
                           "points_per_s": len(c) / t_c["min_s"]}}
