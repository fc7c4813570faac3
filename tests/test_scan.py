"""Zero-gravity scan: reduced formulas vs the complete model, seeding on a manufactured
problem, the equilibria of the default case verified on independent models, grid-
resolution invariance, flags instead of NaN at α = 90°."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._compile import jit
from eqscan.model import eom, eom_si
from eqscan.scan.driver import ScanSettings, scan
from eqscan.scan.grid import (BLOCK_POINTS, FLAG_COS_ALPHA, FLAG_OUT_OF_TABLE, UNUSABLE,
                              GridSettings, block_fields, block_rows, crossing_cells,
                              evaluate_blocks, iter_blocks, make_block_fn)
from eqscan.scan.reduced import reduced_at_points
from eqscan.solve.newton import newton
from eqscan.solve.status import Status

WINDOW = dict(alpha_min_deg=28.0, alpha_max_deg=42.0, beta_min_deg=-20.0, beta_max_deg=16.0)


@pytest.fixture(scope="module")
def default_scan(aero, aircraft):
    return scan(aero, aircraft, (0.0, 0.0, 0.0), ScanSettings())


def _state(y):
    return jnp.concatenate([jnp.ones(1), jnp.asarray(y), jnp.zeros(2)])


# the complete model's rows and the reduced formulas, compiled once for the point checks
# below (op by op they cost ~30 s CPU)
_rhs_speed_balanced = jit(eom.rhs_speed_balanced)
_body_coefficients = jit(eom.body_coefficients)
_reduced_at_points = jit(reduced_at_points)


def test_eqs_10_11_follow_from_the_complete_model(aero, aircraft, rng):
    """α̇, β̇ of Eqs. (10), (11) = rows of the complete model with C_T from v̇ = 0 (C_W = 0)."""
    P = eom.static_lef(aircraft.nondim(0.0))
    for _ in range(50):
        y = np.array([np.deg2rad(rng.uniform(-15, 80)), np.deg2rad(rng.uniform(-28, 28)),
                      *rng.uniform(-0.05, 0.05, 3), 20.0, 21.0])
        f, C_T = _rhs_speed_balanced(aero, P, _state(y), eom.Controls(), 0.0)
        Cx, Cy, Cz, *_ = _body_coefficients(aero, P, _state(y), eom.Controls())
        a, b, p, q, r = y[:5]
        ca, sa, cb, tb = np.cos(a), np.sin(a), np.cos(b), np.tan(b)
        alpha_dot = q - (r * sa + p * ca) * tb / P.A + (Cy * sa * tb + Cz) / (2 * P.mu * ca * cb)
        beta_dot = (p * sa - r * ca) / P.A + Cy / (2 * P.mu * cb)
        np.testing.assert_allclose([f[1], f[2]], [alpha_dot, beta_dot], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(C_T, -(Cx + Cy * tb / ca + Cz * np.tan(a)), rtol=1e-12)


def test_eqs_12_to_21_zero_the_complete_model(aero, aircraft, rng):
    """With p a root of Eq. (18) and q, r from Eq. (12): α̇ = β̇ = 0, the roll equation holds,
    and σ_q, σ_r equal q̇ and (Iz ṙ − Ixz ṗ)/Iz of the complete model."""
    P0 = aircraft.nondim(0.0)
    P = eom.static_lef(P0)
    n_checked = 0
    while n_checked < 30:
        a, b = np.deg2rad(rng.uniform(-15, 80)), np.deg2rad(rng.uniform(-28, 28))
        fr = _reduced_at_points(aero, P0, a, b, eom.Controls())
        if fr.delta <= 0:
            continue
        for k in range(2):
            lc, lef = eom.lef_equilibrium_deg(P0, a)
            y = np.array([a, b, fr.p[k], fr.q[k], fr.r[k], lc, lef])
            f, _ = _rhs_speed_balanced(aero, P, _state(y), eom.Controls(), 0.0)
            scale = max(1.0, abs(float(fr.p[k])) ** 2)
            assert abs(f[1]) < 1e-11 * scale and abs(f[2]) < 1e-11 * scale
            roll = P.Ix * f[3] - P.Ixz * f[5]
            yaw = P.Iz * f[5] - P.Ixz * f[3]
            assert abs(roll) < 1e-10 * scale
            np.testing.assert_allclose(f[4], fr.sigma_q[k], rtol=1e-9, atol=1e-13 * scale)
            np.testing.assert_allclose(yaw / P.Iz, fr.sigma_r[k], rtol=1e-9, atol=1e-13 * scale)
        n_checked += 1


def test_seeding_and_newton_on_a_manufactured_problem():
    """σ_q = (α − a)(α − a') ..., σ_r = ... with four known common zeros: all found, once."""
    roots = np.array([[0.3, -0.2], [0.3, 0.25], [0.7, -0.2], [0.7, 0.25]])
    sq = lambda a, b: (a - 0.3) * (a - 0.7) * (1 + 0.3 * b)
    sr = lambda a, b: (b + 0.2) * (b - 0.25) * (1 + 0.2 * a) + 0.1 * (a - 0.3) * (a - 0.7)
    for step in (0.01, 0.005):
        a = np.arange(0.0, 1.0 + step / 2, step)
        b = np.arange(-0.5, 0.5 + step / 2, step)
        A, B = np.meshgrid(a, b, indexing="ij")
        cells = np.asarray(crossing_cells(sq(A, B), sr(A, B), np.ones_like(A, bool)))
        i, j = np.nonzero(cells)
        starts = np.stack([(a[i] + a[i + 1]) / 2, (b[j] + b[j + 1]) / 2], 1)
        f = lambda z: jnp.stack([sq(z[0], z[1]), sr(z[0], z[1])])
        sol = jax.vmap(lambda z0: newton(f, z0, tol=1e-14))(jnp.asarray(starts))
        assert np.all(np.asarray(sol.status) == Status.CONVERGED)
        found = np.unique(np.round(np.asarray(sol.x), 9), axis=0)
        assert found.shape == roots.shape
        np.testing.assert_allclose(found, roots, atol=1e-10)


def test_default_equilibria_satisfy_independent_models(default_scan, aero, aircraft):
    eq = default_scan.equilibria
    assert len(eq["root"]) >= 1
    P = eom.static_lef(aircraft.nondim(0.0))
    ac0 = dataclasses.replace(aircraft, H_engine_kgm2s=0.0, g_mps2=0.0)
    V_e = 120.0
    for y, C_T in zip(eq["y"], eq["C_T"]):
        x = _state(y)
        f = eom.rhs(aero, P, x, eom.Controls(), C_T, 0.0)          # the 7th-order system
        assert np.max(np.abs(f[1:8])) <= 1e-10 and abs(f[0]) <= 1e-12
        # dimensional model, g = 0, H = 0 (the paper's hypotheses), thrust balancing drag
        X = eom_si.nondim_to_si(ac0, x, V_e)
        T = C_T * 0.5 * ac0.rho_kgm3 * V_e**2 * ac0.S_m2
        dX = eom_si.si_rate_to_nondim(ac0, eom_si.rhs_si(aero, ac0, X, eom.Controls(), T), V_e)
        assert np.max(np.abs(dX[:8])) <= 1e-10


@pytest.mark.slow
def test_refinement_pool_and_vmapped_newton_reach_the_same_equilibria(default_scan, aero,
                                                                       aircraft):
    """The refinement's 7th-order Newton (a lane pool, one trial an iteration) and the
    vmapped line-search Newton of eqscan.solve.newton, from the default scan's equilibria
    moved by up to 2 % of their scale, converge to the same points (1e-10), which are the
    scan's."""
    from eqscan.scan.refine import (Y_SCALE, RefineSettings, make_refiner, reduced7_residual,
                                    refiner_params, search_box)
    y_eq = default_scan.equilibria["y"]
    rng = np.random.default_rng(7)
    y0 = np.repeat(y_eq, 3, axis=0) * (1 + 0.02 * rng.uniform(-1, 1, (3 * len(y_eq), 7)))
    box = search_box((-20.0, 90.0, -30.0, 30.0))
    pool = make_refiner(aero, aircraft, RefineSettings())["newton7"](
        y0, np.zeros((1, 3)), np.zeros(len(y0), int), box)
    P = refiner_params(aircraft, RefineSettings())["eq"]
    inside = lambda y: jnp.all((y[:2] >= box[:2]) & (y[:2] <= box[2:]))
    ref = jax.jit(jax.vmap(lambda y: newton(lambda z: reduced7_residual(z, aero, P, jnp.zeros(3)),
                                            y, tol=1e-14, max_iter=40, x_scale=Y_SCALE,
                                            in_range=inside)))(jnp.asarray(y0))
    assert np.all(pool.status == Status.CONVERGED) and np.all(np.asarray(ref.status) == 0)
    np.testing.assert_allclose(pool.x / Y_SCALE, np.asarray(ref.x) / Y_SCALE, rtol=0, atol=1e-10)
    np.testing.assert_allclose(pool.x / Y_SCALE, np.repeat(y_eq, 3, axis=0) / Y_SCALE, atol=1e-10)


def test_halving_the_grid_finds_the_same_equilibria(aero, aircraft):
    sets = []
    for step in (0.2, 0.1):
        s = ScanSettings(grid=GridSettings(step_deg=step, **WINDOW), store_fields=False)
        sets.append(scan(aero, aircraft, (0.0, 0.0, 0.0), s).equilibria["y"])
    assert len(sets[0]) >= 2 and sets[0].shape == sets[1].shape
    np.testing.assert_allclose(sets[0], sets[1], atol=1e-9)


def test_default_scan_matches_window_scan(default_scan, aero, aircraft):
    """Equilibria inside the window are the same whichever grid found them."""
    s = ScanSettings(grid=GridSettings(step_deg=0.25, **WINDOW), store_fields=False)
    small = scan(aero, aircraft, (0.0, 0.0, 0.0), s).equilibria["y"]
    big = default_scan.equilibria["y"]
    a, b = np.rad2deg(big[:, 0]), np.rad2deg(big[:, 1])
    inside = big[(a >= 28) & (a <= 42) & (b >= -20) & (b <= 16)]
    np.testing.assert_allclose(small, inside, atol=1e-9)


@pytest.mark.parametrize("n_alpha, n_beta, cap", [(1101, 601, 0), (1101, 601, 128), (2, 5, 0),
                                                   (4283, 2335, 0), (57, 145, 7), (9, 3, 100)])
def test_blocks_are_near_equal_and_cover_every_cell_row_once(n_alpha, n_beta, cap):
    rows = block_rows(n_alpha, n_beta, cap)
    blocks = list(iter_blocks(n_alpha, rows))
    sizes = [b - a for a, b in blocks]
    assert blocks[0][0] == 0 and blocks[-1][1] == n_alpha - 1
    assert all(b0[1] == b1[0] for b0, b1 in zip(blocks, blocks[1:]))      # no gap, no overlap
    assert set(sizes[:-1]) <= {rows} and sizes[-1] <= rows
    assert len(blocks) * rows - (n_alpha - 1) < len(blocks)   # padding: < 1 row a block
    assert rows <= cap if cap else (rows + 1) * n_beta <= BLOCK_POINTS or rows == 1
    fewest = -(-(n_alpha - 1) // (cap or max(1, BLOCK_POINTS // n_beta - 1)))
    assert len(blocks) == fewest                       # no more blocks than the cap needs


def test_any_blocking_gives_the_same_flags_cells_and_fields(aero, aircraft):
    """Blocks of 10 (the last of 6) or all 56 cell rows: the same flags and crossing cells,
    fields equal to rounding (the table product's summation order depends on the block's
    shape)."""
    g = GridSettings(step_deg=0.25, **WINDOW)
    a, b = g.axes_deg()
    fn, P, U = make_block_fn(aero), aircraft.nondim(0.0), jnp.zeros((1, 3))

    def grid(chunk_rows):
        out = list(evaluate_blocks(fn, P, a, jnp.deg2rad(b), U, chunk_rows))
        return {k: np.concatenate([blk[k] if k == "cells" or i == len(out) - 1
                                   else blk[k][..., :-1, :] for i, blk in enumerate(out)],
                                  axis=-2) for k in out[0]}
    ref = grid(0)
    assert block_rows(a.size, b.size) == a.size - 1          # one block
    other = grid(10)
    for k in ("flags", "cells"):
        np.testing.assert_array_equal(other[k], ref[k], err_msg=k)
    for k in ("sigma_q", "sigma_r", "p_hat", "q_hat", "r_hat", "delta"):
        np.testing.assert_allclose(other[k], ref[k], rtol=1e-11, atol=1e-13, err_msg=k)
    assert ref["cells"].sum() >= 2       # and the same cells seed the same refinement


def test_jit_and_non_jit_agree(aero, aircraft):
    P = aircraft.nondim(0.0)
    a, b = jnp.deg2rad(jnp.array([35.0, 50.0])), jnp.deg2rad(jnp.array([5.0, -7.0]))
    f = lambda a, b: reduced_at_points(aero, P, a, b, eom.Controls(1.0, -2.0, 3.0))
    jitted = jit(f)(a, b)
    with jax.disable_jit():
        plain = f(a, b)
    for x, y in zip(jitted, plain):
        np.testing.assert_allclose(x, y, rtol=1e-13, atol=1e-15)


def test_grid_straddling_alpha_90_gives_flags_not_nan(aero, aircraft):
    P = aircraft.nondim(0.0)
    alpha = jnp.deg2rad(jnp.linspace(85.0, 95.0, 101))
    beta = jnp.deg2rad(jnp.linspace(-10.0, 10.0, 21))
    out = {k: np.asarray(v) for k, v in block_fields(aero, P, alpha, beta, eom.Controls()).items()}
    flags = out["flags"]
    for name in ("sigma_q", "sigma_r", "p_hat"):
        bad = ~np.isfinite(out[name])
        assert np.all((flags[bad] & UNUSABLE) != 0), name
        assert np.all(np.isfinite(out[name][(flags & UNUSABLE) == 0]))
    a_deg = np.rad2deg(np.asarray(alpha))
    assert np.all(flags[:, a_deg > 90.0 + 1e-9] & FLAG_OUT_OF_TABLE)
    assert np.all(flags[:, np.abs(a_deg - 90.0) < 0.05] & FLAG_COS_ALPHA)


def test_many_control_vectors_in_one_call(aero, aircraft, default_scan):
    U = np.array([[0.0, 0.0, 0.0], [2.0, -3.0, 4.0]])
    s = ScanSettings(grid=GridSettings(step_deg=0.25, **WINDOW), store_fields=False)
    res = scan(aero, aircraft, U, s)
    eq = res.equilibria
    assert set(np.unique(eq["control_index"])) <= {0, 1}
    single = scan(aero, aircraft, U[1], s).equilibria["y"]
    np.testing.assert_allclose(eq["y"][eq["control_index"] == 1], single, atol=1e-9)
