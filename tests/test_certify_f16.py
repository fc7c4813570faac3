"""The interval certificate of the F-16 reduced model (eqscan.certify.f16, .run): enclosures of
the build-up and of σ_q, σ_r hold the scan model's point values and shrink at order 1; the
paper's case certifies the scan's equilibria in a window around them and nothing else; a
deliberately narrowed enclosure makes the certificate contradict the scan.

Every call goes through boxes in batches of 2048 (= 2 × the default chunk 1024), the shape
``eqscan certify`` compiles, so the tests share one set of compilations.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from eqscan.certify import f16
from eqscan.certify.prune import UNDECIDED, UNIQUE, Enclosure, branch_and_prune, make_step
from eqscan.certify.interval import Interval
from eqscan.certify.run import CertifyResult, CertifySettings, initial_tiling, match_equilibria
from eqscan.io.certify_file import read_certify
from eqscan.io.scan_file import read_equilibria
from eqscan.model.aero import coefficients
from eqscan.model.eom import Controls, lef_equilibrium_deg

pytestmark = pytest.mark.slow
N_BOXES = 2048
U0 = Controls(*(jnp.float64(0.0),) * 3)
RNG = np.random.default_rng(1717)


@pytest.fixture(scope="module")
def case(aero, aircraft):
    P = aircraft.nondim(0.0)
    return aero, P, f16.build_problem(aero, P, U0)


def _sub_boxes(aero, frac, seed=5):
    """N_BOXES boxes, each a fraction ``frac`` of a tile of the initial tiling (so inside one
    cell of every table), at random places in α −10…85°, β −30…30°."""
    rng = np.random.default_rng(seed)
    lo, hi, _ = initial_tiling(aero, (-10.0, 85.0, -30.0, 30.0))
    k = rng.integers(0, lo.shape[0], N_BOXES)
    w = (hi - lo)[k]
    start = lo[k] + rng.uniform(0, 1 - frac, (N_BOXES, 2)) * w
    return start, start + frac * w, rng.integers(0, 2, N_BOXES).astype(np.int32)


def _points(lo, hi, m=16):
    return lo[:, None, :] + RNG.uniform(size=(lo.shape[0], m, 2)) * (hi - lo)[:, None, :]


def test_build_up_enclosure_holds_point_coefficients(case):
    """Every coefficient of the build-up (base and rate terms, flap at its equilibrium) over
    a box holds the model's point value (eqscan.model.aero.coefficients) at 16 random
    points of each of 2048 boxes."""
    aero, P, prob = case
    lo, hi, _ = _sub_boxes(aero, 0.3)
    c, inside = f16._tables_stage(prob, jnp.asarray(lo), jnp.asarray(hi))
    assert bool(np.all(np.asarray(inside)))
    pts = np.deg2rad(_points(lo, hi))
    lef = lef_equilibrium_deg(P, pts[..., 0])[1]
    ref = coefficients(aero, pts[..., 0], pts[..., 1], 0.0, 0.0, 0.0, lef, P.x_cg, 1.0 / P.A)
    for name in ("Cy0", "Cz0", "Cl0", "Cm0", "Cn0", "Czq", "Cmq", "Cyp", "Cyr", "Clp", "Clr",
                 "Cnp", "Cnr"):
        v = np.asarray(getattr(ref, name))
        enc = c[name].value
        tol = 1e-12 * (1 + np.abs(v))           # the point evaluation's own rounding
        assert np.all(v >= np.asarray(enc.lo)[:, None] - tol), name
        assert np.all(v <= np.asarray(enc.hi)[:, None] + tol), name


def _sigma_checks(case, lo, hi, label):
    aero, P, prob = case
    enc = f16.sigma_enclosure(prob, jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(label))
    pts = _points(lo, hi)
    sq, sr, delta, p = (np.asarray(x) for x in f16.sigma_points(
        aero, P, U0, pts[..., 0], pts[..., 1], np.broadcast_to(label[:, None], pts.shape[:2])))
    # where the root may be unbounded the enclosure is of the homogeneous form σ/p̂²
    unbounded = (np.asarray(enc.reason) & f16.REASON_ROOT_UNBOUNDED) != 0
    scale = np.where(unbounded[:, None], 1.0 / p**2, 1.0)[..., None]
    return enc, np.stack([sq, sr], -1) * scale, delta


def test_sigma_enclosure_holds_point_values(case):
    """σ_q, σ_r of the box's root over a box hold the scan model's values at every sampled
    point where that root is real (Δ ≥ 0), at 16 random points of each of 2048 boxes (σ/p̂²,
    the homogeneous form, where the box may hold an unbounded root, near β = 0)."""
    aero, _, _ = case
    lo, hi, label = _sub_boxes(aero, 0.1)
    enc, sigma, delta = _sigma_checks(case, lo, hi, label)
    Flo, Fhi = np.asarray(enc.F.lo), np.asarray(enc.F.hi)
    real = (delta >= 0) & np.all(np.isfinite(sigma), -1)
    assert real.mean() > 0.3                     # the check covers a good part of the boxes
    tol = 1e-11 * (1 + np.abs(sigma))
    assert np.all((sigma >= Flo[:, None, :] - tol) | ~real[..., None])
    assert np.all((sigma <= Fhi[:, None, :] + tol) | ~real[..., None])
    # boxes proved empty (Δ < 0 everywhere) hold no sampled point with a real root
    assert not np.any(np.asarray(enc.empty)[:, None] & (delta > 0))


def test_sigma_enclosure_width_is_first_order(case):
    """Halving the boxes (smooth ones, same corner) halves the width of the σ enclosures:
    the natural interval extension is O(h), the table enclosures inside it O(h²) in excess."""
    aero, _, _ = case
    widths = []
    for frac in (0.2, 0.1, 0.05):
        lo, hi, label = _sub_boxes(aero, frac, seed=9)
        enc, _, _ = _sigma_checks(case, lo, hi, label)
        widths.append((np.asarray(enc.F.hi - enc.F.lo), np.asarray(enc.smooth)))
    ok = widths[0][1] & widths[1][1] & widths[2][1]
    assert ok.sum() > 200
    for (w1, _), (w2, _) in zip(widths[:-1], widths[1:]):
        ratio = np.median(w1[ok] / w2[ok], axis=0)
        assert np.all((ratio > 1.6) & (ratio < 2.6)), ratio


WINDOW_DEG = (30.0, 40.0, -20.0, 16.0)     # tests/_small.py's scan window: A, B, C, D inside


@pytest.fixture(scope="module")
def cli_file(tmp_path_factory):
    """``eqscan certify`` on the small scan window: one file with /scan and /certify."""
    from _small import small_sets

    from eqscan.cli import main
    out = tmp_path_factory.mktemp("certify") / "cert.h5"
    assert main(["certify", "configs/paper.toml", "-o", str(out), "-q", *small_sets()]) == 0
    return out


def test_window_certifies_exactly_the_scan_equilibria(cli_file):
    """``eqscan certify`` on the window α 30…40°, β −20…16° of the paper's case: the scan
    (in the same file) finds four equilibria (A–D); the certificate has exactly one unique
    box holding each, no other unique box, no contradiction; the boxes tile the window for
    both roots; undecided boxes without a reason bit are at the minimal width; the figure
    is drawn beside the file."""
    eq, c = read_equilibria(cli_file), read_certify(cli_file)
    assert len(eq["root"]) == 4
    assert c["cases"]["n_unique"].tolist() == [4]
    assert c["cases"]["contradictions"].tolist() == [0]
    assert np.all(c["scan_match"]["unique_row"] >= 0)
    assert sorted(c["equilibria"]["scan_index"].tolist()) == [0, 1, 2, 3]
    e = c["equilibria"]
    for k, row in enumerate(e["scan_index"]):          # the Krawczyk box holds the scan's point
        assert e["root"][k] == eq["root"][row]
        assert e["k_alpha_lo_deg"][k] <= eq["alpha_deg"][row] <= e["k_alpha_hi_deg"][k]
        assert e["k_beta_lo_deg"][k] <= eq["beta_deg"][row] <= e["k_beta_hi_deg"][k]
    b = c["boxes"]
    area = (b["alpha_hi_deg"] - b["alpha_lo_deg"]) * (b["beta_hi_deg"] - b["beta_lo_deg"])
    for root in (1, 2):
        assert area[b["root"] == root].sum() == pytest.approx(10.0 * 36.0, rel=1e-12)
    bare = (b["status"] == UNDECIDED) & (b["reason"] == 0)
    width = np.maximum(b["alpha_hi_deg"] - b["alpha_lo_deg"], b["beta_hi_deg"] - b["beta_lo_deg"])
    assert np.all(width[bare] <= CertifySettings().prune.min_width)
    png = cli_file.with_name(cli_file.stem + "_figures") / "certify.png"
    assert png.stat().st_size > 10_000


def _narrowed(prob, lo, hi, label) -> Enclosure:
    """σ enclosures shrunk to 1e-3 of their width about their centre: no longer enclosures."""
    e = f16.sigma_enclosure(prob, lo, hi, label)
    mid, half = e.F.mid, 5e-4 * e.F.width
    return e._replace(F=Interval(mid - half, mid + half))


def test_narrowed_enclosure_contradicts_the_scan(case, cli_file):
    """With σ's enclosures narrowed, boxes holding the scan's equilibria are excluded: the
    match against the scan reports contradictions (the sound run in the file has none)."""
    aero, _, prob = case
    lo, hi, label = initial_tiling(aero, WINDOW_DEG)
    boxes = branch_and_prune(make_step(_narrowed), prob, lo, hi, label, CertifySettings().prune)
    eq = read_equilibria(cli_file)
    bad = match_equilibria(CertifyResult(np.zeros(3), WINDOW_DEG, boxes, 0.0, 0.0),
                           eq["alpha_deg"], eq["beta_deg"], eq["root"])
    assert read_certify(cli_file)["cases"]["contradictions"].tolist() == [0]
    assert len(bad["contradiction"]) > 0
    assert np.sum(boxes.status == UNIQUE) < 4
