"""The bifurcation study on the F-16 (eqscan.continuation.aircraft_bifurcation, issue 10).

Evidence: every point of every diagram branch and of the fold curve is an equilibrium of
Eqs. (1)-(8) (groups from ``Aircraft.nondim`` at the point's own speed, C_T from the fixed
thrust) and of the independent dimensional model eqscan/model/eom_si.py; the eigenvalues
used for detection (of df/dx of the continued system) are the formulation's complete-model
eigenvalues; a fold of the delta_e diagram lies on the (delta_e, delta_r) fold curve, the
curve's points are folds of delta_e branches at their own delta_r, and the curve traced from
its far end is the same curve; HDF5 round trip, figures from the file, the CLI.

The start is the spin equilibrium A of configs/bifurcation.toml (C_W continuation of the
first zero-gravity seed to T = 0.2 T_max). One compilation of the diagram and curve kernels
(minutes on a loaded 2-core machine): the F-16 tests are slow and share module fixtures.
"""

import dataclasses

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._compile import jit
from eqscan._settings import ConfigError
from eqscan.continuation import continue_branch
from eqscan.continuation import aircraft_bifurcation as ab
from eqscan.continuation.equilibrium import make_problem
from eqscan.model import eom, eom_si

START_A = (1.0, 0.6735930401403705, -0.16438280971276334, 0.029773640251171827,
           0.0037403803578847125, 0.027009535240354893, 53.25977286701268, 54.70977286701269,
           -0.8025208934582622, 0.3517441179786403)
V_A = 66.30066249838221
SETTINGS = ab.AircraftBifurcationSettings(start_states=START_A, start_V_e_mps=(V_A,),
                                          start_labels=("A",), depth=1, max_steps=80,
                                          curve_max_steps=40)


def test_settings_are_validated():
    with pytest.raises(ConfigError, match="bifurcation.parameters"):
        ab.AircraftBifurcationSettings(parameters=("de_deg", "thrust_N"))
    with pytest.raises(ConfigError, match="bifurcation.start_states: 9 values"):
        ab.AircraftBifurcationSettings(start_states=START_A[:9], start_V_e_mps=(V_A,))
    with pytest.raises(ConfigError, match="curve_from"):
        ab.AircraftBifurcationSettings(curve_parameters=("de_deg",))
    with pytest.raises(ConfigError, match="bifurcation.depth"):
        ab.AircraftBifurcationSettings(depth=-1)


@pytest.fixture(scope="module")
def cp(aero, aircraft):
    start, = ab.make_starts(SETTINGS, aircraft)
    return ab.control_problem(make_problem(aero, aircraft), start, "de_deg")


@pytest.fixture(scope="module")
def diagram(cp):
    return ab.control_diagram(cp, SETTINGS)


@pytest.fixture(scope="module")
def fold_curve(cp, diagram):
    (_, fold), *_ = ab.located_points(diagram, "fold")
    return fold, ab.control_curve(cp, "fold", fold.x, fold.lam, "dr_deg", SETTINGS)


def test_start_that_is_not_an_equilibrium_is_refused(aero, aircraft):
    bad = dataclasses.replace(SETTINGS, start_states=(1.0, 0.7, *START_A[2:]))
    start, = ab.make_starts(bad, aircraft)
    with pytest.raises(ConfigError, match="bifurcation start A: not an equilibrium"):
        ab.control_problem(make_problem(aero, aircraft), start, "de_deg")


_rhs = jit(lambda aero, P, x, u, C_T: eom.rhs(aero, P, x, eom.Controls(*u), C_T))
_rhs_si = jit(lambda aero, ac, X, u, T: eom_si.rhs_si(aero, ac, X, eom.Controls(*u), T),
                  static_argnums=1)


def _independent_residuals(aero, aircraft, x, V_ref, u, T) -> tuple[float, float]:
    """max |Eqs. (1)-(8)| (unit LEF times, ``Aircraft.nondim`` at the own speed) and max
    |dimensional rates| made nondimensional, of the fixed-thrust state x at V_ref."""
    v = x[0]
    V = v * V_ref
    own = np.concatenate([[1.0], x[1:3], x[3:6] / v, x[6:]])
    C_W = float(aircraft.CW_from_speed(V))
    C_T = T / (0.5 * aircraft.rho_kgm3 * V**2 * aircraft.S_m2)
    f64 = lambda a: jnp.asarray(a, dtype=jnp.float64)
    r1 = _rhs(aero, eom.static_lef(aircraft.nondim(C_W)), f64(own), f64(u), f64(C_T))
    X_dot = _rhs_si(aero, aircraft, eom_si.nondim_to_si(aircraft, f64(own), V), f64(u), f64(T))
    r2 = eom_si.si_rate_to_nondim(aircraft, X_dot, V)
    return float(jnp.max(jnp.abs(r1))), float(jnp.max(jnp.abs(r2)))


@pytest.mark.slow
def test_every_diagram_point_is_an_equilibrium(cp, diagram, aero, aircraft):
    u0, checked = np.asarray(SETTINGS.start_u_deg), 0
    for b in diagram.branches:
        for x, lam in zip(b.x[::3], b.lam[::3]):
            assert ab.residual_max(cp, x, lam) <= 1e-10
            u = u0.copy()
            u[1] = lam
            r1, r2 = _independent_residuals(aero, aircraft, x, cp.V_ref_mps, u, cp.thrust_N)
            assert r1 <= 1e-10 and r2 <= 1e-10
            checked += 1
    assert checked >= 20
    assert diagram.branches[0].lam.min() < cp.lam0 < diagram.branches[0].lam.max()


@pytest.mark.slow
def test_detection_eigenvalues_are_the_complete_model_ones(cp, diagram):
    """df/dx of the continued system (t_hat at V_ref) = the formulation's eig_fn (own t_hat) * v."""
    b = diagram.branches[0]
    for i in range(0, len(b), max(1, len(b) // 8)):
        ours = np.sort_complex(b.eigenvalues[i])
        theirs = np.sort_complex(cp.complete_eigenvalues(b.x[i], b.lam[i]) * b.x[i][0])
        np.testing.assert_allclose(ours, theirs, rtol=1e-8, atol=1e-10)
    for p in (q for q in b.special if q.kind == "hopf" and q.status == "located"):
        ev = cp.complete_eigenvalues(p.x, p.lam) * p.x[0]
        k = np.argmin(np.abs(ev - 1j * p.detail["omega"]))
        assert abs(ev[k].real) <= 1e-8 and np.isfinite(p.detail["l1"])


@pytest.mark.slow
def test_fold_lies_on_its_fold_curve_and_curve_points_are_folds(cp, fold_curve, aero, aircraft):
    fold, c = fold_curve
    _, _, dr0 = ab._second(cp, "dr_deg")
    assert len(c) >= 10 and fold.status == "located"
    at0 = np.flatnonzero(c.p[:, 1] == dr0)
    assert at0.size == 1                       # the start, corrected at fixed delta_r
    gap = np.max(np.abs((c.x[at0[0]] - fold.x) / cp.x_scale))
    assert gap <= 1e-8 and abs(c.p[at0[0], 0] - fold.lam) <= 1e-8
    for (p1, p2), x in zip(c.p, c.x):
        u = np.array([SETTINGS.start_u_deg[0], p1, p2])
        r1, r2 = _independent_residuals(aero, aircraft, x, cp.V_ref_mps, u, cp.thrust_N)
        assert r1 <= 1e-10 and r2 <= 1e-10
        ctx, d2, _ = ab._second(cp, "dr_deg")
        J = jax.jacfwd(ab.two_parameter_model)(jnp.asarray(x), jnp.array([p1, p2]), ctx, d2)
        s = np.linalg.svd(np.asarray(J) * cp.x_scale, compute_uv=False)
        assert s[-1] <= 1e-9 * s[0]


@pytest.mark.slow
def test_curve_point_is_a_fold_of_the_de_branch_at_its_own_dr(cp, fold_curve):
    """At a curve point with delta_r != delta_r0, delta_e along the branch through it turns."""
    _, c = fold_curve
    i = int(np.argmax(np.abs(c.p[:, 1] - c.p[len(c) // 2, 1])))
    p1, p2 = c.p[i]
    ctx, d2, _ = ab._second(cp, "dr_deg")
    ctx_i = dataclasses.replace(ctx, theta0=ctx.theta0 + p2 * d2)
    s = SETTINGS.core(*cp.bounds_deg)
    s = dataclasses.replace(s, ds=0.05, ds_max=0.05, max_steps=6, detect_hopf=False)
    v = c.branch.x[i, c.x.shape[1]:2 * c.x.shape[1]]          # null vector of df/dx there
    sides = [continue_branch(ab.complete_model, c.x[i], p1, s, args=(ctx_i,),
                             x_scale=cp.x_scale, tangent0=np.append(sign * v, 0.0))
             for sign in (1.0, -1.0)]
    lams = np.concatenate([b.lam[1:] for b in sides])
    assert len(lams) >= 8
    assert np.all(lams - p1 > 1e-6) or np.all(lams - p1 < -1e-6)


@pytest.mark.slow
def test_fold_curve_traced_from_its_end_is_the_same_curve(cp, fold_curve):
    _, c = fold_curve
    x_end, (p1, p2) = c.x[-1], c.p[-1]
    ctx, d2, _ = ab._second(cp, "dr_deg")
    from eqscan.continuation import continue_fold
    spec_s = dataclasses.replace(ab._curve_settings(SETTINGS, -30.0, 30.0), ds=0.13, ds_max=0.3,
                                 max_steps=120)
    back = continue_fold(ab.two_parameter_model, x_end, (p1, p2), spec_s, args=(ctx, d2),
                         x_scale=cp.x_scale, p1_bounds=cp.bounds_deg)
    z = lambda cc: np.column_stack([cc.x / cp.x_scale, cc.p])
    za, zb = z(c), z(back)
    lo, hi = np.sort(c.p[[0, -1], 1])
    inside = zb[(back.p[:, 1] > lo) & (back.p[:, 1] < hi)]
    assert len(inside) >= 5
    one = dataclasses.replace(spec_s, max_steps=1)
    for j in np.linspace(0, len(inside) - 1, 5).astype(int):
        q, p2q = inside[j], inside[j][-1]
        seg = [k for k in range(len(c) - 1) if (c.p[k, 1] - p2q) * (c.p[k + 1, 1] - p2q) <= 0]
        k = min(seg, key=lambda k: np.linalg.norm(za[k] - q))
        t = (p2q - c.p[k, 1]) / (c.p[k + 1, 1] - c.p[k, 1])
        x_t, p1_t = (1 - t) * c.x[k] + t * c.x[k + 1], (1 - t) * c.p[k, 0] + t * c.p[k + 1, 0]
        # the first curve between its points k, k+1, corrected onto the fold set at p2 = p2q
        on_first = continue_fold(ab.two_parameter_model, x_t, (p1_t, p2q), one, args=(ctx, d2),
                                 x_scale=cp.x_scale, both_ways=False)
        assert np.max(np.abs(z(on_first)[0] - q)) <= 1e-8


@pytest.mark.slow
def test_file_round_trip_and_figures(cp, diagram, fold_curve, tmp_path):
    from eqscan.io.bifurcation_file import (CURVES, DIAGRAMS, write_control_curve,
                                            write_control_diagram)
    from eqscan.io.curves import read_curve, read_diagram
    from eqscan.plot.curves import plot_diagram, plot_parameter_plane
    _, c = fold_curve
    path = tmp_path / "bif.h5"
    with h5py.File(path, "w") as f:
        write_control_diagram(f, "A_de_deg", cp, diagram, "A", SETTINGS.start_u_deg)
        write_control_curve(f, "A_fold", cp, "dr_deg", c, "A", SETTINGS.start_u_deg)
    d = read_diagram(path, f"{DIAGRAMS}/A_de_deg")
    b0 = d["branches"][0]
    np.testing.assert_array_equal(b0["columns"]["de_deg"], diagram.branches[0].lam)
    np.testing.assert_array_equal(b0["columns"]["alpha"], diagram.branches[0].x[:, 1])
    np.testing.assert_allclose(b0["eigenvalues_per_s"],
                               diagram.branches[0].eigenvalues / cp.seconds_per_time_unit,
                               rtol=1e-15)
    assert d["attrs"]["thrust_N"] == cp.thrust_N and d["attrs"]["hold"] == "thrust"
    rc = read_curve(path, f"{CURVES}/A_fold")
    np.testing.assert_array_equal(rc["columns"]["dr_deg"], c.p[:, 1])
    assert "LP" in set(b0["special"]["type"])
    import xarray as xr
    with xr.open_dataset(path, group=f"{CURVES}/A_fold", engine="h5netcdf") as ds:
        assert ds["de_deg"].attrs["units"] == "deg"
    for png in (plot_diagram(path, f"{DIAGRAMS}/A_de_deg", "alpha", tmp_path / "d.png"),
                plot_parameter_plane(path, [f"{CURVES}/A_fold"], tmp_path / "p.png")):
        assert png.stat().st_size > 1000


@pytest.mark.slow
def test_cli_on_a_tiny_config(tmp_path, cp):
    from eqscan.cli import main
    cfg = tmp_path / "tiny.toml"
    states = ", ".join(repr(v) for v in START_A)
    cfg.write_text(f"""stages = ["scan"]
[bifurcation]
parameters = ["de_deg"]
curve_parameters = ["dr_deg"]
hopf_curves = false
depth = 0
start_labels = ["A"]
start_V_e_mps = [{V_A!r}]
start_states = [{states}]
max_steps = 10
curve_max_steps = 5
""")
    out = tmp_path / "tiny.h5"
    assert main(["bifurcation", str(cfg), "-o", str(out)]) == 0
    with h5py.File(out, "r") as f:
        assert "bifurcation/diagrams/A_de_deg" in f and f["bifurcation"].attrs["starts"][0] == "A"
    assert any(p.suffix == ".png" for p in (tmp_path / "tiny_figures").iterdir())
    bad = tmp_path / "bad.toml"
    bad.write_text(cfg.read_text().replace('"de_deg"]', '"thrust"]'))
    assert main(["bifurcation", str(bad), "-o", str(tmp_path / "bad.h5")]) == 2
