"""The ``certify`` stage of a study: the interval certificate (docs/certify.md) of every
control vector of every case, matched to the scan's equilibria.

The scan's equilibria come from this run's scan stage or from the scan file given as
``--seeds``; each is placed in the certificate's box of its root (a scan equilibrium in an
excluded box is a contradiction). :func:`write_certify_stage` puts ``/certify`` into the
result file beside ``/scan``.
"""

from __future__ import annotations

import logging
import sys
import time

import numpy as np

from eqscan._settings import settings_to_dict
from eqscan.certify.run import certify_case, match_equilibria
from eqscan.io.certify_file import write_certify
from eqscan.io.result_check import reading
from eqscan.io.scan_file import read_seeds

log = logging.getLogger(__name__)


def scan_equilibria(scan, seeds) -> tuple[np.ndarray, dict] | None:
    """(controls (K, 3), equilibria with y (N, 7), root, control_index) of this run's scan
    (a :class:`~eqscan.results.ScanEquilibria`), else of the scan file ``seeds``, else None."""
    if scan is not None:
        return scan.controls_deg, scan.equilibria
    if seeds is None:
        return None
    with reading(seeds):
        return read_seeds(seeds)


def domain_of(config) -> tuple[float, float, float, float]:
    """``certify.domain_deg``, or the scan grid's range when it is empty."""
    if config.certify.domain_deg:
        return tuple(float(x) for x in config.certify.domain_deg)
    g = config.scan.grid
    return (g.alpha_min_deg, g.alpha_max_deg, g.beta_min_deg, g.beta_max_deg)


def run_certify_stage(cases, scan_eq, quiet: bool, aero_for) -> tuple[list, list, dict]:
    """Certificates (case-major over the control vectors, as the scan stacks them) and their
    match to ``scan_eq`` (see :func:`scan_equilibria`; None: nothing to match).
    ``aero_for(config)`` gives the fitted model of a case's configuration."""
    results, matches = [], []
    for config in (c.config for c in cases):
        aero, P = aero_for(config), config.aircraft.nondim(0.0)
        for u in config.controls.vectors():
            k = len(results)
            t0 = time.perf_counter()
            res = certify_case(aero, P, u, domain_of(config), config.certify.prune,
                               None if quiet else _progress(k, t0))
            results.append(res)
            matches.append(_match(res, scan_eq, k))
            log.info("certify %d: %d unique, %.3g deg² undecided, %d contradiction(s) (%.1f s)",
                     k, len(res.unique()["box"]), res.undecided_area_deg2(),
                     len(matches[-1]["contradiction"]), time.perf_counter() - t0)
    return results, matches, settings_to_dict(cases[0].config.certify)


def _progress(k: int, t0: float):
    def report(generation: int, live: int) -> None:
        print(f"certify {k + 1}: generation {generation}, {live} boxes "
              f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    return report


def _match(result, scan_eq, k: int) -> dict:
    if scan_eq is None:
        sel = np.zeros(0, np.int64)
        y, root = np.zeros((0, 7)), np.zeros(0, np.int64)
    else:
        eq = scan_eq[1]
        sel = np.flatnonzero(np.asarray(eq["control_index"]) == k)
        y, root = np.asarray(eq["y"])[sel], np.asarray(eq["root"])[sel]
    return match_equilibria(result, np.rad2deg(y[:, 0]), np.rad2deg(y[:, 1]), root,
                            scan_index=sel)


def write_certify_stage(f, certify) -> None:
    """``/certify`` of :func:`run_certify_stage`'s result into the open result file."""
    write_certify(f, *certify)
