"""The 6-D multistart: its core on a manufactured problem with known equilibria, and the
F-16 on a small grid, checked against both independent formulations of the model.

Evidence: every known root is found and nothing else; the unique set and every per-start
result are the same whether the starts run in one chunk or seven, and on a second run;
each F-16 equilibrium is a zero of ``eom.rhs`` (nondimensional, at the reference speed and
at its own speed) and of the dimensional ``eom_si.rhs_si``; the file round-trips and the
figure is drawn from the file. The module fixtures compile each solver once.
"""

import math

import h5py
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._compile import jit
from eqscan._settings import ConfigError
from eqscan.io.checkpoint import ChunkStore, run_chunks
from eqscan.io.multistart_file import read_multistart, save_multistart
from eqscan.model import eom, eom_si
from eqscan.multistart import crosscheck as xc
from eqscan.multistart import equilibrium as eq
from eqscan.multistart.run import (MultistartJob, MultistartSettings, System, aircraft_system,
                                   refiner, run_core, run_multistart, vmapped_loop_cost)
from eqscan.multistart.starts import MultistartGrid, grid_starts
from eqscan.plot.multistart import plot_multistart
from eqscan.solve.batched import BatchSettings
from eqscan.solve.status import Status

# ------------------------------------------------------------------ manufactured problem
# f(x) = (x0² − 1, x1³ − x1, x2 − c x0 x1): roots x0 = ±1, x1 ∈ {−1, 0, 1}, x2 = c x0 x1.
C = 0.5
ROOTS = np.array([(a, b, C * a * b) for a in (-1.0, 1.0) for b in (-1.0, 0.0, 1.0)])


def _manufactured(x, c):
    return jnp.stack([x[0] ** 2 - 1.0, x[1] ** 3 - x[1], x[2] - c * x[0] * x[1]])


def _in_box(x):
    return jnp.all(jnp.abs(x) <= 5.0)


def _system():
    return System(_manufactured, (jnp.float64(C),), np.ones(3), lambda s: np.asarray(s),
                  _in_box, symmetric_index=(1, 2, 2))


MANUFACTURED_STARTS = grid_starts({"a": (-2.4, 2.2, 6), "b": (-1.9, 2.1, 7), "c": (-2, 2, 5)})
SOLVE = BatchSettings(pool_size=64, tol=1e-12)


def _settings(chunk: int) -> MultistartSettings:
    return MultistartSettings(solve=SOLVE, chunk_size=chunk, cluster_tol=1e-6,
                              symmetric_tol=1e-8)


@pytest.fixture(scope="module")
def manufactured_runs():
    n = MANUFACTURED_STARTS.shape[0]
    one = run_core(_system(), MANUFACTURED_STARTS, _settings(n))
    seven = run_core(_system(), MANUFACTURED_STARTS, _settings(math.ceil(n / 7)))
    again = run_core(_system(), MANUFACTURED_STARTS, _settings(n))
    return one, seven, again


def test_manufactured_finds_every_known_root_and_nothing_else(manufactured_runs):
    out = manufactured_runs[0]
    c, ps = out["clusters"], out["per_start"]
    assert len(c["count"]) == len(ROOTS)
    for root in ROOTS:
        gap = np.max(np.abs(c["x"] - root), axis=1)
        assert gap.min() <= 1e-10
    assert c["count"].sum() == np.count_nonzero(ps["status"] == Status.CONVERGED)
    assert np.all(np.diff(c["count"]) <= 0)                   # ordered by basin size
    assert np.array_equal(np.bincount(ps["cluster"][ps["cluster"] >= 0]), c["count"])
    assert np.array_equal(c["symmetric"], np.abs(c["x"][:, 1]) <= 1e-8)
    assert c["symmetric"].sum() == 2
    assert np.all(c["residual"] <= 1e-12)


def test_one_chunk_or_seven_give_the_same_results(manufactured_runs):
    one, seven, _ = manufactured_runs
    for key in ("x", "status", "iterations", "residual", "cluster", "symmetric"):
        np.testing.assert_array_equal(one["per_start"][key], seven["per_start"][key])
    for key in ("x", "count", "representative", "symmetric"):
        np.testing.assert_array_equal(one["clusters"][key], seven["clusters"][key])


def test_second_run_is_identical(manufactured_runs):
    one, _, again = manufactured_runs
    for key in ("x", "status", "iterations", "residual", "cluster"):
        np.testing.assert_array_equal(one["per_start"][key], again["per_start"][key])
    assert one["status_counts"] == again["status_counts"]


def test_resumed_run_from_chunk_store_matches(manufactured_runs, tmp_path):
    """The orchestrator's checkpointing of a job's blocks (as eqscan.study does it): a
    resumed run loads every block and recomputes none, with the same result."""
    one = manufactured_runs[0]
    s = _settings(50)
    store = ChunkStore(tmp_path / "ck", config="manufactured")
    job = MultistartJob(_system(), MANUFACTURED_STARTS, s)
    run_chunks("multistart", job.n_blocks, job.compute_block, store, resume=False)
    again = MultistartJob(_system(), MANUFACTURED_STARTS, s)
    computed = []
    blocks = run_chunks("multistart", again.n_blocks,
                        lambda i: computed.append(i) or again.compute_block(i), store, resume=True)
    resumed = again.finish(blocks)
    assert computed == [] and len(blocks) == again.n_blocks > 1
    for key in ("x", "status", "cluster"):
        np.testing.assert_array_equal(one["per_start"][key], resumed["per_start"][key])


def test_vmapped_loop_cost_counts_the_wait_for_the_slowest():
    cost = vmapped_loop_cost(np.array([1, 1, 1, 9, 2, 2, 2, 2]), batch=4)
    assert cost["lane_iterations_vmapped"] == 4 * 10 + 4 * 3
    assert cost["lane_iterations_pool"] == 8 + 20
    assert cost["vmapped_waste_fraction"] == pytest.approx(1 - 28 / 52)


# ------------------------------------------------------------------ the F-16, small grid
SMALL = MultistartSettings(
    grid=MultistartGrid(v_range_ft_s=(180.0, 330.0), v_count=2, alpha_range_deg=(20.0, 50.0),
                        alpha_count=3, beta_range_deg=(-15.0, 15.0), beta_count=2,
                        omega_range_rad_s=(0.0, 0.8), omega_count=2,
                        theta_range_deg=(-50.0, 15.0), theta_count=2,
                        phi_range_deg=(-150.0, 90.0), phi_count=5),
    chunk_size=200)


@pytest.fixture(scope="module")
def f16(aero, aircraft):
    return run_multistart(aero, aircraft, (0.0, 0.0, 0.0), SMALL)


@pytest.fixture(scope="module")
def model(aero, aircraft):
    """Jitted independent checks (compiled once): eom.rhs, its Jacobian, eom_si.rhs_si."""
    u = eom.Controls()
    return {"rhs": jit(lambda P, x, C_T: eom.rhs(aero, P, x, u, C_T)),
            "jac": jit(lambda P, x, C_T: jax.jacfwd(lambda y: eom.rhs(aero, P, y, u, C_T))(x)),
            "rhs_si": jit(lambda X, T: eom_si.rhs_si(aero, aircraft, X, u, T))}


def test_small_grid_has_the_requested_starts(f16):
    assert SMALL.n_starts == 2 * 3 * 2 * 3 * 2 * 5 == f16["per_start"]["x"].shape[0]
    omega = f16["per_start"]["starts"][:, 3]
    assert set(np.round(omega, 12)) == {-0.8, 0.0, 0.8}       # both senses of rotation


def test_every_f16_equilibrium_is_a_zero_of_both_model_formulations(f16, aero, aircraft, model):
    c = f16["clusters"]
    assert len(c["count"]) >= 3 and not c["symmetric"].all()
    V_ref, T = f16["reference_speed_mps"], f16["thrust_N"]
    pb = eq.make_problem(aero, aircraft, (0, 0, 0), SMALL.thrust_fraction, V_ref)
    x10 = np.stack([np.asarray(eq.full_state(jnp.asarray(x), pb.P)) for x in c["x"]])
    rows = eq.complete_rhs_rows(c["x"], pb)
    assert np.max(np.abs(rows)) <= 1e-10 and np.all(c["residual_rhs"] <= 1e-10)
    for x in x10:           # dimensional 6-DOF with the thrust in N, scaled to t_hat at V_ref
        X_si = eom_si.nondim_to_si(aircraft, jnp.asarray(x), V_ref)
        rate = model["rhs_si"](X_si, T)
        assert np.max(np.abs(eom_si.si_rate_to_nondim(aircraft, rate, V_ref))) <= 1e-10
    own = eq.state_at_own_speed(c["x"], aircraft, V_ref)     # v = 1 at V_e = v V_ref
    for x, V_e in zip(own, c["V_mps"]):
        P = eom.static_lef(aircraft.nondim(aircraft.CW_from_speed(V_e)))
        C_T = T / (0.5 * aircraft.rho_kgm3 * V_e**2 * aircraft.S_m2)
        assert np.max(np.abs(model["rhs"](P, jnp.asarray(x), C_T))) <= 1e-10


def test_f16_equilibria_have_omega_vertical_and_canonical_attitude(f16):
    c = f16["clusters"]
    th, ph = c["theta_rad"], c["phi_rad"]
    assert np.all(np.abs(th) <= np.pi / 2) and np.all(np.abs(ph) <= np.pi)
    down = np.stack([-np.sin(th), np.cos(th) * np.sin(ph), np.cos(th) * np.cos(ph)], axis=1)
    w = np.stack([c["p_radps"], c["q_radps"], c["r_radps"]], axis=1)
    np.testing.assert_allclose(np.cross(w, down), 0.0, atol=1e-9)


def test_f16_eigenvalues_of_the_complete_model(f16, aircraft, model):
    """Recomputed from eom.rhs at the equilibrium's own speed with the real LEF times."""
    c = f16["clusters"]
    assert c["eig"].shape == (len(c["count"]), 10)
    k = int(np.argmax(c["count"]))
    V_e = float(c["V_mps"][k])
    P = aircraft.nondim(aircraft.CW_from_speed(V_e))
    x = jnp.asarray(eq.state_at_own_speed(c["x"][k:k + 1], aircraft, f16["reference_speed_mps"])[0])
    C_T = f16["thrust_N"] / (0.5 * aircraft.rho_kgm3 * V_e**2 * aircraft.S_m2)
    jac = model["jac"](P, x, C_T)
    ev = np.sort_complex(np.linalg.eigvals(np.asarray(jac)))
    np.testing.assert_allclose(np.sort_complex(c["eig"][k]), ev, rtol=1e-9, atol=1e-12)
    assert c["n_unstable"][k] == np.sum(ev.real > SMALL.unstable_tol)
    np.testing.assert_allclose(c["eig_per_s"][k], c["eig"][k] * 2 * V_e / aircraft.cbar_m)


def test_crosscheck_matches_branch_points_and_reports_misses(f16):
    """Synthetic branches through two equilibria (in thrust) and a third far from any."""
    c, V_ref, T = f16["clusters"], f16["reference_speed_mps"], f16["thrust_N"]
    branches = {}
    for k in (0, 1):
        s = np.zeros((3, 10))
        s[:, 0], s[:, 1:3], s[:, 8:10] = 1.0, c["x"][k, 1:3], c["x"][k, 6:8]
        s[:, 3:6] = c["x"][k, 3:6] / c["x"][k, 0]
        branches[f"b{k}"] = {"T_N": np.array([T - 100.0, T + 100.0, T - 50.0]),  # folds back
                             "V_e_mps": np.full(3, c["V_mps"][k]), "state": s}
    far = np.zeros((2, 10))
    far[:, 0], far[:, 1] = 1.0, 0.1
    branches["far"] = {"T_N": np.array([0.0, 2 * T]), "V_e_mps": np.full(2, 100.0), "state": far}
    cc = xc.crosscheck(c["x"], branches, T, V_ref)
    pts, eqs = cc["branch_points"], cc["equilibria"]
    assert list(pts["label"]) == ["b0", "b0", "b1", "b1", "far"]
    assert eqs["branch"][0] == "b0" and eqs["branch"][1] == "b1"
    assert np.all(eqs["distance"][:2] <= 1e-12)
    assert pts["found"].sum() == 2 and not pts["found"][-1]      # b* crossed twice: one found
    assert all(b == "" for b in eqs["branch"][2:])
    assert xc.crossings([0.0, 1.0, 0.0, 1.0], 0.5) == [(0, 0.5), (1, 0.5), (2, 0.5)]


def test_crosscheck_refines_interpolated_branch_points(f16, aero, aircraft):
    """A branch bracketing the thrust with perturbed states: interpolation alone is off by
    more than the refined tolerance, the solver brings the point back onto the equilibrium."""
    c, V_ref, T = f16["clusters"], f16["reference_speed_mps"], f16["thrust_N"]
    own = eq.state_at_own_speed(c["x"][:1], aircraft, V_ref)[0]
    s = np.stack([own + d for d in (0.01, -0.01)])
    s[:, 0] = 1.0
    branch = {"b": {"T_N": np.array([T - 10.0, T + 10.0]),
                    "V_e_mps": c["V_mps"][0] * np.array([1.004, 0.998]), "state": s}}
    raw = xc.crosscheck(c["x"], branch, T, V_ref, tol=xc.TOL_REFINED)
    assert not raw["branch_points"]["found"][0] and raw["equilibria"]["distance"][0] > 1e-4
    system = aircraft_system(aero, aircraft, (0, 0, 0), SMALL)
    cc = xc.crosscheck(c["x"], branch, T, V_ref, refine=refiner(system, SMALL))
    assert cc["branch_points"]["refined"][0] and cc["branch_points"]["found"][0]
    assert cc["equilibria"]["branch"][0] == "b" and cc["equilibria"]["distance"][0] <= 1e-8


def test_file_round_trip_and_figure_from_the_file(f16, tmp_path):
    path = tmp_path / "ms.h5"
    c = f16["clusters"]
    branches = {"b0": {"T_N": np.array([0.0, 2 * f16["thrust_N"]]), "V_e_mps": np.full(2, 70.0),
                       "state": np.tile(np.r_[1.0, np.zeros(9)], (2, 1))}}
    cc = xc.crosscheck(c["x"], branches, f16["thrust_N"], f16["reference_speed_mps"])
    save_multistart(path, f16, cc)
    m = read_multistart(path)
    ps = f16["per_start"]
    for key in ("starts", "x", "status", "iterations", "residual", "cluster"):
        np.testing.assert_array_equal(m["per_start"][key], ps[key])
    np.testing.assert_array_equal(m["per_start"]["symmetric"], ps["symmetric"].astype(np.uint8))
    for key in ("count", "representative", "n_unstable", "V_mps", "alpha_rad", "residual"):
        np.testing.assert_array_equal(m["clusters"][key], c[key])
    np.testing.assert_array_equal(m["eigenvalues"], c["eig"])
    assert m["status_meanings"][int(Status.LOCAL_MIN)] == "local_minimum_of_residual"
    assert m["attrs"]["n_clusters"] == len(c["count"])
    assert m["attrs"]["status_counts"] == f16["status_counts"]
    assert m["crosscheck"]["branch_points"]["label"].tolist() == ["b0"]
    with h5py.File(path, "r") as h5:
        assert h5["multistart/x"].attrs["long_name"]
        assert h5["multistart/clusters/V_mps"].attrs["units"] == "m/s"
    png = plot_multistart(path, tmp_path / "ms.png")
    assert png.stat().st_size > 10_000
    path.unlink()                          # the figure needed nothing but the file
    assert png.exists()


def test_the_basin_bars_stack_each_groups_fractions_in_the_equilibria_colours():
    from eqscan.plot.multistart import _stacked_bars
    frac = np.array([[0.5, 0.0, 0.5], [0.25, 0.25, 0.5]])        # 2 groups, 2 equilibria + grey
    colours = np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0.75, 0.75, 0.75, 1]], float)
    bars = _stacked_bars(np.array([10.0, 20.0]), frac, 4.0, colours)
    boxes = [(p.vertices[:4, 0].min(), p.vertices[:4, 0].max(), p.vertices[:4, 1].min(),
              p.vertices[:4, 1].max()) for p in bars.get_paths()]
    assert boxes == [(8, 12, 0, 0.5), (8, 12, 0.5, 1), (18, 22, 0, 0.25), (18, 22, 0.25, 0.5),
                     (18, 22, 0.5, 1)]                       # the zero share is not drawn
    np.testing.assert_array_equal(bars.get_facecolors(), colours[[0, 2, 0, 1, 2]])


def test_multistart_file_opens_in_xarray(f16, tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    path = tmp_path / "ms.h5"
    save_multistart(path, f16)
    ds = xr.open_dataset(path, group="multistart", engine="h5netcdf")
    assert ds["x"].dims == ("start", "unknown") and ds["status"].sizes["start"] == SMALL.n_starts
    ds.close()


def test_settings_are_validated():
    with pytest.raises(ConfigError, match="thrust_fraction"):
        MultistartSettings(thrust_fraction=5.0)
    with pytest.raises(ConfigError, match="omega_sense"):
        MultistartSettings(omega_sense="left")
    assert MultistartSettings().n_starts >= 63_000


def test_a_systems_own_case_arguments_give_its_residual(aero, aircraft):
    """``residual(X, *system.case_residual_args)`` is the system's own case (controls,
    thrust) of the family's shared residual: what callers outside the pool (the baselines)
    evaluate."""
    settings = MultistartSettings(thrust_fraction=0.3)
    systems = [aircraft_system(aero, aircraft, u, settings) for u in ((1.0, -2.0, 3.0),
                                                                      (0.0, 5.0, 0.0))]
    X = jnp.asarray([1.1, 0.6, 0.1, 0.02, 0.01, 0.03, 0.2, -0.4])
    for s, u in zip(systems, ((1.0, -2.0, 3.0), (0.0, 5.0, 0.0))):
        pb = eq.make_problem(aero, aircraft, u, 0.3, settings.reference_speed_mps)
        np.testing.assert_allclose(s.residual(X, *s.case_residual_args), eq.residual(X, pb),
                                   rtol=1e-14, atol=1e-14)
    assert not np.allclose(systems[0].residual(X, *systems[0].case_residual_args),
                           systems[1].residual(X, *systems[1].case_residual_args))


@pytest.mark.slow          # two compilations of the F-16 pool (≈ 30 s)
def test_the_f16_lane_pool_is_kept_traced_and_gives_the_bits_of_jit(aero, aircraft, tmp_path,
                                                                     monkeypatch):
    """The pool of the F-16 residual (module-level functions) is stored as a traced module
    (``eqscan._traced``): a second "process" (a fresh wrapper) loads it without tracing,
    and both give per start the bits of the plain jitted pool (no trace directory)."""
    from eqscan import _traced
    from eqscan.solve import batched

    system = aircraft_system(aero, aircraft, (0, 0, 0), SMALL)
    x0 = system.to_unknowns(SMALL.starts()[:150])
    solve = lambda: system.solve(x0, SOLVE)
    monkeypatch.setattr(_traced, "_directory", lambda: None)
    batched._pool_step.cache_clear()
    plain = solve()
    monkeypatch.setattr(_traced, "_directory", lambda: tmp_path / "eqscan_traced")
    exports, export = [], _traced._export
    monkeypatch.setattr(_traced, "_export", lambda *a: exports.append(1) or export(*a))
    runs = []
    for _ in range(2):                       # export and store, then load in a new wrapper
        batched._pool_step.cache_clear()
        runs.append(solve())
    assert len(exports) == 1                 # traced once: the second wrapper loaded it
    assert len(list((tmp_path / "eqscan_traced").glob("solve_pool-*.bin"))) == 1
    assert np.any(plain.status == Status.CONVERGED)
    for r in runs:
        for name in ("x", "status", "iterations", "residual_norm"):
            np.testing.assert_array_equal(getattr(r, name), getattr(plain, name))


@pytest.mark.slow          # two compilations of the F-16 pool (≈ 20 s)
def test_the_f16_pool_gives_the_same_bits_in_blocks_of_32_and_128(aero, aircraft):
    """The CPU's default evaluation block (128 lanes) against blocks of 32: per start the
    same bits on the F-16 problem (each lane's arithmetic is its own, and XLA compiles it
    alike for both widths)."""
    system = aircraft_system(aero, aircraft, (0, 0, 0), SMALL)
    x0 = system.to_unknowns(SMALL.starts()[:600])
    solve = lambda block: system.solve(x0, BatchSettings(pool_size=256, eval_block=block,
                                                         threads=1))
    a, b = solve(32), solve(128)
    assert np.sum(a.status == Status.CONVERGED) > 50
    for name in ("x", "status", "iterations", "residual_norm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
