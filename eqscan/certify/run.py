"""The certificate of the zero-gravity equilibria for one control vector, and its match
to the scan's equilibria.

:func:`certify_case` tiles the α–β domain along every cell edge of the fitted tables (so no
box straddles a polynomial piece), gives each tile both root labels, and runs the branch and
prune (:mod:`eqscan.certify.prune`) on the F-16 enclosure (:mod:`eqscan.certify.f16`).
:func:`match_equilibria` pairs the unique boxes with the scan's equilibria: a scan
equilibrium inside an *excluded* box would contradict the certificate and is reported as such.
"""

from __future__ import annotations

import dataclasses
import time

import jax.numpy as jnp
import numpy as np

from eqscan._settings import ConfigError, check_settings, setting
from eqscan.certify.cells import axis_cells
from eqscan.certify.f16 import build_problem, sigma_enclosure
from eqscan.certify.prune import (UNDECIDED, UNIQUE, PruneResult, PruneSettings,
                                  branch_and_prune, make_step)
from eqscan.model.aero import AeroModel
from eqscan.model.aircraft import NondimParams
from eqscan.model.eom import Controls

F16_STEP = make_step(sigma_enclosure)     # jitted lazily; one compilation per table fit


def _default_prune() -> PruneSettings:
    """Boxes down to 0.001 deg: the Krawczyk box of equilibrium D (TP-1538 fit, u = 0) is
    0.002 deg by 4e-5 deg (an ill-conditioned Jacobian), so 1/64 deg leaves it undecided."""
    return PruneSettings(min_width=1e-3, chunk=1024)


@dataclasses.dataclass(frozen=True)
class CertifySettings:
    """The interval certificate of the zero-gravity equilibria (``[certify]``)."""

    domain_deg: tuple[float, ...] = setting(
        (), unit="deg", doc="(α_min, α_max, β_min, β_max) of the certified domain; empty: "
        "the scan grid's range")
    prune: PruneSettings = dataclasses.field(default_factory=_default_prune)

    def __post_init__(self):
        check_settings(self, "certify.")
        d = self.domain_deg
        if d and (len(d) != 4 or not (d[0] < d[1] and d[2] < d[3])):
            raise ConfigError(f"certify.domain_deg = {list(d)!r}: expected [] or "
                              f"[alpha_min, alpha_max, beta_min, beta_max] with min < max")


@dataclasses.dataclass(frozen=True)
class CertifyResult:
    """Boxes of one control vector (labels 0 → p₁, 1 → p₂) and timing (s)."""

    controls_deg: np.ndarray
    domain_deg: tuple[float, float, float, float]
    boxes: PruneResult
    build_s: float
    prune_s: float

    def undecided_area_deg2(self) -> float:
        return self.boxes.area(UNDECIDED)

    def unique(self) -> dict[str, np.ndarray]:
        """The certified equilibria: root 1/2, Krawczyk box and its centre (deg)."""
        b = self.boxes
        sel = np.flatnonzero(b.status == UNIQUE)
        k_lo, k_hi = np.maximum(b.k_lo[sel], b.lo[sel]), np.minimum(b.k_hi[sel], b.hi[sel])
        return dict(box=sel, root=b.label[sel] + 1, k_lo=k_lo, k_hi=k_hi,
                    alpha_deg=0.5 * (k_lo[:, 0] + k_hi[:, 0]),
                    beta_deg=0.5 * (k_lo[:, 1] + k_hi[:, 1]))


def initial_tiling(aero: AeroModel, domain_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tiles (lo, hi (2T, 2), label) of the domain (α_min, α_max, β_min, β_max) cut at every
    cell edge of ALPHA1, ALPHA2 and BETA1 (holds included), both root labels."""
    a0, a1, b0, b1 = domain_deg

    def cuts(axes, lo, hi):
        e = np.concatenate([np.asarray(axis_cells(ax).edges) for ax in axes])
        return np.unique(np.concatenate([[lo, hi], e[(e > lo) & (e < hi)]]))

    ea, eb = cuts((aero.alpha1, aero.alpha2), a0, a1), cuts((aero.beta1,), b0, b1)
    A0, B0 = np.meshgrid(ea[:-1], eb[:-1], indexing="ij")
    A1, B1 = np.meshgrid(ea[1:], eb[1:], indexing="ij")
    lo = np.stack([A0.ravel(), B0.ravel()], 1)
    hi = np.stack([A1.ravel(), B1.ravel()], 1)
    n = lo.shape[0]
    return np.concatenate([lo, lo]), np.concatenate([hi, hi]), np.repeat([0, 1], n)


def certify_case(aero: AeroModel, P: NondimParams, controls_deg, domain_deg,
                 settings: PruneSettings = PruneSettings(), progress=None) -> CertifyResult:
    """Branch and prune of σ_q = σ_r = 0 (both roots) over the domain at the controls."""
    u3 = np.asarray(controls_deg, float)
    t0 = time.perf_counter()
    prob = build_problem(aero, P, Controls(*(jnp.float64(x) for x in u3)))
    t1 = time.perf_counter()
    lo, hi, label = initial_tiling(aero, domain_deg)
    boxes = branch_and_prune(F16_STEP, prob, lo, hi, label, settings, progress)
    return CertifyResult(u3, tuple(float(x) for x in domain_deg), boxes, t1 - t0,
                         time.perf_counter() - t1)


def match_equilibria(result: CertifyResult, alpha_deg, beta_deg, root, tol_deg=1e-9,
                     scan_index=None) -> dict:
    """Pair the scan's equilibria (deg, root 1/2) with the certificate's boxes.

    Returns, per scan equilibrium, the unique box holding it (−1: none) and the status of
    whether it lies in an undecided box, per certified equilibrium the
    scan equilibrium it holds (−1: none), and ``contradiction``: scan equilibria inside an
    excluded box (must be empty for a correct certificate).
    """
    b = result.boxes
    alpha_deg, beta_deg = np.asarray(alpha_deg, float), np.asarray(beta_deg, float)
    r = np.asarray(root)
    inside = ((alpha_deg[:, None] >= b.lo[None, :, 0] - tol_deg)
              & (alpha_deg[:, None] <= b.hi[None, :, 0] + tol_deg)
              & (beta_deg[:, None] >= b.lo[None, :, 1] - tol_deg)
              & (beta_deg[:, None] <= b.hi[None, :, 1] + tol_deg)
              & (b.label[None, :] + 1 == r[:, None]))
    uniq = inside & (b.status[None, :] == UNIQUE)
    scan_box = np.where(uniq.any(1), np.argmax(uniq, 1), -1)
    excluded = inside & (b.status[None, :] < UNIQUE)
    undecided = inside & (b.status[None, :] == UNDECIDED)
    cert = result.unique()
    ids = np.arange(len(r)) if scan_index is None else np.asarray(scan_index)
    cert_scan = np.array([int(ids[np.flatnonzero(scan_box == k)[0]]) if np.any(scan_box == k)
                          else -1 for k in cert["box"]], dtype=np.int64)
    a0, a1, b0, b1 = result.domain_deg
    in_domain = ((alpha_deg >= a0) & (alpha_deg <= a1) & (beta_deg >= b0) & (beta_deg <= b1))
    return dict(scan_index=np.arange(len(r)) if scan_index is None else np.asarray(scan_index),
                scan_in_domain=in_domain,
                scan_unique_box=scan_box, scan_in_undecided=undecided.any(1),
                contradiction=np.flatnonzero(excluded.any(1) & ~uniq.any(1)),
                certified_scan_index=cert_scan,
                complete=bool(np.all((scan_box >= 0) | ~in_domain) and np.all(cert_scan >= 0)
                              and result.undecided_area_deg2() == 0.0))
