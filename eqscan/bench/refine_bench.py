"""The scan's refinement against its vmapped-Newton baseline (opt-in section ``refine``).

``eqscan bench --sections refine``: the candidate cells of the paper's scan (u = 0, the
0.1° grid) and of a sweep over 15 control settings (δe ∈ {−20, −10, 0, 10, 20}°,
δr ∈ {−10, 0, 10}°) are refined to equilibria (σ-Newton in (α, β), then Newton on the
7th-order model) twice, on the same candidates in the same process:

* **eqscan**: :func:`eqscan.scan.refine.refine_candidates`, both Newton solves in the lane
  pool of :mod:`eqscan.solve.batched` (one trial point an iteration, a finished lane takes
  the next candidate);
* **baseline**: the obvious JAX version, and eqscan's own before 2026-12-24: the
  line-search Newton of :func:`eqscan.solve.newton.newton` under ``jax.vmap`` over chunks
  of 256 candidates (a chunk runs until its slowest candidate stops), the same tolerances,
  40 Newton steps of at most 40 halvings each.

Each is timed warm (the best of ``repeats`` calls after a first one that compiles), wall
and process CPU; both lists of verified, de-duplicated equilibria are compared (count and
max |Δy| in (rad, 1, deg)). ``--quick``: the paper's candidates of a 0.5° grid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from eqscan.bench.timing import first_then_repeat
from eqscan.scan.driver import ScanJob, ScanSettings
from eqscan.scan.grid import GridSettings
from eqscan.scan.refine import (NEWTON7_TOL, SIGMA_SCALE, Y_SCALE, RefineSettings,
                                in_chunks, in_search_box, make_refiner, reduced7_residual,
                                refine_candidates, refiner_params, search_box, sigma_residual,
                                start7_state, verified_unique)
from eqscan.solve.newton import newton
from eqscan.solve.status import Status

SWEEP = np.array([[0.0, de, dr] for de in (-20.0, -10.0, 0.0, 10.0, 20.0)
                  for dr in (-10.0, 0.0, 10.0)])


def candidates(aero, aircraft, controls, step_deg: float) -> dict:
    """The scan's candidate cells (ab0, control_index, root_index, corner_y) and its box."""
    job = ScanJob(aero, aircraft, controls, ScanSettings(grid=GridSettings(step_deg=step_deg),
                                                         store_fields=False))
    blocks = [job.compute_block(i) for i in range(job.n_blocks)]
    cand = {k: np.concatenate([b["candidates"][k] for b in blocks])
            for k in blocks[0]["candidates"]}
    g = job.settings.grid
    return {**cand, "U": job.controls,
            "box_deg": (g.alpha_min_deg, g.alpha_max_deg, g.beta_min_deg, g.beta_max_deg)}


def vmapped_refiner(aero, params, settings: RefineSettings):
    """``(ab0, u3, root, corner_y, box) -> (y (N, 7), residual (N,))``: σ-Newton, the start,
    7th-order Newton, the residual, each vmapped over a chunk (the baseline)."""
    def chunk(ab0, u3, root, corner_y, box):
        inside = lambda x: in_search_box(x, box)

        def one(ab, u, r, y_corner):
            s = newton(lambda z: sigma_residual(z, aero, params["P0"], u, r), ab,
                       tol=settings.sigma_tol, max_iter=settings.newton_max_iter,
                       x_scale=SIGMA_SCALE, in_range=inside)
            fr_start = start7_state(aero, params["P0"], s.x, u, r)
            ok = (s.status == Status.CONVERGED) & jnp.all(jnp.isfinite(fr_start))
            y0 = jnp.where(ok, fr_start, y_corner)
            f7 = lambda y: reduced7_residual(y, aero, params["eq"], u)
            sol = newton(f7, y0, tol=NEWTON7_TOL, max_iter=settings.newton_max_iter,
                         x_scale=Y_SCALE, in_range=inside)
            return sol.x, jnp.max(jnp.abs(f7(sol.x)))
        return jax.vmap(one)(ab0, u3, root, corner_y)
    return jax.jit(chunk)


def run_baseline(fn, cand: dict, settings: RefineSettings) -> dict:
    """The baseline over chunks (:func:`~eqscan.scan.refine.in_chunks`), then the verified,
    de-duplicated list (:func:`~eqscan.scan.refine.verified_unique`)."""
    box = search_box(cand["box_deg"])
    y, res = in_chunks(lambda *rows: fn(*rows, box), cand["ab0"],
                       cand["U"][cand["control_index"]], cand["root_index"], cand["corner_y"])
    keep = verified_unique(y, res, cand["control_index"], settings, cand["box_deg"])
    return {"y": y[keep], "control_index": cand["control_index"][keep]}


def _timed(fn, repeats: int) -> tuple[dict, object]:
    """First call (compiles), then the best of ``repeats`` warm calls
    (:func:`~eqscan.bench.timing.first_then_repeat`): wall and CPU, and the last output."""
    last = [None]
    t = first_then_repeat(lambda: last.__setitem__(0, fn()), repeats)
    best = t["times_s"].index(t["min_s"])
    return {"first_call_s": t["first_call_s"], "wall_s": t["min_s"],
            "cpu_s": t["cpu_times_s"][best]}, last[0]


def compare(mine: dict, base: dict) -> dict:
    """Same equilibria? Count of each, and max |Δy| (rad, 1, deg) when the counts agree."""
    order = lambda t: np.lexsort((t["y"][:, 1], t["y"][:, 0], t["control_index"]))
    a, b = mine["y"][order(mine)], base["y"][order(base)]
    same = a.shape == b.shape and np.array_equal(np.sort(mine["control_index"]),
                                                 np.sort(base["control_index"]))
    d = float(np.max(np.abs(a - b) * [1, 1, 1, 1, 1, 1e-3, 1e-3])) if same and a.size else None
    return {"n_eqscan": int(a.shape[0]), "n_baseline": int(b.shape[0]), "max_dy": d,
            "same_equilibria": bool(same and (d is None or d <= 1e-6))}


def run(aero, aircraft, *, quick: bool, log=print, repeats: int = 2) -> dict:
    settings = RefineSettings()
    params = refiner_params(aircraft, settings)
    refiner = make_refiner(aero, aircraft, settings)
    baseline = vmapped_refiner(aero, params, settings)
    cases = ({"paper, 0.5 deg grid": (np.zeros((1, 3)), 0.5)} if quick else
             {"paper, 0.1 deg grid": (np.zeros((1, 3)), 0.1),
              "15 control settings, 0.1 deg grid": (SWEEP, 0.1)})
    rows = {}
    for name, (controls, step) in cases.items():
        cand = candidates(aero, aircraft, controls, step)
        n = int(cand["ab0"].shape[0])
        log(f"refine: {name}, {n} candidates ...")
        mine_t, mine = _timed(lambda: refine_candidates(
            refiner, settings, cand["ab0"], cand["U"], cand["control_index"],
            cand["root_index"], cand["corner_y"], cand["box_deg"]), repeats)
        base_t, base = _timed(lambda: run_baseline(baseline, cand, settings), repeats)
        row = {"candidates": n, "controls": int(cand["U"].shape[0]), "eqscan": mine_t,
               "baseline_vmapped_newton": base_t,
               "candidates_per_s": n / mine_t["wall_s"],
               "baseline_candidates_per_s": n / base_t["wall_s"],
               "speedup": base_t["wall_s"] / mine_t["wall_s"],
               **compare(mine, base)}
        log(f"refine: {name}: {row['candidates_per_s']:.3g}/s against "
            f"{row['baseline_candidates_per_s']:.3g}/s ({row['speedup']:.2f}x), "
            f"equilibria {row['n_eqscan']} / {row['n_baseline']}")
        rows[name] = row
    return {"cases": rows, "repeats": repeats}
