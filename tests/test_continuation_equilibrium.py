"""The paper's continuation in C_W (and in a control, in thrust) on the F-16 model.

Evidence that every branch point is an equilibrium of the complete model, recomputed
independently (nondimensional Eqs. 1-8 with the stored C_T, and the dimensional 6-DOF with
the stored thrust), that the branch starts exactly at the zero-gravity equilibrium and
tends to it as C_W -> 0, that branches retrace themselves and do not depend on the steps,
that the three formulations agree with each other, and that the file and figure round-trip.
Compiled kernels are shared: the module fixtures run each formulation once.
"""

import dataclasses

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from eqscan._compile import jit
from eqscan._settings import ConfigError
from eqscan.continuation import EndStatus, StepStatus
from eqscan.continuation import equilibrium as eqc
from eqscan.io.branches import read_branches, save_branches
from eqscan.model import eom, eom_si
from eqscan.plot.branches import plot_fig2
from eqscan.scan.refine import RefineSettings, make_refiner, search_box

# default-parameter zero-gravity equilibria at u = 0 (deg, rates), flap at its 25 deg stop
_AB_DEG = [(38.851, -11.326), (32.650, 13.295), (32.486, -17.859), (37.703, 9.315)]
_PQR = [(0.03816, 0.00609, 0.03120), (-0.03835, 0.00408, -0.02681),
        (0.03611, 0.00209, 0.02513), (-0.04559, 0.00626, -0.03738)]
U0 = np.zeros(3)
CW_SHORT = 0.3
SHORT = eqc.EquilibriumContinuationSettings(param_max=CW_SHORT, stop_on_leaving=False)


@jit
def _rhs(aero, P, x, u3, C_T, C_W):
    return eom.rhs(aero, P, x, eom.Controls(*u3), C_T, C_W)


@jit
def _jacobian(aero, P, x, C_T):
    return jax.jacfwd(lambda y: eom.rhs(aero, P, y, eom.Controls(), C_T))(x)


def _residual(aero, aircraft, x, u3, C_T, C_W) -> float:
    """max |Eqs. (1)-(8)| at the stored C_T, LEF rows O(1) (unit times) at every C_W."""
    P = eom.static_lef(aircraft.nondim(C_W))
    f64 = lambda v: jnp.asarray(v, dtype=jnp.float64)      # one compilation for all callers
    return float(jnp.max(jnp.abs(_rhs(aero, P, f64(x), f64(u3), f64(C_T), f64(C_W)))))


@pytest.fixture(scope="module")
def seeds(aero, aircraft):
    """The scan's 7th-order Newton from the listed estimates: the scan equilibria."""
    y0 = np.array([[np.deg2rad(a), np.deg2rad(b), *pqr, 1.38 * a, 1.38 * a + 1.45]
                   for (a, b), pqr in zip(_AB_DEG, _PQR)])
    newton7 = make_refiner(aero, aircraft, RefineSettings())["newton7"]
    sol = newton7(y0, np.zeros((1, 3)), np.zeros(4, int), search_box((-20.0, 90.0, -30.0, 30.0)))
    assert np.all(sol.residual_norm <= 1e-12)
    return sol.x


@pytest.fixture(scope="module")
def problem(aero, aircraft):
    return eqc.make_problem(aero, aircraft)


@pytest.fixture(scope="module")
def short(problem, seeds):
    """Branch A (seed 0) and its flipped attitude A', C_W from 0 to 0.3."""
    return {flip: eqc.continue_from_zero_gravity(problem, seeds[0], U0, SHORT, flip=flip,
                                                 label=eqc.branch_label("A", flip), seed_index=0)
            for flip in (False, True)}


@pytest.fixture(scope="module")
def full(problem, seeds):
    """All four seeds, both attitudes, with the default limits (to T < 0 or V_e = 60 m/s)."""
    return eqc.continue_seeds(problem, seeds, U0, eqc.EquilibriumContinuationSettings())


def _scaled_gap(x, y, scale):
    return np.max(np.abs((np.asarray(x) - np.asarray(y)) / scale))


def test_branch_at_CW_zero_starts_exactly_at_scan_equilibrium(short, seeds, aircraft):
    for flip, b in short.items():
        assert b.C_W[0] == 0.0 and b.branch.step_status[0] == StepStatus.START
        assert np.max(np.abs(b.state[0, 1:8] - seeds[0])) <= 1e-12
        A = aircraft.b_m / aircraft.cbar_m
        theta, phi = eom.vertical_axis_attitude(A, *seeds[0][2:5], flip)
        assert abs(b.state[0, 8] - theta) <= 1e-12 and abs(b.state[0, 9] - phi) <= 1e-12
        assert b.V_e_mps[0] == np.inf and np.isinf(b.T_N[0]) and b.T_N[0] > 0
        assert b.branch.end_status == EndStatus.LAM_MAX
        assert b.C_W[-1] == pytest.approx(CW_SHORT, abs=1e-15)


def test_residual_of_eom_rhs_with_stored_thrust_at_every_point(short, aero, aircraft):
    for b in short.values():
        for x, u, C_T, C_W in zip(b.state, b.controls_deg, b.C_T, b.C_W):
            assert _residual(aero, aircraft, x, u, C_T, C_W) <= 1e-9


def test_dimensional_model_with_thrust_vanishes_at_branch_points(short, aero, aircraft):
    f = jit(lambda X, u, T: eom_si.rhs_si(aero, aircraft, X, u, T))
    checked = 0
    for b in short.values():
        for x, u, T, V in zip(b.state[1:], b.controls_deg[1:], b.T_N[1:], b.V_e_mps[1:]):
            X_dot = f(eom_si.nondim_to_si(aircraft, jnp.asarray(x), V), eom.Controls(*u), T)
            assert float(jnp.max(jnp.abs(eom_si.si_rate_to_nondim(aircraft, X_dot, V)))) <= 1e-9
            checked += 1
    assert checked >= 10


def _gap_at(problem, seed, C_W):
    """Scaled distance of the branch point at C_W (exactly) from the zero-gravity seed."""
    s = dataclasses.replace(SHORT, param_max=C_W)
    b = eqc.continue_from_zero_gravity(problem, seed, U0, s)
    assert b.branch.end_status == EndStatus.LAM_MAX and b.C_W[-1] == pytest.approx(C_W, rel=1e-12)
    return _scaled_gap(b.state[-1, 1:8], seed, eqc.Z_SCALE[:7]), b.C_T[-1] - b.C_T[0]


def test_complete_model_tends_to_reduced_model_as_CW_to_zero(problem, seeds, aircraft):
    """y(C_W) -> y0: like sqrt(C_W) through the engine term h, like C_W without the engine."""
    no_engine = eqc.make_problem(problem.aero, dataclasses.replace(aircraft, H_engine_kgm2s=0.0))
    for pb, order in ((problem, 0.5), (no_engine, 1.0)):
        (g1, dct1), (g2, dct2) = (_gap_at(pb, seeds[0], c) for c in (1e-8, 4e-8))
        assert 0 < g1 < g2 < 1e-4 and abs(dct2) < 1e-5
        assert np.log(g2 / g1) / np.log(4.0) == pytest.approx(order, abs=0.02)


def test_eigenvalues_are_those_of_the_complete_10th_order_model(short, aero, aircraft):
    """Against eom.rhs with the real LEF times of nondim(C_W); at C_W = 0 the frozen-flap limit."""
    b = short[False]
    for i in (len(b) // 2, len(b) - 1):
        jac = _jacobian(aero, aircraft.nondim(b.C_W[i]), jnp.asarray(b.state[i]), b.C_T[i])
        expected = np.sort_complex(np.linalg.eigvals(np.asarray(jac)))
        np.testing.assert_allclose(np.sort_complex(b.branch.eigenvalues[i]), expected, atol=1e-10)
    ev0 = b.branch.eigenvalues[0]
    A = aircraft.b_m / aircraft.cbar_m
    omega = np.sqrt(b.state[0, 3]**2 + (A * b.state[0, 4])**2 + b.state[0, 5]**2) / A
    assert np.sum(np.abs(ev0) <= 1e-12) == 2                       # flap frozen (k_hat = inf)
    neutral = ev0[(np.abs(ev0.real) <= 1e-12) & (ev0.imag > 0)]    # precession about the vertical
    assert neutral.size == 1 and abs(neutral[0].imag - omega) <= 1e-10
    assert short[True].special[0].detail["neutral_omega"] == pytest.approx(omega, rel=1e-10)


def test_flipped_attitude_climbs_and_needs_more_thrust(short):
    a, a_flip = short[False], short[True]
    assert np.all(a.gamma_rad[1:] < 0) and np.all(a_flip.gamma_rad[1:] > 0)
    np.testing.assert_allclose(a.gamma_rad[0], -a_flip.gamma_rad[0], atol=1e-12)
    assert a.T_N[-1] < a_flip.T_N[-1]


def test_backward_run_retraces_branch(short, problem):
    b = short[False]
    back = eqc.continue_equilibrium(problem, b.state[-1], b.C_W[-1], U0, dataclasses.replace(
        SHORT, arclength=dataclasses.replace(SHORT.arclength, direction=-1)))
    assert back.branch.end_status == EndStatus.LAM_MIN and back.C_W[-1] == 0.0
    assert np.max(np.abs(back.state[-1] - b.state[0])) <= 1e-10
    curve = CubicSpline(b.branch.lam, b.state[:, 1:])
    assert _scaled_gap(back.state[:, 1:], curve(back.branch.lam), eqc.Z_SCALE) <= 1e-5
    np.testing.assert_array_equal(back.branch.n_unstable[1:-1], b.branch.n_unstable[1])


def test_branch_independent_of_step_settings(short, problem, seeds):
    b = short[False]
    fine = dataclasses.replace(SHORT, arclength=dataclasses.replace(
        SHORT.arclength, ds=0.01, ds_max=0.02))
    b2 = eqc.continue_from_zero_gravity(problem, seeds[0], U0, fine)
    assert len(b2) > 1.5 * len(b)
    assert np.max(np.abs(b2.state[-1] - b.state[-1])) <= 1e-10     # both exactly on C_W = 0.3
    curve = CubicSpline(b2.branch.lam, b2.state[:, 1:])
    assert _scaled_gap(b.state[:, 1:], curve(b.branch.lam), eqc.Z_SCALE) <= 1e-6
    assert [p.kind for p in b2.special] == [p.kind for p in b.special]


def test_control_continuation_at_fixed_CW(short, problem, aero, aircraft):
    b = short[False]
    s = dataclasses.replace(SHORT, parameter="de_deg", param_min=-2.0, param_max=2.0)
    bc = eqc.continue_equilibrium(problem, b.state[-1], b.C_W[-1], U0, s)
    assert bc.branch.end_status == EndStatus.LAM_MAX
    assert bc.parameter_value[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(bc.C_W, CW_SHORT, rtol=1e-14)
    np.testing.assert_allclose(bc.controls_deg[:, 1], bc.parameter_value, atol=1e-14)
    assert np.max(np.abs(bc.state[0] - b.state[-1])) <= 1e-10
    for x, u, C_T in zip(bc.state, bc.controls_deg, bc.C_T):
        assert _residual(aero, aircraft, x, u, C_T, CW_SHORT) <= 1e-9


def test_thrust_continuation_lies_on_the_CW_branch(short, problem, aero, aircraft):
    """Speed free, T as the parameter: the same physical curve as the C_W branch."""
    b = short[False]
    T0 = b.T_N[-1]
    s = dataclasses.replace(SHORT, parameter="thrust_N", param_min=T0 - 2e4, param_max=T0 + 2e4)
    bt = eqc.continue_equilibrium(problem, b.state[-1], b.C_W[-1], U0, s)
    assert bt.reference_speed_mps == pytest.approx(b.V_e_mps[-1], rel=1e-14)
    assert abs(bt.T_N[0] - T0) <= 1e-6 * T0 and np.max(np.abs(bt.state[0] - b.state[-1])) <= 1e-9
    np.testing.assert_allclose(bt.branch.eigenvalues[0], b.branch.eigenvalues[-1], atol=1e-10)
    assert bt.branch.end_status == EndStatus.LAM_MAX and bt.T_N[-1] == pytest.approx(T0 + 2e4)
    assert np.all(np.diff(bt.C_W) < 0)              # more thrust: faster on this branch
    sigma = np.sqrt(bt.C_W)                         # the C_W branch is smooth in sqrt(C_W)
    weight_CT = CubicSpline(b.branch.lam, problem.weight_N * b.C_T)(sigma)   # = T C_W
    np.testing.assert_allclose(bt.T_N, weight_CT / bt.C_W, rtol=1e-6)
    state = CubicSpline(b.branch.lam, b.state[:, 1:])(sigma)
    assert _scaled_gap(bt.state[:, 1:], state, eqc.Z_SCALE) <= 1e-5
    for x, u, C_T, C_W in zip(bt.state, bt.controls_deg, bt.C_T, bt.C_W):
        assert _residual(aero, aircraft, x, u, C_T, C_W) <= 1e-9


def test_full_branches_end_at_limits_with_reasons(full, aircraft):
    assert [b.label for b in full] == ["A", "A'", "B", "B'", "C", "C'", "D", "D'"]
    for b in full:
        descending = b.gamma_rad[-1] < 0
        if descending:   # T falls from +inf through T_max and 0: ends on leaving the window
            assert b.branch.end_status == EndStatus.STOP_FN
            assert "left the feasible set" in b.end_reason
            assert b.T_N[-1] < 0 <= b.T_N[-2] and b.feasible.sum() >= 5
            assert np.all(b.V_e_mps[b.feasible] < 110) and np.all(b.V_e_mps[b.feasible] > 60)
        else:            # climbing helices need T > T_max down to V_min
            assert b.branch.end_status == EndStatus.LAM_MAX and "V_min" in b.end_reason
            assert b.V_e_mps[-1] == pytest.approx(60.0, rel=1e-12) and not b.feasible.any()
            assert np.all(b.T_N[1:] > aircraft.T_max_N)
        assert not [p for p in b.special if p.kind in ("fold", "hopf", "thrust_fold")]
        assert not b.branch.stable[1:].any()


def test_flipped_A_folds_at_low_speed_into_flipped_C(problem, seeds, aero, aircraft):
    """Beyond the speed window A' turns at a fold (V_e ~ 30 m/s) and returns to C_W = 0 as C'.

    The located fold has dC_W/ds = 0; at the located Hopf points a complex pair of the
    complete model (recomputed from eom.rhs) lies on the imaginary axis.
    """
    wide = eqc.EquilibriumContinuationSettings(stop_on_leaving=False, V_min_mps=30.0,
                                               param_max=20.0)
    b = eqc.continue_from_zero_gravity(problem, seeds[0], U0, wide, flip=True)
    assert b.branch.end_status == EndStatus.LAM_MIN and b.C_W[-1] == 0.0
    end = eqc.zero_gravity_state(aircraft, seeds[2], flip=True)
    assert np.max(np.abs(b.state[-1] - end)) <= 1e-10
    folds, hopfs = b.special_of("fold"), b.special_of("hopf")
    assert len(folds) == 1 and folds[0].status == "located"
    assert abs(folds[0].detail["t_lam"]) <= 1e-10 and 25 < folds[0].V_e_mps < 35
    assert len(hopfs) >= 1 and all(p.status == "located" for p in hopfs)
    for p in hopfs:
        jac = _jacobian(aero, aircraft.nondim(p.C_W), jnp.asarray(p.state), p.C_T)
        ev = np.linalg.eigvals(np.asarray(jac))
        pair = ev[np.argmin(np.abs(ev - 1j * p.detail["omega"]))]
        assert abs(pair.real) <= 1e-9 and abs(pair.imag - p.detail["omega"]) <= 1e-9
    assert "neutral_omega" in b.special[0].detail and "neutral_omega" in b.special[-1].detail


def test_settings_are_validated():
    with pytest.raises(ConfigError, match="param_min"):
        eqc.EquilibriumContinuationSettings(param_min=1.0, param_max=0.5)
    with pytest.raises(ConfigError, match="C_W must be >= 0"):
        eqc.EquilibriumContinuationSettings(param_min=-0.1)
    with pytest.raises(ConfigError, match="parameter"):
        eqc.EquilibriumContinuationSettings(parameter="mach")
    with pytest.raises(ConfigError, match="V_min_mps"):
        eqc.EquilibriumContinuationSettings(V_min_mps=300.0)


def test_hdf5_round_trip_and_figure_from_file(short, tmp_path):
    branches = list(short.values())
    path = tmp_path / "branches.h5"
    save_branches(path, branches, settings=SHORT)
    back = read_branches(path)
    assert list(back) == ["A", "A'"]
    for b in branches:
        g = back[b.label]
        np.testing.assert_array_equal(g["columns"]["parameter"], b.parameter_value)
        np.testing.assert_array_equal(g["columns"]["alpha_rad"], b.state[:, 1])
        np.testing.assert_array_equal(g["columns"]["T_N"], b.T_N)
        np.testing.assert_array_equal(g["columns"]["stable"], b.branch.stable.astype(np.uint8))
        np.testing.assert_array_equal(g["columns"]["step_status"], b.branch.step_status)
        np.testing.assert_array_equal(g["eigenvalues"], b.branch.eigenvalues)
        assert list(g["special"]["kind"]) == [p.kind for p in b.special]
        assert g["attrs"]["end_reason"] == b.end_reason and g["attrs"]["parameter"] == "C_W"
    with h5py.File(path, "r") as f:
        g = f["continuation/branches/A"]
        assert g["T_N"].attrs["units"] == "N" and g["alpha_rad"].attrs["units"] == "rad"
        assert "flag_meanings" in g["step_status"].attrs and g["stable"].dtype == np.uint8
        assert g["eig_real"].dims[1][0].name.endswith("mode")
        assert "settings_json" in f["continuation"].attrs
    png = plot_fig2(path, tmp_path / "fig2.png")
    assert png.stat().st_size > 10_000


def test_branches_open_in_xarray(short, tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    path = tmp_path / "b.h5"
    save_branches(path, [short[False]])
    ds = xr.open_dataset(path, group="continuation/branches/A", engine="h5netcdf")
    assert ds["V_e_mps"].dims == ("point",) and ds["eig_real"].dims == ("point", "mode")
    ds.close()
