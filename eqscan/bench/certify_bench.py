"""Benchmark section ``certify``: the interval certificate of the paper's case (docs/certify.md).

The zero-gravity reduced model at u = 0, x_cg = 0.35, sea level, over the scan's whole range
α −20…90°, β −30…30° (``--quick``: the window α 30…40°, β −20…16° around the four
equilibria, boxes down to 1/64°). The first call holds the compilations (table stage,
reduced-model kernels, decision); the warm repeat is the certificate itself, the number the
target (≤ 60 s after compilation) is about. The machine's load average is recorded
before and after, since the shared machine's load scales every time.
"""

from __future__ import annotations

import os
import time

import numpy as np

from eqscan.certify.prune import STATUS_MEANINGS, UNDECIDED, UNIQUE, PruneSettings
from eqscan.certify.run import _default_prune, certify_case

PAPER_DOMAIN_DEG = (-20.0, 90.0, -30.0, 30.0)
QUICK_DOMAIN_DEG = (30.0, 40.0, -20.0, 16.0)
TARGET_S = 60.0


def _once(aero, P, domain, settings) -> tuple[dict, float]:
    t0 = time.perf_counter()
    res = certify_case(aero, P, (0.0, 0.0, 0.0), domain, settings)
    wall = time.perf_counter() - t0
    b = res.boxes
    out = {"boxes": int(b.status.size), "generations": b.generations,
           "boxes_evaluated": b.n_evaluated,
           "by_status": {STATUS_MEANINGS[s]: int(np.sum(b.status == s)) for s in STATUS_MEANINGS},
           "undecided_area_deg2": b.area(UNDECIDED), "n_unique": int(np.sum(b.status == UNIQUE)),
           "unique_alpha_beta_deg": np.stack([res.unique()["alpha_deg"],
                                              res.unique()["beta_deg"]], 1).tolist(),
           "build_s": res.build_s, "prune_s": res.prune_s}
    return out, wall


def run(aero, P, quick: bool = False, log=print) -> dict:
    """First call (compile + run) and one warm repeat of the certificate."""
    domain = QUICK_DOMAIN_DEG if quick else PAPER_DOMAIN_DEG
    settings = PruneSettings(min_width=1.0 / 64, chunk=1024) if quick else _default_prune()
    load_start = os.getloadavg()
    log(f"certify: domain {domain}, min width {settings.min_width} deg ...")
    first, first_s = _once(aero, P, domain, settings)
    warm, warm_s = _once(aero, P, domain, settings)
    log(f"certify: first call {first_s:.1f} s, warm {warm_s:.1f} s, "
        f"{warm['n_unique']} unique, {warm['undecided_area_deg2']:.3g} deg² undecided")
    return {"domain_deg": list(domain), "min_width_deg": settings.min_width,
            "chunk": settings.chunk, "first_call_s": first_s, "warm_s": warm_s,
            "compile_s": max(first_s - warm_s, 0.0), "result": warm,
            "load_average_start": list(load_start), "load_average_end": list(os.getloadavg()),
            "target_s": TARGET_S}
