"""Cross-check of the multistart against continued branches at the same thrust.

A branch is a sequence of points (thrust T_N (N), own speed V_e_mps (m/s), state
(v = 1, α, β, p̂, q̂, r̂, δ_lc, δ_l, θ, φ) at that speed, as in ``/continuation/branches``).
Every segment [k, k+1] with T_k ≤ T* ≤ T_{k+1} (either order) holds one *branch point at
thrust T*: the state interpolated linearly in T (a branch crosses T* several times when it
turns in thrust, e.g. around folds; all crossings are kept). Branch points are mapped to
the multistart unknowns X = (V/V_ref, α, β, p̂, q̂, r̂, θ, φ) at V_ref (rates × V_e/V_ref)
and, when ``refine`` is given, corrected by Newton on the multistart residual.

Matching rule: distance = Chebyshev norm of ΔX / X_SCALE with θ, φ wrapped (both states in
canonical attitude). Pairs (equilibrium, branch point) are matched one-to-one in order of
increasing distance while distance ≤ ``tol``; an equilibrium left over is *on no branch*, a
branch point left over is *missed*. Default tol: 0.05 without refinement (linear
interpolation error of the continuation steps, ≪ the ≥ 1 separating distinct equilibria
at u = 0) and 1e-4 with it (= the clustering tolerance).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from eqscan.multistart import equilibrium as eq

TOL_INTERPOLATED = 0.05
TOL_REFINED = 1e-4
_STATE = ("v", "alpha_rad", "beta_rad", "p_hat", "q_hat", "r_hat", "lef_cmd_deg", "lef_deg",
          "theta_rad", "phi_rad")


def branch_arrays(branch: Mapping) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T_N (N,), V_e_mps (N,), state (N, 10)) from a branch given as plain arrays
    (keys ``T_N``, ``V_e_mps``, ``state``) or as the state columns of
    :func:`eqscan.io.branches.read_branches` (``branch["columns"]`` or the columns dict)."""
    cols = branch.get("columns", branch)
    state = (np.asarray(cols["state"], dtype=float) if "state" in cols
             else np.stack([np.asarray(cols[k], dtype=float) for k in _STATE], axis=1))
    return (np.asarray(cols["T_N"], dtype=float), np.asarray(cols["V_e_mps"], dtype=float),
            state)


def crossings(T_N, thrust_N: float) -> list[tuple[int, float]]:
    """Segments (k, w) where T crosses ``thrust_N``: T_k + w (T_{k+1} − T_k) = thrust_N,
    0 ≤ w < 1 (a point exactly at the thrust counts once; the last point with w = 0 too)."""
    T = np.asarray(T_N, dtype=float)
    out = []
    for k in range(len(T) - 1):
        a, b = T[k] - thrust_N, T[k + 1] - thrust_N
        if not (np.isfinite(a) and np.isfinite(b)):
            continue
        if a == 0:
            out.append((k, 0.0))
        elif a * b < 0:
            out.append((k, a / (a - b)))
    if len(T) and T[-1] == thrust_N:
        out.append((len(T) - 1, 0.0))
    return out


def branch_points(branches: Mapping[str, Mapping], thrust_N: float,
                  reference_speed_mps: float) -> dict:
    """Every branch point at ``thrust_N``: ``label``, ``segment``, ``weight``, ``x`` (M, 8)
    in the multistart unknowns (canonical attitude), ``V_e_mps``."""
    labels, seg, wts, xs, V = [], [], [], [], []
    for label, branch in branches.items():
        T, V_e, state = branch_arrays(branch)
        for k, w in crossings(T, thrust_N):
            j = min(k + 1, len(T) - 1)
            s = (1 - w) * state[k] + w * state[j]
            v_e = (1 - w) * V_e[k] + w * V_e[j]
            v = v_e / reference_speed_mps
            xs.append(np.concatenate([[v], s[1:3], s[3:6] * v, s[8:10]]))
            labels.append(label), seg.append(k), wts.append(w), V.append(v_e)
    x = eq.canonical(np.array(xs).reshape(-1, 8))
    return {"label": np.array(labels, dtype=object), "segment": np.array(seg, np.int64),
            "weight": np.array(wts, float), "x": x, "V_e_mps": np.array(V, float)}


def distances(x_eq, x_branch) -> np.ndarray:
    """(K, M) Chebyshev distances of ΔX / X_SCALE, θ and φ wrapped."""
    d = np.asarray(x_eq, float)[:, None, :] - np.asarray(x_branch, float)[None, :, :]
    d[..., 6:] = eq.wrap_angle(d[..., 6:])
    return np.max(np.abs(d / eq.X_SCALE), axis=-1) if d.size else np.zeros(d.shape[:2])


def match(dist, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """One-to-one matching by increasing distance ≤ tol: (eq → point, point → eq), −1 = none."""
    k, m = dist.shape
    to_point, to_eq = np.full(k, -1, np.int64), np.full(m, -1, np.int64)
    for flat in np.argsort(dist, axis=None, kind="stable"):
        i, j = divmod(int(flat), m)
        if dist[i, j] > tol:
            break
        if to_point[i] < 0 and to_eq[j] < 0:
            to_point[i], to_eq[j] = j, i
    return to_point, to_eq


def crosscheck(x_equilibria, branches: Mapping[str, Mapping], thrust_N: float,
               reference_speed_mps: float, *, tol: float | None = None,
               refine: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
               ) -> dict:
    """Match unique equilibria X (K, 8) (canonical) to the branch points at ``thrust_N``.

    ``refine(x (M, 8)) -> (x, converged (M,) bool)`` corrects interpolated points (e.g.
    :func:`eqscan.multistart.run.refiner`); unconverged ones keep the interpolation.
    Returns ``{"equilibria": {...}, "branch_points": {...}, "tol": tol, "refined": bool}``:
    per equilibrium ``branch`` (label, "" = on no branch), ``point`` (index into the branch
    points, −1), ``distance``; per branch point ``label``, ``segment``, ``weight``,
    ``V_e_mps``, ``x``, ``refined``, ``found`` and ``equilibrium`` (cluster index, −1).
    """
    pts = branch_points(branches, thrust_N, reference_speed_mps)
    pts["refined"] = np.zeros(len(pts["label"]), bool)
    if refine is not None and len(pts["label"]):
        x_new, ok = refine(pts["x"])
        pts["x"] = np.where(ok[:, None], eq.canonical(x_new), pts["x"])
        pts["refined"] = np.asarray(ok, bool)
    if tol is None:
        tol = TOL_REFINED if refine is not None else TOL_INTERPOLATED
    x_eq = np.asarray(x_equilibria, float).reshape(-1, 8)
    dist = distances(x_eq, pts["x"])
    to_point, to_eq = match(dist, tol)
    nearest = dist.min(axis=1) if dist.shape[1] else np.full(len(x_eq), np.inf)
    eq_table = {"branch": np.array([pts["label"][j] if j >= 0 else "" for j in to_point],
                                   dtype=object),
                "point": to_point, "distance": nearest, "matched": to_point >= 0}
    pts.update(found=to_eq >= 0, equilibrium=to_eq)
    return {"equilibria": eq_table, "branch_points": pts, "tol": float(tol),
            "refined": refine is not None, "thrust_N": float(thrust_N)}

