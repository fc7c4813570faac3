"""Continuation of complete-model F-16 equilibria in controls, thrust, c.g. and density.

Evidence: every point of a branch is an equilibrium of Eqs. (1)-(8) rebuilt from the
aircraft at that parameter value and of the independent dimensional model (eom_si, gravity
on) with the stored thrust; both directions leave the start; a backward run retraces the
branch; Newton on the dimensional model at fixed parameter values lands on the branch; bad
choices are one ConfigError; file round trip, starts from files, the figure from the file.
One start (seed A at T = 0.2 T_max), short ranges: the two kernels compile once.
"""

import dataclasses

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.optimize import root

from eqscan._compile import jit
from eqscan._settings import ConfigError
from eqscan.continuation import EndStatus
from eqscan.continuation import equilibrium as eqc
from eqscan.continuation.f16_starts import start_from_cluster, start_from_zero_gravity
from eqscan.io.branches import read_branches, save_branches
from eqscan.io.starts import starts_from_file
from eqscan.model import eom, eom_si
from eqscan.study import branches_from_file
from eqscan.plot.branches import plot_one_parameter
from eqscan.scan.refine import RefineSettings, make_refiner, search_box

_SEED_A = (np.deg2rad(32.486), np.deg2rad(-17.859), 0.03611, 0.00209, 0.02513,
           1.38 * 32.486, 1.38 * 32.486 + 1.45)
#: newton_tol 1e-13: the dimensional LEF-command row carries k1·α̇ (57·k1/k3 ≈ 160 × the α̇
#: residual in t̂ units), so ≤ 1e-10 there needs the corrector well below the default 1e-11
BASE = eqc.EquilibriumContinuationSettings(stop_on_leaving=False, arclength=dataclasses.replace(
    eqc.EquilibriumContinuationSettings().arclength, newton_tol=1e-13))
U0 = np.zeros(3)
#: parameter, hold, range: the five continuations of the issue
CASES = {"de_deg": ("speed", -3.0, 3.0), "dr_deg": ("thrust", -3.0, 3.0),
         "thrust_N": ("speed", 1.2e4, 2.4e4), "x_cg": ("speed", 0.33, 0.37),
         "density_kgm3": ("thrust", 1.15, 1.30)}


@pytest.fixture(scope="module")
def problem(aero, aircraft):
    return eqc.make_problem(aero, aircraft)


@pytest.fixture(scope="module")
def start(problem, aero, aircraft):
    """Zero-gravity seed A, continued in C_W and then in thrust to T = 0.2 T_max exactly."""
    newton7 = make_refiner(aero, aircraft, RefineSettings())["newton7"]
    sol = newton7(np.asarray([_SEED_A]), np.zeros((1, 3)), np.zeros(1, int),
                  search_box((-20., 90., -30., 30.)))
    st, why = start_from_zero_gravity(problem, sol.x[0], np.zeros(3), BASE,
                                      label="A", seed_index=0)
    assert why is None
    return st


@pytest.fixture(scope="module")
def branches(problem, start):
    out = {}
    for name, (hold, lo, hi) in CASES.items():
        s = dataclasses.replace(BASE, parameter=name, hold=hold, param_min=lo, param_max=hi)
        out[name] = eqc.continue_from(problem, start, s, label=f"{name}@A")
    return out


@jit
def _rhs(aero, P, x, u3, C_T):
    return eom.rhs(aero, P, x, eom.Controls(*u3), C_T)


def _aircraft_at(aircraft, b, i):
    """The aircraft of point i: its parameter value put into the field it names."""
    if b.parameter in ("x_cg", "density_kgm3"):
        return dataclasses.replace(aircraft, **{b.parameter: float(b.parameter_value[i])})
    return aircraft


def _residuals(aero, aircraft, b, i):
    """max |Eqs. 1-8| (groups rebuilt from the aircraft) and max |eom_si| scaled to t_hat."""
    ac = _aircraft_at(aircraft, b, i)
    f64 = lambda v: jnp.asarray(v, dtype=jnp.float64)
    P = eom.static_lef(ac.nondim(b.C_W[i]))
    r_nd = float(jnp.max(jnp.abs(_rhs(aero, P, f64(b.state[i]), f64(b.controls_deg[i]),
                                      f64(b.C_T[i])))))
    V = b.V_e_mps[i]
    X_dot = eom_si.rhs_si(aero, ac, eom_si.nondim_to_si(ac, f64(b.state[i]), V),
                          eom.Controls(*b.controls_deg[i]), b.T_N[i])
    return r_nd, float(jnp.max(jnp.abs(eom_si.si_rate_to_nondim(ac, X_dot, V))))


def test_start_is_a_complete_model_equilibrium_at_the_chosen_thrust(start, problem, aero,
                                                                    aircraft):
    b = eqc.continue_from(problem, start, dataclasses.replace(
        BASE, parameter="thrust_N", param_min=1e4, param_max=3e4, both_directions=False,
        arclength=dataclasses.replace(BASE.arclength, max_steps=1)))
    assert b.T_N[0] == pytest.approx(0.2 * aircraft.T_max_N, rel=1e-12)
    assert np.max(np.abs(b.state[0] - start.state)) <= 1e-10
    assert max(_residuals(aero, aircraft, b, 0)) <= 1e-10
    assert b.gamma_rad[0] < 0 and 60 < b.V_e_mps[0] < 110      # a descending helix


@pytest.mark.parametrize("name", list(CASES))
def test_every_point_is_an_equilibrium_of_both_models(branches, aero, aircraft, name):
    b = branches[name]
    assert len(b) >= 5 and b.parameter == name
    for i in np.unique(np.linspace(0, len(b) - 1, 10).astype(int)):
        r_nd, r_si = _residuals(aero, aircraft, b, i)
        assert r_nd <= 1e-10 and r_si <= 1e-10, (i, r_nd, r_si)


@pytest.mark.parametrize("name", list(CASES))
def test_both_directions_from_the_start_to_the_range_ends(branches, start, name):
    b = branches[name]
    hold, lo, hi = CASES[name]
    (st,) = b.special_of("start")
    value0 = b.parameter_value[st.index]
    assert 0 < st.index < len(b) - 1
    assert b.parameter_value.min() < value0 < b.parameter_value.max()
    assert np.max(np.abs(b.state[st.index] - start.state)) <= 1e-9
    ends = [b.parameter_value[0], b.parameter_value[-1]]
    assert sorted(ends) == pytest.approx([lo, hi], rel=1e-12)
    assert b.hold == ("thrust" if name == "thrust_N" else hold)
    if name == "thrust_N":
        np.testing.assert_allclose(b.T_N, b.parameter_value, rtol=1e-12)
    elif hold == "speed":
        np.testing.assert_allclose(b.V_e_mps, b.V_e_mps[0], rtol=1e-12)
    else:
        np.testing.assert_allclose(b.T_N, b.T_N[st.index], rtol=1e-12)


def test_backward_run_retraces_the_branch(branches, problem):
    b = branches["de_deg"]
    back = eqc.continue_equilibrium(problem, b.state[-1], b.C_W[-1], b.controls_deg[-1],
                                    dataclasses.replace(BASE, parameter="de_deg", param_min=-3.0,
                                                        param_max=3.0, arclength=dataclasses.
                                                        replace(BASE.arclength, direction=-1)))
    assert back.branch.end_status == EndStatus.LAM_MIN
    assert np.max(np.abs(back.state[-1] - b.state[0])) <= 1e-10
    assert np.all(np.diff(b.parameter_value) > 0)          # no fold: a function of δe
    curve = CubicSpline(b.parameter_value, b.state[:, 1:])
    gap = (back.state[:, 1:] - curve(back.parameter_value)) / eqc.Z_SCALE
    assert np.max(np.abs(gap)) <= 1e-5                     # spline error of the comparison


@pytest.mark.parametrize("name", ["de_deg", "dr_deg"])
def test_newton_at_fixed_values_gives_the_continued_equilibria(branches, problem, aero,
                                                                aircraft, name):
    """SciPy root on the dimensional model at three fixed deflections, from the start point:
    δe at fixed speed (unknowns: 9 states and T), δr at fixed thrust (V and 9 states); the
    continuation run to exactly that deflection ends on the same equilibrium."""
    b = branches[name]
    (st,) = b.special_of("start")
    x0, V0, T0 = b.state[st.index], b.V_e_mps[st.index], b.T_N[st.index]
    X0 = np.asarray(eom_si.nondim_to_si(aircraft, jnp.asarray(x0), V0))
    j = ("da_deg", "de_deg", "dr_deg").index(name)

    @jit
    def f(unknowns, value):
        u = jnp.zeros(3).at[j].set(value)
        if name == "de_deg":        # speed held: thrust is the tenth unknown
            X, T = jnp.concatenate([jnp.array([V0]), unknowns[:9]]), unknowns[9]
        else:
            X, T = unknowns, T0
        rates = eom_si.rhs_si(aero, aircraft, X, eom.Controls(*u), T)
        return eom_si.si_rate_to_nondim(aircraft, rates, X[0])

    jac = jit(jax.jacfwd(f))
    guess = np.append(X0[1:], T0) if name == "de_deg" else X0
    hold, _, _ = CASES[name]
    for value in (-2.5, 1.0, 2.5):
        sol = root(lambda y: np.asarray(f(y, value)), guess,
                   jac=lambda y: np.asarray(jac(y, value)), tol=1e-13)
        assert np.max(np.abs(sol.fun)) <= 1e-12      # (hybr may call 1e-13 "too small")
        X = np.concatenate([[V0], sol.x[:9]]) if name == "de_deg" else sol.x
        state = X / np.asarray(eom_si.nondim_to_si(aircraft, jnp.ones(10), X[0]))
        to_value = dataclasses.replace(
            BASE, parameter=name, hold=hold, param_min=min(0.0, value),
            param_max=max(0.0, value), both_directions=False,
            arclength=dataclasses.replace(BASE.arclength, direction=1 if value > 0 else -1))
        c = eqc.continue_from(problem, eqc.EquilibriumStart(x0, b.C_W[st.index], U0), to_value)
        assert c.parameter_value[-1] == pytest.approx(value, abs=1e-12)
        assert X[0] == pytest.approx(c.V_e_mps[-1], rel=1e-9)
        np.testing.assert_allclose(state, c.state[-1], rtol=0, atol=1e-9)
        if name == "de_deg":
            assert sol.x[9] == pytest.approx(c.T_N[-1], rel=1e-8)


def test_eigenvalues_per_second_and_omega(branches, aircraft):
    b = branches["dr_deg"]
    scale = 2 * b.V_e_mps / aircraft.cbar_m
    np.testing.assert_allclose(b.eigenvalues_per_s, b.eigenvalues * scale[:, None], rtol=1e-14)
    rates = b.state[:, 3:6] * (2 * b.V_e_mps[:, None]) / np.array(
        [aircraft.b_m, aircraft.cbar_m, aircraft.b_m])
    np.testing.assert_allclose(b.omega_radps, np.linalg.norm(rates, axis=1), rtol=1e-12)


def test_bad_choices_are_one_clear_error(problem, start, aircraft):
    with pytest.raises(ConfigError, match="parameter = 'mach'"):
        eqc.EquilibriumContinuationSettings(parameter="mach")
    with pytest.raises(ConfigError, match="T_max_N"):
        eqc.EquilibriumContinuationSettings(parameter="T_max_N")
    with pytest.raises(ConfigError, match=r"param_max = 30.0: outside the range of de_deg"):
        eqc.EquilibriumContinuationSettings(parameter="de_deg", param_max=30.0)
    with pytest.raises(ConfigError, match="param_min = 0.05: outside the range of x_cg"):
        eqc.EquilibriumContinuationSettings(parameter="x_cg", param_min=0.05)
    de = dataclasses.replace(BASE, parameter="de_deg", param_min=-3.0, param_max=3.0)
    off = dataclasses.replace(start, state=start.state + np.r_[0, 0.01, np.zeros(8)])
    with pytest.raises(ConfigError, match=r"not an equilibrium, max \|f\| = .* > continuation"
                                          r"\.start_residual_max"):
        eqc.continue_from(problem, off, de)
    with pytest.raises(ConfigError, match="start de_deg = 0.0 outside"):
        eqc.continue_from(problem, start, dataclasses.replace(de, param_min=1.0))
    with pytest.raises(ConfigError, match="density_kgm3 = 0"):
        eqc.continue_from(eqc.make_problem(problem.aero, dataclasses.replace(
            aircraft, density_kgm3=1.0)), start, dataclasses.replace(BASE, parameter="altitude_m"))


def test_hdf5_round_trip_starts_from_files_and_figure(branches, tmp_path, aircraft):
    path = tmp_path / "b.h5"
    saved = [branches["de_deg"], branches["dr_deg"]]
    save_branches(path, saved, settings=BASE)
    back = read_branches(path)
    for b in saved:
        g = back[b.label]
        assert g["attrs"]["parameter"] == b.parameter and g["attrs"]["parameter_units"] == "deg"
        assert g["attrs"]["hold"] == b.hold and g["attrs"]["start"] == b.start != ""
        np.testing.assert_array_equal(g["columns"]["parameter"], b.parameter_value)
        np.testing.assert_array_equal(g["columns"]["omega_radps"], b.omega_radps)
        np.testing.assert_array_equal(g["eigenvalues"], b.eigenvalues)
        np.testing.assert_array_equal(g["eigenvalues_per_s"], b.eigenvalues_per_s)
    with h5py.File(path, "r") as f:
        assert f["continuation/branches/de_deg@A/eig_per_s_real"].attrs["units"] == "1/s"
    assert set(branches_from_file(path)) == {"de_deg@A", "dr_deg@A"}   # multistart reader
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    with xr.open_dataset(path, group="continuation/branches/dr_deg@A", engine="h5netcdf") as ds:
        assert ds["eig_per_s_real"].dims == ("point", "mode")
    # a point of the file's branch, and the same point as a multistart cluster and a state file
    run = dataclasses.replace(BASE, parameter="x_cg", start="branch", start_file=str(path),
                              start_label="dr_deg@A", start_point=7)
    (from_file,) = starts_from_file(run, "continuation", aircraft, np.zeros(3))
    b = branches["dr_deg"]
    assert from_file.C_W == b.C_W[7] and np.array_equal(from_file.state, b.state[7])
    np.testing.assert_array_equal(from_file.u_deg, b.controls_deg[7])
    V_ref = 120.0
    v = b.V_e_mps[7] / V_ref
    x8 = np.r_[v, b.state[7, 1:3], b.state[7, 3:6] * v, b.state[7, 8:]]
    cl = start_from_cluster(aircraft, x8, V_ref, b.controls_deg[7])
    assert cl.C_W == pytest.approx(b.C_W[7], rel=1e-12)
    np.testing.assert_allclose(cl.state, b.state[7], rtol=1e-12, atol=1e-9)
    state_file = tmp_path / "state.txt"
    np.savetxt(state_file, b.state[7][None])
    run = dataclasses.replace(run, start="state", start_file=str(state_file),
                              start_V_e_mps=float(b.V_e_mps[7]))
    (st,) = starts_from_file(run, "continuation", aircraft, b.controls_deg[7])
    np.testing.assert_allclose(st.state, b.state[7], rtol=1e-15)
    with pytest.raises(ConfigError, match="start_label = 'Z': no such branch"):
        starts_from_file(dataclasses.replace(run, start="branch", start_file=str(path),
                                             start_label="Z"), "continuation", aircraft, U0)
    png = plot_one_parameter(path, tmp_path / "de.png", "de_deg")
    assert png.stat().st_size > 10_000

