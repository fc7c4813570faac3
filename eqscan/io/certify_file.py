"""HDF5 layout of the interval certificate (group ``/certify``), written and read back.

::

    /certify                     attrs: eqscan_kind = "certify", statement, n_cases,
                                 settings_json, timing (JSON)
      case (case)                dimension scale
      da_deg, de_deg, dr_deg (case)
      n_unique (case)            certified equilibria (Krawczyk), both roots
      undecided_area_deg2 (case) area of the undecided boxes, both roots
      complete (case)            uint8: every scan equilibrium certified, nothing else, no
                                 undecided box
      contradictions (case)      scan equilibria inside an excluded box (0 for a sound run)
      boxes/                     table (row): case, root, alpha/beta lo/hi (deg), status
                                 (flag_values/meanings), reason (flag_masks/meanings)
      equilibria/                table: case, root, alpha_deg, beta_deg (centre of K ∩ X),
                                 k_alpha/beta_lo/hi (deg), scan_index (−1: not in the scan)
      scan_match/                table: case, scan_index, unique_row (−1: none),
                                 in_undecided (uint8)

The reader needs only h5py and numpy.
"""

from __future__ import annotations

import json

import h5py
import numpy as np

from eqscan.certify.f16 import REASON_MEANINGS
from eqscan.certify.prune import REASON_BUDGET, STATUS_MEANINGS, UNIQUE
from eqscan.io.hdf5 import (flag_meanings, make_dimension, read_group, set_attrs, write_array,
                            write_json_attr, write_mask, write_table)

GROUP = "certify"
STATEMENT = ("For the zero-gravity reduced model (v = 1, C_W = 0, h = 0, flap at equilibrium) "
             "with the fitted tables at the given controls and parameters: boxes with status "
             "excluded_* hold no zero of (sigma_q, sigma_r) for their root; each unique box "
             "holds exactly one; undecided boxes are not decided. Not covered: the tables "
             "themselves (data error), the complete model at C_W > 0, points outside the domain.")
_REASONS = {**REASON_MEANINGS, REASON_BUDGET: "box_budget_reached"}


def _box_columns(case, r) -> dict:
    b = r.boxes
    return {"case": (np.full(len(b.status), case, np.int64), "1", "case index"),
            "root": (b.label.astype(np.int64) + 1, "1", "root of Eq. (18), 1 or 2"),
            "alpha_lo_deg": (b.lo[:, 0], "deg", "box lower angle of attack"),
            "alpha_hi_deg": (b.hi[:, 0], "deg", "box upper angle of attack"),
            "beta_lo_deg": (b.lo[:, 1], "deg", "box lower sideslip"),
            "beta_hi_deg": (b.hi[:, 1], "deg", "box upper sideslip"),
            "status": (b.status.astype(np.int64), "1", "decision on the box"),
            "reason": (b.reason.astype(np.int64), "1", "why a formula may fail on the box")}


def _concat(rows: list[dict]) -> dict:
    return {k: (np.concatenate([r[k][0] for r in rows]), *rows[0][k][1:]) for k in rows[0]}


def write_certify(root: h5py.Group, results: list, matches: list[dict], settings: dict) -> h5py.Group:
    """Write the certificates (one :class:`~eqscan.certify.run.CertifyResult` per case)
    with their :func:`~eqscan.certify.run.match_equilibria` dicts (scan indices global)."""
    g = root.create_group(GROUP)
    n = len(results)
    make_dimension(g, "case", np.arange(n, dtype=np.int64), "1", "case index")
    u = np.array([r.controls_deg for r in results]).reshape(n, 3)
    for i, name in enumerate(("da_deg", "de_deg", "dr_deg")):
        write_array(g, name, u[:, i], units="deg", long_name=name[:2] + " deflection", dims=("case",))
    write_array(g, "n_unique", np.array([len(r.unique()["box"]) for r in results]), units="1",
                long_name="certified equilibria (unique boxes)", dims=("case",))
    write_array(g, "undecided_area_deg2", np.array([r.undecided_area_deg2() for r in results]),
                units="deg2", long_name="area of the undecided boxes (both roots)", dims=("case",))
    write_mask(g, "complete", np.array([m["complete"] for m in matches]), {0: "false", 1: "true"},
               long_name="scan equilibria certified, nothing else, nothing undecided", dims=("case",))
    write_array(g, "contradictions", np.array([len(m["contradiction"]) for m in matches]),
                units="1", long_name="scan equilibria inside an excluded box", dims=("case",))
    boxes = write_table(g, "boxes", _concat([_box_columns(k, r) for k, r in enumerate(results)]))
    codes = sorted(STATUS_MEANINGS)
    set_attrs(boxes["status"], {"flag_values": np.asarray(codes, np.uint8),
                                "flag_meanings": " ".join(STATUS_MEANINGS[c] for c in codes)})
    masks = sorted(_REASONS)
    set_attrs(boxes["reason"], {"flag_masks": np.asarray(masks, np.int64),
                                "flag_meanings": " ".join(_REASONS[m] for m in masks)})
    _write_equilibria(g, results, matches)
    set_attrs(g, {"eqscan_kind": "certify", "statement": STATEMENT, "n_cases": n})
    write_json_attr(g, "settings_json", settings)
    write_json_attr(g, "timing", [{"build_s": r.build_s, "prune_s": r.prune_s,
                                   "generations": r.boxes.generations,
                                   "boxes_evaluated": r.boxes.n_evaluated} for r in results])
    return g


def _write_equilibria(g, results, matches) -> None:
    rows, scan_rows = [], []
    for k, (r, m) in enumerate(zip(results, matches)):
        c = r.unique()
        rows.append({"case": (np.full(len(c["box"]), k, np.int64), "1", "case index"),
                     "root": (c["root"].astype(np.int64), "1", "root of Eq. (18), 1 or 2"),
                     "alpha_deg": (c["alpha_deg"], "deg", "centre of the Krawczyk box"),
                     "beta_deg": (c["beta_deg"], "deg", "centre of the Krawczyk box"),
                     "k_alpha_lo_deg": (c["k_lo"][:, 0], "deg", "Krawczyk box, lower alpha"),
                     "k_alpha_hi_deg": (c["k_hi"][:, 0], "deg", "Krawczyk box, upper alpha"),
                     "k_beta_lo_deg": (c["k_lo"][:, 1], "deg", "Krawczyk box, lower beta"),
                     "k_beta_hi_deg": (c["k_hi"][:, 1], "deg", "Krawczyk box, upper beta"),
                     "scan_index": (m["certified_scan_index"], "1",
                                    "row of /scan/equilibria it holds, -1 = none")})
        ns = len(m["scan_unique_box"])
        scan_rows.append({"case": (np.full(ns, k, np.int64), "1", "case index"),
                          "scan_index": (np.asarray(m["scan_index"], np.int64), "1",
                                         "row of /scan/equilibria"),
                          "unique_row": (_unique_rows(r, m["scan_unique_box"]), "1",
                                         "row of certify/equilibria holding it, -1 = none"),
                          "in_undecided": (np.asarray(m["scan_in_undecided"], bool), "1",
                                           "lies in an undecided box")})
    write_table(g, "equilibria", _concat(rows))
    write_table(g, "scan_match", _concat(scan_rows))


def _unique_rows(result, boxes) -> np.ndarray:
    order = {int(b): i for i, b in enumerate(result.unique()["box"])}
    return np.array([order.get(int(b), -1) for b in boxes], dtype=np.int64)


def read_certify(path_or_group) -> dict:
    """``{"attrs", "cases", "boxes", "equilibria", "scan_match", "status_meanings",
    "reason_meanings"}`` as plain arrays."""
    tree = read_group(path_or_group, GROUP)
    tab = lambda name: {k: v for k, v in tree["groups"][name]["arrays"].items() if k != "row"}
    attrs = dict(tree["attrs"])
    for key in ("settings_json", "timing"):
        attrs[key] = json.loads(attrs[key])
    box_attrs = tree["groups"]["boxes"]["array_attrs"]
    reasons = dict(zip(np.atleast_1d(box_attrs["reason"]["flag_masks"]).tolist(),
                       box_attrs["reason"]["flag_meanings"].split()))
    cases = {k: v for k, v in tree["arrays"].items() if k != "case"}
    return {"attrs": attrs, "cases": cases, "boxes": tab("boxes"), "equilibria": tab("equilibria"),
            "scan_match": tab("scan_match"), "status_meanings": flag_meanings(box_attrs["status"]),
            "reason_meanings": reasons, "unique_code": UNIQUE}
