"""Equations of motion: Eqs. (1)-(8) as derived against the independent dimensional 6-DOF."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqscan._compile import jit
from eqscan.model import eom, eom_si


def _random_case(rng, ac):
    V_e = rng.uniform(60, 250)
    x = jnp.array([rng.uniform(0.5, 1.5), np.deg2rad(rng.uniform(-20, 90)),
                   np.deg2rad(rng.uniform(-30, 30)), *rng.uniform(-0.08, 0.08, 3),
                   *rng.uniform(-5, 35, 2), *rng.uniform(-1.5, 1.5, 2)])
    u = eom.Controls(*rng.uniform([-21, -25, -30], [21, 25, 30]))
    return V_e, x, u, rng.uniform(-0.1, 0.6)


def test_nondimensional_equals_dimensional_at_random_states(aero, aircraft, rng):
    f_nd = jit(lambda P, x, u, ct: eom.rhs(aero, P, x, u, ct))
    f_si = jit(lambda X, u, T: eom_si.rhs_si(aero, aircraft, X, u, T))
    worst = 0.0
    for _ in range(150):
        V_e, x, u, C_T = _random_case(rng, aircraft)
        P = aircraft.nondim(aircraft.CW_from_speed(V_e))
        thrust = C_T * 0.5 * aircraft.rho_kgm3 * V_e**2 * aircraft.S_m2
        a = f_nd(P, x, u, C_T)
        b = eom_si.si_rate_to_nondim(aircraft, f_si(eom_si.nondim_to_si(aircraft, x, V_e), u, thrust), V_e)
        worst = max(worst, float(jnp.max(jnp.abs(a - b) / jnp.maximum(jnp.abs(a), 1e-9))))
    assert worst <= 1e-10


def test_gravity_and_engine_terms_are_exercised(aero, aircraft, rng):
    """The agreement above must not hold with a wrong gravity or engine term."""
    V_e, x, u, C_T = _random_case(rng, aircraft)
    P = aircraft.nondim(aircraft.CW_from_speed(V_e))
    rhs = jit(eom.rhs)                  # compiled (twice: C_W given or not), not op by op
    a = rhs(aero, P, x, u, C_T)
    wrong_h = rhs(aero, P.__class__(**{**P.__dict__, "h": -P.h}), x, u, C_T)
    assert jnp.max(jnp.abs(a - wrong_h)[3:6]) > 1e-8
    wrong_g = rhs(aero, P, x, u, C_T, C_W=1.01 * P.C_W)
    assert jnp.max(jnp.abs(a - wrong_g)[:3]) > 1e-6


def test_rhs_jacobian_forward_reverse_and_fd(aero, aircraft, rng):
    V_e, x, u, C_T = _random_case(rng, aircraft)
    P = aircraft.nondim(aircraft.CW_from_speed(V_e))
    f = jit(lambda z: eom.rhs(aero, P, z, u, C_T))     # compiled once, not op by op
    jf, jr = jit(jax.jacfwd(f))(x), jit(jax.jacrev(f))(x)
    np.testing.assert_allclose(jf, jr, rtol=1e-11, atol=1e-13)
    h = 1e-6
    fd = jnp.stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in jnp.eye(10)], axis=1)
    np.testing.assert_allclose(jf, fd, rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("flip", [False, True])
def test_vertical_axis_attitude_zeroes_euler_rates(aircraft, rng, flip):
    A = aircraft.b_m / aircraft.cbar_m
    for _ in range(20):
        p, q, r = rng.uniform(-0.1, 0.1, 3)
        theta, phi = eom.vertical_axis_attitude(A, p, q, r, flip)
        assert abs(q * np.cos(phi) - r * np.sin(phi) / A) < 1e-14
        assert abs(p + (A * q * np.sin(phi) + r * np.cos(phi)) * np.tan(theta)) < 1e-13
        # dimensional body rates are parallel to the vertical (0, 0, 1) in body axes
        w = np.array([p * 2 / aircraft.b_m, q * 2 / aircraft.cbar_m, r * 2 / aircraft.b_m])
        down = np.array([-np.sin(theta), np.cos(theta) * np.sin(phi), np.cos(theta) * np.cos(phi)])
        np.testing.assert_allclose(np.cross(w, down), 0, atol=1e-14)
