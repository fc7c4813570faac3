"""(a) The σ-field grid scan: eqscan against NumPy (vectorised) and SciPy (per point), the
XLA cost per point, and float32 against float64.

The eqscan case is the scan's grid phase as :class:`eqscan.scan.driver.ScanJob` runs it:
near-equal α-blocks (:func:`eqscan.scan.grid.block_rows`) through :func:`eqscan.scan.grid.evaluate_blocks`
(σ_q, σ_r, p̂, q̂, r̂ of both roots, Δ, flags and crossing cells, copied to host arrays).
Grids cover the default box α −20…90°, β −30…30° with Na/Nb = 110/60.
"""

from __future__ import annotations

import math
import re
import time

import jax
import jax.numpy as jnp
import numpy as np

from eqscan._compile import jit
from eqscan.bench.numpy_model import NumpyGridModel, ScipyPointModel
from eqscan.bench.timing import first_then_repeat, rate, repeat
from eqscan.model.eom import Controls
from eqscan.scan.grid import (GridSettings, block_fields, block_rows, block_stages,
                              evaluate_blocks, make_block_fn)

BOX = (-20.0, 90.0, -30.0, 30.0)
GROUPS = ("A", "mu", "Ix", "Iy", "Iz", "Ixz", "h", "k2", "k5", "x_cg")


def grid_axes_deg(n_points: float) -> tuple[np.ndarray, np.ndarray]:
    """α (Na,) and β (Nb,) in degrees over BOX with Na·Nb ≈ n_points, Na/Nb = 110/60."""
    a0, a1, b0, b1 = BOX
    nb = max(2, int(round(math.sqrt(n_points * (b1 - b0) / (a1 - a0)))))
    na = max(2, int(round(n_points / nb)))
    return np.linspace(a0, a1, na), np.linspace(b0, b1, nb)


def plain_groups(P) -> dict:
    return {k: float(getattr(P, k)) for k in GROUPS}


def eqscan_grid(block_fn, P, alpha_deg, beta_rad, U, chunk_rows: int) -> list[dict]:
    """All blocks of one grid, each to host arrays (the scan's grid phase, one block in
    flight while the previous one is fetched, as :class:`eqscan.scan.driver.ScanJob`)."""
    return list(evaluate_blocks(block_fn, P, alpha_deg, beta_rad, U, chunk_rows))


def numpy_grid(model: NumpyGridModel, alpha_deg, beta_deg, max_points: float = 1e6) -> list:
    """The NumPy port over α-row chunks of at most ``max_points`` points (bounded memory)."""
    rows = max(2, int(max_points // beta_deg.size))
    return [model.fields(alpha_deg[i:i + rows + 1], beta_deg)
            for i in range(0, max(alpha_deg.size - 1, 1), rows)]


def bench_eqscan(aero, P, grids, repeats: int, budget_s: float, chunk_rows: int) -> list[dict]:
    fn = make_block_fn(aero)
    U = jnp.zeros((1, 3))
    rows = []
    for a, b in grids:
        beta = jnp.deg2rad(jnp.asarray(b))
        t = first_then_repeat(lambda: eqscan_grid(fn, P, a, beta, U, chunk_rows), repeats, budget_s)
        npts = a.size * b.size
        rows.append({"n_points": npts, "shape": [a.size, b.size], "chunk_rows": chunk_rows,
                     "block_rows": block_rows(a.size, b.size, chunk_rows),
                     **_strip(t), **rate(npts, t)})
    return rows


def bench_numpy(model: NumpyGridModel, grids, repeats: int, budget_s: float) -> list[dict]:
    rows = []
    for a, b in grids:
        t = repeat(lambda: numpy_grid(model, a, b), repeats, budget_s)
        rows.append({"n_points": a.size * b.size, "shape": [a.size, b.size], **_strip(t),
                     **rate(a.size * b.size, t)})
    return rows


def bench_scipy_points(model: ScipyPointModel, Pd: dict, n_sample: int, seed: int = 0) -> dict:
    """σ of both roots at ``n_sample`` random grid points, one Python call each."""
    rng = np.random.default_rng(seed)
    a = np.deg2rad(rng.uniform(BOX[0], BOX[1], n_sample))
    b = np.deg2rad(rng.uniform(BOX[2], BOX[3], n_sample))
    t0 = time.perf_counter()
    for ai, bi in zip(a, b):
        model.sigma(ai, bi, Pd)
    dt = time.perf_counter() - t0
    return {"n_sample": n_sample, "total_s": dt, "per_point_s": dt / n_sample,
            "per_s": n_sample / dt, "extrapolated": True}


def concat_blocks(blocks: list[dict]) -> dict:
    """Whole-grid fields from the blocks of :func:`eqscan_grid` (overlap rows dropped)."""
    out = {}
    for k in blocks[0]:
        parts = [blk[k] if (i == len(blocks) - 1 or k == "cells") else blk[k][..., :-1, :]
                 for i, blk in enumerate(blocks)]
        out[k] = np.concatenate(parts, axis=-2)
    return out


def numpy_agreement(aero, P, model: NumpyGridModel, grid) -> dict:
    """Largest relative difference NumPy port − eqscan on one grid (same algorithm)."""
    a, b = grid
    out = concat_blocks(eqscan_grid(make_block_fn(aero), P, a, jnp.deg2rad(jnp.asarray(b)),
                                    jnp.zeros((1, 3)), GridSettings().chunk_rows))
    out = {k: v[0] for k, v in out.items()}          # the one control vector
    ref = model.fields(a, b)
    worst = 0.0
    for k, kk in (("sigma_q", "sigma_q"), ("sigma_r", "sigma_r"), ("p_hat", "p")):
        x, y = np.asarray(out[k]), ref[kk]
        ok = np.isfinite(x) & np.isfinite(y)
        worst = max(worst, float(np.max(np.abs(x[ok] - y[ok]) / np.maximum(1.0, np.abs(x[ok])))))
    return {"max_rel_diff": worst,
            "flags_equal": bool(np.array_equal(np.asarray(out["flags"]), ref["flags"])),
            "cells_equal": bool(np.array_equal(np.asarray(out["cells"]), ref["cells"]))}


def _stage_fns(aero):
    """The three compiled stages of ``make_block_fn`` (fresh jit objects: fresh compiles)."""
    return tuple(jit(stage) for stage in block_stages(aero))


_COUNTED_OPS = ("multiply", "add", "subtract", "divide", "sqrt", "select", "compare")
_HLO_OP = re.compile(r"^\s*(?:ROOT )?%\S+ = \w+\[([\d,]*)\]\S* ([\w-]+)\(", re.M)


def op_counts(hlo_text: str, n_points: int) -> dict:
    """Elementwise operations per grid point as compiled: every instruction of the
    optimised HLO (fused computations included, each called once) weighted by its
    element count. Recomputation inside fusions shows up here; divisions and square
    roots are the expensive ones (their throughput: ``machine.elementwise_rates``)."""
    counts = dict.fromkeys(_COUNTED_OPS, 0)
    for shape, op in _HLO_OP.findall(hlo_text):
        if op in counts:
            counts[op] += math.prod(int(d) for d in shape.split(",") if d)
    return {k: v / n_points for k, v in counts.items()}


def cost_per_point(aero, P, n_rows: int, n_beta: int, fresh: bool = True) -> dict:
    """XLA cost analysis (FLOPs, bytes accessed, transcendentals) per grid point of one
    block of ``n_rows`` × ``n_beta``, stage by stage, and the compile time of each stage
    (``fresh``: new jit objects, so the compile is timed; else the scan's own, cached)."""
    a = jnp.deg2rad(jnp.linspace(BOX[0], BOX[1], n_rows))
    b = jnp.deg2rad(jnp.linspace(BOX[2], BOX[3], n_beta))
    U = jnp.zeros((1, 3))
    stages = _stage_fns(aero) if fresh else make_block_fn(aero).stages
    args, out = (a, b, U, P), {}
    total = {"flops": 0.0, "bytes accessed": 0.0, "transcendentals": 0.0}
    total_ops: dict[str, float] = {}
    for name, fn in zip(("axes", "raw", "masked"), stages):
        t0 = time.perf_counter()
        lowered = fn.lower(*args)
        t1 = time.perf_counter()
        compiled = lowered.compile()
        t2 = time.perf_counter()
        ca = compiled.cost_analysis()
        ca = ca[0] if isinstance(ca, (list, tuple)) else ca
        per = {k: float(ca.get(k, 0.0)) / (n_rows * n_beta) for k in total}
        ops = op_counts(compiled.as_text(), n_rows * n_beta)
        for k in total:
            total[k] += per[k]
        for k in ops:
            total_ops[k] = total_ops.get(k, 0.0) + ops[k]
        out[name] = {"flops_per_point": per["flops"], "bytes_per_point": per["bytes accessed"],
                     "transcendentals_per_point": per["transcendentals"],
                     "ops_per_point": ops, "trace_lower_s": t1 - t0, "compile_s": t2 - t1}
        res = compiled(*args)
        args = (P, res) if name == "axes" else (res,)
    out["total"] = {"flops_per_point": total["flops"], "bytes_per_point": total["bytes accessed"],
                    "transcendentals_per_point": total["transcendentals"],
                    "ops_per_point": total_ops, "compile_s": sum(out[s]["compile_s"] for s in ("axes", "raw", "masked"))}
    out["block_shape"] = [n_rows, n_beta]
    return out


def single_program(aero, P, n_points: float, repeats: int, chunk_rows: int) -> dict:
    """Ablation: the same block as ONE XLA program (the pre-split formulation)."""
    one = jit(jax.vmap(lambda a, b, u3, P: block_fields(aero, P, a, b, Controls.from_vector(u3)),
                       in_axes=(None, None, 0, None)))
    a, b = grid_axes_deg(n_points)
    beta = jnp.deg2rad(jnp.asarray(b))
    U = jnp.zeros((1, 3))
    t = first_then_repeat(lambda: eqscan_grid(one, P, a, beta, U, chunk_rows), repeats)
    return {"n_points": a.size * b.size, **_strip(t), **rate(a.size * b.size, t)}


def _to32(tree):
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, jnp.float32) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)
        else x, tree)


def float32_vs_float64(aero, P, n_points: float, repeats: int, chunk_rows: int) -> dict:
    """Speed and accuracy of the grid phase with every array in float32."""
    a, b = grid_axes_deg(n_points)
    res = {}
    for name, dt, ae, PP in (("float64", jnp.float64, aero, P),
                             ("float32", jnp.float32, _to32(aero), _to32(P))):
        fn = make_block_fn(ae)
        beta = jnp.deg2rad(jnp.asarray(b, dtype=dt))
        U = jnp.zeros((1, 3), dt)
        a_in = np.asarray(a, dtype=np.float32 if dt == jnp.float32 else np.float64)
        run = lambda: eqscan_grid(fn, PP, a_in, beta, U, chunk_rows)
        t = first_then_repeat(run, repeats)
        whole = concat_blocks(run())
        fields, cells = {k: whole[k] for k in ("sigma_q", "sigma_r")}, whole["cells"]
        res[name] = {"timing": _strip(t), **rate(a.size * b.size, t), "fields": fields,
                     "cells": cells, "dtype": str(whole["sigma_q"].dtype)}
    acc = {}
    for k in ("sigma_q", "sigma_r"):
        x, y = res["float64"]["fields"][k], res["float32"]["fields"][k].astype(np.float64)
        ok = np.isfinite(x) & np.isfinite(y)
        ref = np.median(np.abs(x[ok]))                 # σ crosses zero: relative to |σ| + median
        err = np.abs(x[ok] - y[ok]) / (np.abs(x[ok]) + ref)
        acc[k] = {"max_rel_err": float(np.max(err)), "p99_rel_err": float(np.quantile(err, 0.99)),
                  "median_rel_err": float(np.median(err)),
                  "usable_mismatch_fraction": float(np.mean(np.isfinite(x) != np.isfinite(y))),
                  "metric": "|s32 - s64| / (|s64| + median|s64|) over points usable in both"}
    c64, c32 = res["float64"]["cells"], res["float32"]["cells"]
    acc["crossing_cells"] = {"float64": int(c64.sum()), "float32": int(c32.sum()),
                             "common": int((c64 & c32).sum())}
    out = {"n_points": a.size * b.size, "accuracy": acc}
    for name in ("float64", "float32"):
        r = res[name]
        out[name] = {"dtype": r["dtype"], **r["timing"], "per_s_best": r["per_s_best"],
                     "per_s_median": r["per_s_median"]}
    out["speedup_float32"] = out["float32"]["per_s_best"] / out["float64"]["per_s_best"]
    return out


def _strip(t: dict) -> dict:
    lists = ("times_s", "cpu_times_s")
    return {k: v for k, v in t.items() if k not in lists} | {k: t[k][:20] for k in lists}


def run(aero, tables, P, *, quick: bool, budget_s: float, log=print,
        chunk_rows: int | None = None) -> dict:
    """Section (a) of the harness (``chunk_rows``: α-rows per block, default the scan's)."""
    default = GridSettings()
    chunk = chunk_rows or default.chunk_rows
    na, nb = (a.size for a in default.axes_deg())
    grids = [grid_axes_deg(n) for n in ([1e3, 1e4] if quick else [1e3, 1e4, 1e5, 1e6, 1e7])]
    if not quick:                                   # the default grid, 1101 x 601
        grids = sorted(grids + [default.axes_deg()], key=lambda g: g[0].size * g[1].size)
    reps = 3 if quick else 7
    Pd = plain_groups(P)
    npm = NumpyGridModel(tables, Pd, aero.lef_blend_deg)
    log("scan: eqscan grid phase ...")
    eq_rows = bench_eqscan(aero, P, grids, reps, budget_s, chunk)
    log("scan: NumPy vectorised ...")
    np_rows = bench_numpy(npm, grids, 2 if quick else 5, budget_s / 4)
    log("scan: SciPy per point (sample) ...")
    sp = bench_scipy_points(ScipyPointModel(tables, lef_blend_deg=aero.lef_blend_deg), Pd,
                            50 if quick else 400)
    nb_cost = nb if not quick else grids[-1][1].size
    cost = cost_per_point(aero, P, block_rows(na, nb_cost, chunk) + 1, nb_cost, fresh=not quick)
    out = {"sizes": eq_rows, "numpy_vectorised": np_rows, "scipy_per_point": sp,
           "numpy_agreement": numpy_agreement(aero, P, npm, grids[1]),
           "cost_analysis": cost, "default_grid_points": na * nb}
    log("scan: float32 vs float64 ...")
    out["float32_vs_float64"] = float32_vs_float64(aero, P, 1e4 if quick else na * nb,
                                                   2 if quick else 5, chunk)
    if not quick:
        log("scan: single-program ablation ...")
        out["single_program_ablation"] = single_program(aero, P, na * nb, 3, chunk)
    for r_eq in eq_rows:                                    # speed-up ratios per size
        match = [r for r in np_rows if r["n_points"] == r_eq["n_points"]]
        if match:
            r_eq["speedup_vs_numpy"] = r_eq["per_s_best"] / match[0]["per_s_best"]
        r_eq["speedup_vs_scipy_per_point"] = r_eq["per_s_best"] / sp["per_s"]
    return out
