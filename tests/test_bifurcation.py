"""Bifurcation analysis on the continuation core: normal forms with closed-form answers.

Branch switching (transcritical, pitchfork, symmetry-breaking pitchfork, a loop between two
branch points), user points (UZ), AUTO labels, the first Lyapunov coefficient, fold and
Hopf curves with their cusp, Bogdanov–Takens, zero-Hopf, generalised-Hopf and branch points.
Every located point is compared with its exact location (<= 1e-8); every computed point
solves f = 0.
"""

import dataclasses

import eqscan  # noqa: F401  (float64 first)
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan.continuation import (ContinuationSettings, EndStatus, auto_type, bifurcation_diagram,
                                 continue_branch, continue_fold, continue_hopf, first_lyapunov)


def _rotation(n, seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(n, n)))
    return jnp.asarray(q)


def max_residual(f, xs, ps, args=()):
    res = jax.vmap(lambda x, p: f(x, p, *args))(jnp.asarray(xs), jnp.asarray(ps))
    return float(np.max(np.abs(np.asarray(res))))


# ---------------------------------------------------------------- labels and user points

def test_auto_labels_cover_every_kind_and_reject_unknown():
    assert [auto_type(k) for k in ("fold", "hopf", "branch_point", "user", "cusp",
                                   "bogdanov_takens", "zero_hopf", "generalized_hopf",
                                   "start", "end", "bound")] == \
        ["LP", "HB", "BP", "UZ", "CP", "BT", "ZH", "GH", "EP", "EP", "EP"]
    with pytest.raises(ValueError, match="no AUTO type"):
        auto_type("saddle")


def test_user_values_located_exactly_on_every_crossing():
    s = ContinuationSettings(ds=0.05, ds_max=0.1, lam_min=-1.0, lam_max=1.0, user_lam=(0.1, -0.2))
    b = continue_branch(lambda x, lam: x ** 3 - x + lam, jnp.array([1.3]), -1.0, s)
    uz = b.special_of("user")
    # x^3 - x + lam = 0 has three roots for |lam| < 2/(3 sqrt 3): each value is crossed 3 times
    assert sorted(p.detail["target"] for p in uz) == [-0.2] * 3 + [0.1] * 3
    for p in uz:
        assert p.status == "located" and p.lam == p.detail["target"]
        assert abs(p.x[0] ** 3 - p.x[0] + p.lam) <= 1e-12
        assert b.lam[p.index] <= p.lam <= b.lam[p.index + 1] or b.lam[p.index + 1] <= p.lam <= b.lam[p.index]
    x_at = np.sort([p.x[0] for p in uz if p.lam == 0.1])
    np.testing.assert_allclose(x_at, np.sort(np.roots([1, 0, -1, 0.1]).real), atol=1e-12)


# ---------------------------------------------------------------- branch switching

R3 = _rotation(3, 2)


def pitchfork3(x, lam):
    """Symmetry-breaking pitchfork, rotated: y = R x, y1' = lam y1 - y1^3, y2' = -y2 + y1^2,
    y3' = -y3 + y1 y2. Trivial branch y = 0; side branch y1 = +-sqrt(lam), y2 = lam,
    y3 = y1 lam (asymmetric states y1 -> -y1 on both sides), branch point at lam = 0."""
    y = R3 @ x
    return R3.T @ jnp.stack([lam * y[0] - y[0] ** 3, -y[1] + y[0] ** 2, -y[2] + y[0] * y[1]])


SET_SWITCH = ContinuationSettings(ds=0.05, ds_max=0.1, lam_min=-1.0, lam_max=1.0,
                                  newton_tol=1e-12)


@pytest.fixture(scope="module")
def pitchfork_diagram():
    return bifurcation_diagram(pitchfork3, np.zeros(3), -1.0, SET_SWITCH, depth=2)


def test_pitchfork_located_and_switched_branch_is_exact(pitchfork_diagram):
    d = pitchfork_diagram
    assert len(d.branches) == 2 and d.parent == (-1, 0) and d.level == (0, 1)
    (lam_bp, x_bp, hits), = d.sites
    assert abs(lam_bp) <= 1e-8 and np.max(np.abs(x_bp)) <= 1e-8 and len(hits) == 2
    side = d.branches[1]
    assert max_residual(pitchfork3, side.x, side.lam) <= 1e-10
    y = side.x @ np.asarray(R3).T
    np.testing.assert_allclose(y[:, 0] ** 2, side.lam, atol=1e-10)
    np.testing.assert_allclose(y[:, 1], side.lam, atol=1e-10)
    np.testing.assert_allclose(y[:, 2], y[:, 0] * side.lam, atol=1e-10)
    assert y[:, 0].min() < -0.5 and y[:, 0].max() > 0.5          # both sides of the branch point
    assert side.lam.min() > 0 and side.lam.max() == 1.0
    # the side branch is stable (supercritical pitchfork), the trivial one unstable for lam > 0
    assert np.all(side.stable[side.lam > 1e-3])
    trivial = d.branches[0]
    assert np.all(trivial.n_unstable[trivial.lam > 1e-9] == 1)


def transcritical_pitchfork(x, lam):
    """y1' = y1 (lam - y1) (transcritical at lam = 0), y2' = y2 (y1 - 1/2) - y2^3 (pitchfork
    at y1 = lam = 1/2 on the branch y1 = lam); f = M g(R x)."""
    y = _R2 @ x
    return _M2 @ jnp.stack([y[0] * (lam - y[0]), y[1] * (y[0] - 0.5) - y[1] ** 3])


_R2 = _rotation(2, 3)
_M2 = jnp.array([[1.5, 0.3], [-0.2, 1.0]])


def test_recursive_switching_follows_depth_and_connectivity():
    s = dataclasses.replace(SET_SWITCH, lam_max=1.5)
    d1 = bifurcation_diagram(transcritical_pitchfork, np.zeros(2), -1.0, s, depth=1)
    d2 = bifurcation_diagram(transcritical_pitchfork, np.zeros(2), -1.0, s, depth=2)
    assert len(d1.branches) == 2 and len(d2.branches) == 3
    assert d2.parent == (-1, 0, 1) and d2.level == (0, 1, 2)
    assert [lam for lam, _, _ in d2.sites] == pytest.approx([0.0, 0.5], abs=1e-8)
    for b in d2.branches:
        assert max_residual(transcritical_pitchfork, b.x, b.lam) <= 1e-10
    y1 = d2.branches[1].x @ np.asarray(_R2).T
    np.testing.assert_allclose(y1[:, 0], d2.branches[1].lam, atol=1e-10)   # y1 = lam
    assert d2.branches[1].lam.min() == -1.0 and d2.branches[1].lam.max() == 1.5
    y2 = d2.branches[2].x @ np.asarray(_R2).T
    np.testing.assert_allclose(y2[:, 1] ** 2, d2.branches[2].lam - 0.5, atol=1e-10)
    assert y2[:, 1].min() < -0.5 and y2[:, 1].max() > 0.5
    # BP labels: start branch 1, first switched branch 2 (the one it leaves, the one it meets), last 1
    assert [ty for *_, ty in d2.labels()].count("BP") == 4


def loop(x, lam):
    """x' = x (lam - lam^2 - x^2): the side branch is the circle x^2 + (lam - 1/2)^2 = 1/4,
    a loop between the branch points at lam = 0 and lam = 1 of the trivial branch."""
    return x * (lam - lam ** 2 - x ** 2)


def test_loop_between_two_branch_points_is_one_branch():
    s = dataclasses.replace(SET_SWITCH, lam_min=-0.5, lam_max=1.5, max_steps=300)
    d = bifurcation_diagram(loop, np.zeros(1), -0.5, s, depth=3)
    assert len(d.branches) == 2                     # the circle once, not once per branch point
    circle = d.branches[1]
    assert circle.end_reason.startswith("stop_fn: closed loop")
    np.testing.assert_allclose(circle.x[:, 0] ** 2 + (circle.lam - 0.5) ** 2, 0.25, atol=1e-10)
    assert circle.x[:, 0].min() < -0.49 and circle.x[:, 0].max() > 0.49
    assert [lam for lam, _, _ in d.sites] == pytest.approx([0.0, 1.0], abs=1e-8)
    assert all(len(hits) == 2 for _, _, hits in d.sites) and not d.not_switched


# ---------------------------------------------------------------- first Lyapunov coefficient

def test_l1_matches_guckenheimer_holmes_planar_formula():
    c = dict(fxx=0.4, fxy=-0.3, fyy=0.5, gxx=0.2, gxy=0.6, gyy=-0.7, fxxx=0.3, fxyy=-0.2,
             gxxy=0.1, gyyy=0.4)
    om = 1.5

    def planar(x, lam):
        X, Y = x[0], x[1]
        f = (c["fxx"] / 2 * X ** 2 + c["fxy"] * X * Y + c["fyy"] / 2 * Y ** 2
             + c["fxxx"] / 6 * X ** 3 + c["fxyy"] / 2 * X * Y ** 2)
        g = (c["gxx"] / 2 * X ** 2 + c["gxy"] * X * Y + c["gyy"] / 2 * Y ** 2
             + c["gxxy"] / 2 * X ** 2 * Y + c["gyyy"] / 6 * Y ** 3)
        return jnp.stack([lam * X - om * Y + f, om * X + lam * Y + g])
    # Guckenheimer & Holmes (1983) eq. (3.4.11); l1 = 2 a / omega in Kuznetsov's normalisation
    a = ((c["fxxx"] + c["fxyy"] + c["gxxy"] + c["gyyy"]) / 16
         + (c["fxy"] * (c["fxx"] + c["fyy"]) - c["gxy"] * (c["gxx"] + c["gyy"])
            - c["fxx"] * c["gxx"] + c["fyy"] * c["gyy"]) / (16 * om))
    l1, omega = first_lyapunov(planar, jnp.zeros(2), 0.0, (), 1.0)
    assert abs(omega - om) <= 1e-12 and abs(l1 - 2 * a / om) <= 1e-12
    # the same Hopf point found by continuation carries l1 (hopf_l1 setting)
    s = ContinuationSettings(ds=0.05, ds_max=0.1, lam_min=-0.3, lam_max=0.3, hopf_l1=True)
    hb, = continue_branch(planar, jnp.zeros(2), -0.3, s).special_of("hopf")
    assert abs(hb.lam) <= 1e-10 and abs(hb.detail["l1"] - 2 * a / om) <= 1e-10


# ---------------------------------------------------------------- fold curves

def cusp(x, p):
    """y1' = p1 + p2 y1 - y1^3, y2' = -y2 + y1^2, f = R^T g(R x). Fold curve p2 = 3 y1^2,
    p1 = -2 y1^3; cusp at p = 0, x = 0."""
    y = _R2 @ x
    return _R2.T @ jnp.stack([p[0] + p[1] * y[0] - y[0] ** 3, -y[1] + y[0] ** 2])


def _cusp_start(y1):
    return np.asarray(_R2).T @ np.array([y1, y1 ** 2]), (-2 * y1 ** 3, 3 * y1 ** 2)


SET_CURVE = ContinuationSettings(ds=0.05, ds_max=0.2, lam_min=-1.0, lam_max=4.0)


@pytest.fixture(scope="module")
def cusp_curve():
    return continue_fold(cusp, *_cusp_start(1.0), SET_CURVE)


def test_fold_curve_is_exact_and_cusp_located(cusp_curve):
    c = cusp_curve
    y1 = (c.x @ np.asarray(_R2).T)[:, 0]
    np.testing.assert_allclose(c.p[:, 1], 3 * y1 ** 2, atol=1e-10)
    np.testing.assert_allclose(c.p[:, 0], -2 * y1 ** 3, atol=1e-10)
    assert max_residual(cusp, c.x, c.p) <= 1e-10
    assert np.all(np.min(np.abs(c.eigenvalues), axis=1) <= 1e-10)      # a zero eigenvalue
    assert y1.min() < -1.1 and y1.max() > 1.1 and [q.kind for q in c.special] == ["bound", "cusp", "bound"]
    cp, = c.special_of("cusp")
    assert cp.status == "located" and max(abs(cp.detail["p1"]), abs(cp.detail["p2"])) <= 1e-8
    assert np.max(np.abs(cp.x)) <= 1e-8


def test_fold_curve_from_the_other_end_and_other_steps_gives_same_curve(cusp_curve):
    c = cusp_curve
    assert c.p[0, 1] == c.p[-1, 1] == 4.0                       # both ends on the p2 bound
    s = dataclasses.replace(SET_CURVE, ds=0.02, ds_max=0.07, direction=-1)
    back = continue_fold(cusp, c.x[-1], c.p[-1], s, both_ways=False)
    assert back.branch.end_status == EndStatus.LAM_MAX and back.p[-1, 1] == 4.0   # the other end
    np.testing.assert_allclose(back.x[-1], c.x[0], atol=1e-9)
    np.testing.assert_allclose(back.p[-1], c.p[0], atol=1e-9)
    cp_a, = c.special_of("cusp")
    cp_b, = back.special_of("cusp")
    assert abs(cp_a.detail["p1"] - cp_b.detail["p1"]) <= 1e-10
    assert abs(cp_a.detail["p2"] - cp_b.detail["p2"]) <= 1e-10
    # the same curve: every point of the backward run lies on p1 = -2 sign(y1) (p2 / 3)^(3/2)
    y1 = (back.x @ np.asarray(_R2).T)[:, 0]
    np.testing.assert_allclose(back.p[:, 0], -2 * np.sign(y1) * (back.p[:, 1] / 3) ** 1.5, atol=1e-9)
    assert len(back) > len(c)                                   # smaller steps, more points


def bt(x, p):
    """Bogdanov–Takens normal form x' = y, y' = p1 + p2 x + x^2 - x y: fold curve
    p1 = p2^2 / 4 (x = -p2 / 2), Hopf curve p1 = 0, p2 < 0 (x = 0, omega^2 = -p2), BT at 0."""
    return jnp.stack([x[1], p[0] + p[1] * x[0] + x[0] ** 2 - x[0] * x[1]])


SET_BT = ContinuationSettings(ds=0.05, ds_max=0.2, lam_min=-1.0, lam_max=1.0)


def test_bogdanov_takens_on_fold_and_hopf_curves():
    fold = continue_fold(bt, np.array([-0.5, 0.0]), (0.25, 1.0), SET_BT)
    np.testing.assert_allclose(fold.p[:, 0], fold.p[:, 1] ** 2 / 4, atol=1e-10)
    assert [q.kind for q in fold.special] == ["bound", "bogdanov_takens", "bound"]
    hopf = continue_hopf(bt, np.zeros(2), (0.0, -0.5), SET_BT)
    assert max_residual(bt, hopf.x, hopf.p) <= 1e-10
    np.testing.assert_allclose(hopf.p[:, 0], 0.0, atol=1e-10)
    on = hopf.p[:, 1] < 0
    np.testing.assert_allclose(hopf.omega[on], np.sqrt(-hopf.p[on, 1]), atol=1e-10)
    assert np.all(np.isnan(hopf.omega[hopf.p[:, 1] > 1e-9]))            # neutral saddles
    assert [q.kind for q in hopf.special] == ["bound", "bogdanov_takens", "bound"]
    for q in (*fold.special_of("bogdanov_takens"), *hopf.special_of("bogdanov_takens")):
        assert q.status == "located" and max(abs(q.detail["p1"]), abs(q.detail["p2"])) <= 1e-8
    # at p2 = -1 (omega = 1) the planar formula gives l1 = -1/4 (x' = y, y' = -x + x^2 - x y)
    assert abs(hopf.l1[0] + 0.25) <= 1e-10 and hopf.p[0, 1] == -1.0
    assert np.all(hopf.l1[on & (hopf.p[:, 1] < -1e-3)] < 0)             # supercritical


def zero_hopf(x, p, theta=1.0, vartheta=0.5):
    """Zero-Hopf normal form (Kuznetsov 2004, eq. 8.80, truncated): xi' = p1 + xi^2 + |zeta|^2,
    zeta' = (p2 + i) zeta + (theta + i vartheta) xi zeta. Fold curve p1 = 0 (xi = 0) with ZH
    at p2 = 0; Hopf curve p2 = -theta xi, p1 = -xi^2, ZH at xi = 0."""
    xi, u, v = x
    r = p[1] + theta * xi
    w = 1.0 + vartheta * xi
    return jnp.stack([p[0] + xi ** 2 + u ** 2 + v ** 2, r * u - w * v, w * u + r * v])


def test_zero_hopf_on_fold_and_hopf_curves():
    fold = continue_fold(zero_hopf, np.zeros(3), (0.0, -0.5), SET_BT)
    np.testing.assert_allclose(fold.p[:, 0], 0.0, atol=1e-10)
    zh, = fold.special_of("zero_hopf")
    assert zh.status == "located" and abs(zh.detail["p2"]) <= 1e-8 and abs(zh.detail["p1"]) <= 1e-8
    hopf = continue_hopf(zero_hopf, np.array([0.5, 0, 0]), (-0.25, -0.5), SET_BT)
    assert max_residual(zero_hopf, hopf.x, hopf.p) <= 1e-10
    np.testing.assert_allclose(hopf.p[:, 0], -hopf.p[:, 1] ** 2, atol=1e-10)
    np.testing.assert_allclose(hopf.omega, 1.0 + 0.5 * hopf.x[:, 0], atol=1e-10)
    zh, = hopf.special_of("zero_hopf")
    assert zh.status == "located" and abs(zh.detail["p2"]) <= 1e-8 and abs(zh.x[0]) <= 1e-8


def test_neutral_saddle_on_a_fold_curve_is_not_zero_hopf():
    """xi' = p1 + xi^2, u' = p2 u, w' = w: on the fold curve p1 = 0 the real pair (p2, 1) sums
    to 0 at p2 = -1, a neutral saddle: the zero-Hopf test changes sign there, no ZH is reported."""
    def saddle(x, p):
        return jnp.stack([p[0] + x[0] ** 2, p[1] * x[1], x[2]])
    c = continue_fold(saddle, np.zeros(3), (0.0, -0.5), dataclasses.replace(SET_BT, lam_min=-1.5))
    z = c.tests["zero_hopf"]
    assert np.any(np.sign(z[:-1]) * np.sign(z[1:]) < 0) and not c.special_of("zero_hopf")


R3B = _rotation(3, 7)


def bautin(x, p):
    """Bautin normal form z' = (p1 + i) z + p2 z|z|^2 - z|z|^4 with a stable third direction,
    rotated: Hopf curve p1 = 0, l1 = 2 p2 (Kuznetsov's normalisation, omega = 1), GH at p2 = 0."""
    y = R3B @ x
    r2 = y[0] ** 2 + y[1] ** 2
    radial = p[0] + p[1] * r2 - r2 ** 2
    return R3B.T @ jnp.stack([radial * y[0] - y[1], y[0] + radial * y[1], -y[2]])


def test_generalized_hopf_where_l1_vanishes():
    s = dataclasses.replace(SET_BT, ds_max=0.1)
    hopf = continue_hopf(bautin, np.zeros(3), (0.0, -0.5), s)
    np.testing.assert_allclose(hopf.p[:, 0], 0.0, atol=1e-10)
    np.testing.assert_allclose(hopf.l1, 2 * hopf.p[:, 1], atol=1e-10)
    gh, = hopf.special_of("generalized_hopf")
    assert gh.status == "located" and abs(gh.detail["p2"]) <= 1e-8 and abs(gh.detail["l1"]) <= 1e-8
    assert [q.kind for q in hopf.special] == ["bound", "generalized_hopf", "bound"]
    other = continue_hopf(bautin, np.zeros(3), (0.0, 0.4), dataclasses.replace(s, ds=0.01, ds_max=0.03))
    gh_other, = other.special_of("generalized_hopf")                  # other start, other steps
    assert abs(gh_other.detail["p2"] - gh.detail["p2"]) <= 1e-10


def test_branch_point_of_a_fold_curve():
    """x' = x^2 - p1 p2: the fold set p1 p2 = 0 is two lines crossing at a branch point."""
    c = continue_fold(lambda x, p: x ** 2 - p[0] * p[1], np.zeros(1), (0.0, 0.5),
                      dataclasses.replace(SET_BT, ds_max=0.1))
    bp, = c.special_of("branch_point")
    assert bp.status == "located" and abs(bp.detail["p2"]) <= 1e-8 and abs(bp.detail["p1"]) <= 1e-8


def test_bad_starts_get_clear_errors():
    with pytest.raises(ValueError, match="two parameters"):
        continue_fold(bt, np.zeros(2), (0.0,), SET_BT)
    with pytest.raises(ValueError, match="no complex eigenvalue"):
        continue_hopf(bt, np.array([-0.5, 0.0]), (0.25, 1.0), SET_BT)
    with pytest.raises(ValueError, match="depth"):
        bifurcation_diagram(loop, np.zeros(1), 0.2, SET_SWITCH, depth=-1)


# ---------------------------------------------------------------- HDF5 and figures

def _variables(n_state, params):
    from eqscan.io.curves import Variables
    return Variables(state=tuple((f"x{i}", "1", f"state {i}") for i in range(n_state)),
                     parameters=tuple((p, "deg", f"parameter {p}") for p in params),
                     time_unit="t_hat")


def test_diagram_and_curves_round_trip_and_open_in_xarray(tmp_path, pitchfork_diagram, cusp_curve):
    import h5py

    from eqscan.io.curves import read_curve, read_diagram, write_curve, write_diagram
    path = tmp_path / "bif.h5"
    with h5py.File(path, "w") as h5:
        write_diagram(h5, "diagram", pitchfork_diagram, _variables(3, ["lam"]),
                      seconds_per_time_unit=0.5)
        write_curve(h5, "fold", cusp_curve, _variables(2, ["p1", "p2"]))
    d = read_diagram(path, "diagram")
    assert d["attrs"]["n_branches"] == 2 and list(d["branches"]) == [0, 1]
    for k, b in enumerate(pitchfork_diagram.branches):
        got = d["branches"][k]
        np.testing.assert_array_equal(got["columns"]["lam"], b.lam)
        np.testing.assert_array_equal(np.column_stack([got["columns"][f"x{i}"] for i in range(3)]), b.x)
        np.testing.assert_array_equal(got["eigenvalues"], b.eigenvalues)
        np.testing.assert_array_equal(got["eigenvalues_per_s"], b.eigenvalues / 0.5)
        np.testing.assert_array_equal(got["columns"]["stable"].astype(bool), b.stable)
        assert list(got["special"]["kind"]) == [p.kind for p in b.special]
        assert got["attrs"]["parent"] == pitchfork_diagram.parent[k]
        assert got["units"]["eig_real"] == "1/t_hat" and got["units"]["eig_real_per_s"] == "1/s"
    labels = [lab for k in (0, 1) for lab in d["branches"][k]["special"]["label"]]
    assert labels == list(range(1, len(labels) + 1))
    assert d["sites"]["n_hits"].tolist() == [2]
    c = read_curve(path, "fold")
    np.testing.assert_array_equal(c["columns"]["p1"], cusp_curve.p[:, 0])
    np.testing.assert_array_equal(c["columns"]["p2"], cusp_curve.p[:, 1])
    assert list(c["special"]["type"]) == ["EP", "CP", "EP"] and c["eigenvalues_per_s"] is None
    cp = cusp_curve.special_of("cusp")[0]
    assert c["special"]["p2"][1] == cp.detail["p2"] and c["units"]["p1"] == "deg"
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xr.open_dataset(path, group="fold", engine="h5netcdf") as ds:
        assert ds["p1"].dims == ("point",) and ds["eig_real"].dims == ("point", "mode")
    with xr.open_dataset(path, group="diagram/branches/1", engine="h5netcdf") as ds:
        assert ds["lam"].dims == ("point",)


def test_writer_rejects_names_that_do_not_match(tmp_path, cusp_curve):
    import h5py

    from eqscan.io.curves import Variables, write_curve
    with pytest.raises(ValueError, match="distinct"):
        Variables(state=(("a", "1", ""), ("a", "1", "")), parameters=(("p", "1", ""),))
    with h5py.File(tmp_path / "x.h5", "w") as h5, pytest.raises(ValueError, match="2 states"):
        write_curve(h5, "fold", cusp_curve, _variables(3, ["p1", "p2"]))


def test_figures_drawn_from_the_file(tmp_path, pitchfork_diagram, cusp_curve):
    import h5py

    from eqscan.io.curves import write_curve, write_diagram
    from eqscan.plot.curves import plot_diagram, plot_parameter_plane
    hopf = continue_hopf(bt, np.zeros(2), (0.0, -0.5), SET_BT)
    fold = continue_fold(bt, np.array([-0.5, 0.0]), (0.25, 1.0), SET_BT)
    path = tmp_path / "fig.h5"
    with h5py.File(path, "w") as h5:
        write_curve(h5, "LP", fold, _variables(2, ["p1", "p2"]))
        write_curve(h5, "HB", hopf, _variables(2, ["p1", "p2"]))
        write_diagram(h5, "pitchfork", pitchfork_diagram, _variables(3, ["lam"]))
    plane = plot_parameter_plane(path, ["LP", "HB"], tmp_path / "plane.png")
    diagram = plot_diagram(path, "pitchfork", "x0", tmp_path / "diagram.png")
    for png in (plane, diagram):
        assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="state 'v'"):
        plot_diagram(path, "pitchfork", "v", tmp_path / "bad.png")
