"""Benchmark of the interval certificate (eqscan.certify) for the paper's case (u = 0).

The first run compiles (two enclosure stages and the decision), a second run of the same
certificate is timed warm: the target is ≤ 60 s after compilation on the 2-core CPU.
``quick`` certifies a 5° × 6° window around equilibrium C instead of the whole table range.
"""

from __future__ import annotations

import os
import time

import numpy as np

from eqscan.certify.prune import STATUS_MEANINGS, UNDECIDED, UNIQUE, PruneSettings
from eqscan.certify.run import certify_case

PAPER_DOMAIN = (-20.0, 90.0, -30.0, 30.0)
QUICK_DOMAIN = (35.0, 40.0, 6.0, 12.0)


def run(aero, P, *, quick: bool, log, min_width_deg: float = 1.0 / 32) -> dict:
    domain = QUICK_DOMAIN if quick else PAPER_DOMAIN
    settings = PruneSettings(min_width=min_width_deg)
    runs = []
    for attempt in ("first (compile + run)", "warm"):
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = certify_case(aero, P, (0.0, 0.0, 0.0), domain, settings)
        wall = time.perf_counter() - t0
        b = res.boxes
        log(f"certify {attempt}: {wall:.1f} s, {b.n_evaluated} boxes evaluated, "
            f"{int(np.sum(b.status == UNIQUE))} unique, undecided {res.undecided_area_deg2():.3g} deg²")
        runs.append({"wall_s": wall, "build_s": res.build_s, "prune_s": res.prune_s,
                     "load_average_1min_start": load, "load_average_1min_end": os.getloadavg()[0]})
    counts = {name: int(np.sum(b.status == code)) for code, name in STATUS_MEANINGS.items()}
    return {"domain_deg": list(domain), "min_width_deg": min_width_deg,
            "first_s": runs[0]["wall_s"], "warm_s": runs[1]["wall_s"],
            "compile_s": max(runs[0]["wall_s"] - runs[1]["wall_s"], 0.0), "runs": runs,
            "generations": b.generations, "boxes_evaluated": b.n_evaluated,
            "boxes_per_s_warm": b.n_evaluated / runs[1]["prune_s"], "final_boxes": counts,
            "n_unique": counts["unique"], "undecided_area_deg2": res.area(UNDECIDED),
            "unique_alpha_beta_deg": np.stack([res.unique()["alpha_deg"],
                                               res.unique()["beta_deg"]], 1).tolist()}
