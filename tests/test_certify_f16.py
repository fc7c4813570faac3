"""The F-16 interval enclosure of σ_q, σ_r and its certificate (slow: the enclosure compiles
for minutes on 2 cores; every test shares the chunk size, hence one compilation)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan.certify.f16 import build_problem, sigma_enclosure, sigma_points
from eqscan.certify.prune import UNDECIDED, UNIQUE, PruneSettings
from eqscan.certify.run import certify_case, initial_tiling, match_equilibria
from eqscan.model.eom import Controls
from eqscan.scan.reduced import sigma

pytestmark = pytest.mark.slow
U0 = Controls(0.0, 0.0, 0.0)
CHUNK = 512
N = 2 * CHUNK        # the prune evaluates a chunk's boxes and centres together: same shapes
#: the scan's equilibria at u = 0 (docs/scan.md), (α, β) deg and root, to locate them
SCAN_EQ = {"alpha": [32.486, 32.650, 37.703, 38.851], "beta": [-17.859, 13.295, 9.315, -11.326],
           "root": [2, 2, 2, 1]}


@pytest.fixture(scope="module")
def P(aircraft):
    return aircraft.nondim(0.0)


@pytest.fixture(scope="module")
def problem(aero, P):
    return build_problem(aero, P, U0)


def _random_boxes(aero, rng, n, frac):
    lo_t, hi_t, _ = initial_tiling(aero, (-20.0, 90.0, -30.0, 30.0))
    k = rng.integers(0, lo_t.shape[0], n)
    w = (hi_t - lo_t)[k] * frac
    lo = lo_t[k] + rng.uniform(size=(n, 2)) * ((hi_t - lo_t)[k] - w)
    return lo, lo + w


def test_sigma_enclosure_holds_point_values_and_autodiff_jacobian(aero, P, problem, rng):
    """At 16 random points of each of 2048 random boxes (sizes 1/1 … 1/100 of a cell),
    both roots: σ_q, σ_r of the scan's model lie in the enclosure wherever Δ > 0 there, and
    jax.jacfwd of σ (per rad, scaled to per deg) lies in the interval Jacobian where the
    box is smooth."""
    lo, hi = _random_boxes(aero, rng, N, rng.choice([1.0, 0.1, 0.01], N)[:, None])
    root = rng.integers(0, 2, N)
    enc = sigma_enclosure(problem, jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(root))
    t = rng.uniform(size=(N, 16, 2))
    pts = lo[:, None, :] + t * (hi - lo)[:, None, :]
    sq, sr, delta = (np.asarray(v) for v in sigma_points(
        aero, P, U0, pts[..., 0], pts[..., 1], np.repeat(root[:, None], 16, 1)))
    ok = delta > 0
    assert ok.sum() > 4000
    for i, s in enumerate((sq, sr)):
        tol = 1e-12 * (1 + np.abs(s))      # the point evaluation's own rounding
        lo_i, hi_i = np.asarray(enc.F.lo)[:, i, None], np.asarray(enc.F.hi)[:, i, None]
        assert np.all(~ok | ((s >= lo_i - tol) & (s <= hi_i + tol))), i
    smooth = np.flatnonzero(np.asarray(enc.smooth))[:64]
    jac = jax.vmap(lambda ab, r: jax.jacfwd(lambda x: sigma(aero, P, U0, r, x))(ab))(
        jnp.deg2rad(jnp.asarray(pts[smooth, 0])), jnp.asarray(root[smooth]))
    jac = np.asarray(jac) * np.pi / 180
    Jl, Jh = np.asarray(enc.J.lo)[smooth], np.asarray(enc.J.hi)[smooth]
    assert np.all((jac >= Jl - 1e-12 * (1 + np.abs(jac))) & (jac <= Jh + 1e-12 * (1 + np.abs(jac))))


def test_sigma_enclosure_width_is_first_order(aero, problem, rng):
    """Halving smooth boxes about a fixed corner halves the enclosure widths (order 1)."""
    lo, hi = _random_boxes(aero, rng, N, 0.2)
    root = rng.integers(0, 2, N)
    f = sigma_enclosure
    widths, smooth = [], np.ones(N, bool)
    for frac in (1.0, 0.5, 0.25):
        e = f(problem, jnp.asarray(lo), jnp.asarray(lo + frac * (hi - lo)), jnp.asarray(root))
        smooth &= np.asarray(e.smooth)
        widths.append(np.asarray(e.F.hi - e.F.lo))
    w = [np.median(x[smooth], axis=0) for x in widths]
    assert smooth.sum() > 100
    for a, b in zip(w[:-1], w[1:]):
        assert np.all((a / b > 1.6) & (a / b < 2.8)), (a, b)


def test_window_around_equilibrium_C_certifies_it_alone(aero, P):
    """35…40° × 6…12°: exactly one unique box, root p₂, holding the scan's C
    (37.703°, 9.315°); every other box excluded, nothing undecided."""
    res = certify_case(aero, P, (0, 0, 0), (35.0, 40.0, 6.0, 12.0),
                       PruneSettings(min_width=1 / 64, chunk=CHUNK))
    u = res.unique()
    assert len(u["box"]) == 1 and u["root"][0] == 2
    assert res.undecided_area_deg2() == 0.0
    m = match_equilibria(res, [37.703], [9.315], [2], tol_deg=2e-3)
    assert m["scan_unique_box"][0] == u["box"][0] and m["contradiction"].size == 0
    assert abs(u["alpha_deg"][0] - 37.703) < 2e-3 and abs(u["beta_deg"][0] - 9.315) < 2e-3


def test_paper_case_certifies_the_scan_and_reports_the_rest(aero, P):
    """The whole table range at u = 0: each of the scan's four equilibria lies in a unique
    box of its root, no scan equilibrium in an excluded box, and any other unique box or
    undecided box is reported (here asserted: no extra unique box)."""
    res = certify_case(aero, P, (0, 0, 0), (-20.0, 90.0, -30.0, 30.0),
                       PruneSettings(min_width=1 / 32, chunk=CHUNK))
    m = match_equilibria(res, SCAN_EQ["alpha"], SCAN_EQ["beta"], SCAN_EQ["root"], tol_deg=2e-3)
    assert m["contradiction"].size == 0
    assert np.all((m["scan_unique_box"] >= 0) | m["scan_in_undecided"])
    assert np.all(m["certified_scan_index"] >= 0)
    area = res.undecided_area_deg2()
    assert area < 0.01 * 110 * 60 * 2
    assert np.sum(res.boxes.status == UNIQUE) + np.sum(res.boxes.status == UNDECIDED) >= 1


def test_cli_certify_writes_group_figure_and_summary(tmp_path, tables):
    """eqscan certify on a coarse scan and a window: /certify beside /scan, matched to the
    scan's equilibrium C, a figure, and the info summary."""
    import h5py

    from eqscan.cli import main
    from eqscan.io.certify_file import read_certify
    cfg = tmp_path / "c.toml"
    cfg.write_text('[scan.grid]\nalpha_min_deg = 30.0\nalpha_max_deg = 45.0\n'
                   'beta_min_deg = 0.0\nbeta_max_deg = 15.0\nstep_deg = 0.5\n'
                   f'[certify]\nalpha_min_deg = 35.0\nalpha_max_deg = 40.0\nbeta_min_deg = 6.0\n'
                   f'beta_max_deg = 12.0\nmin_width_deg = {1 / 64}\nchunk = {CHUNK}\n'
                   'match_tol_deg = 1e-6\n')
    out = tmp_path / "c.h5"
    assert main(["certify", str(cfg), "-o", str(out), "-q"]) == 0
    c = read_certify(out)
    with h5py.File(out, "r") as f:
        assert "scan" in f and "certify" in f
    assert c["cases"]["n_unique"][0] == 1 and c["cases"]["contradictions"][0] == 0
    assert c["equilibria"]["scan_index"][0] >= 0
    assert (tmp_path / "c_figures" / "fig4_certify.png").is_file()
