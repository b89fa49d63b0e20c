"""plant.dynamics: equations of motion, hover linearisation, integration accuracy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant import reference
from plant.dynamics import full_state_derivative, make_derivative
from plant.hexacopter import Hexacopter
from plant.params import HEXA_XL, hover_rotor_speed_rad_s, mixing_matrix

P = HEXA_XL
W_HOVER = hover_rotor_speed_rad_s(P)
AIR = [0.0] * 6 + [0.0, 0.0, -20.0] + [0.0] * 3  # at rest, 20 m up


def accelerations(s12, omega, **kw):
    """Body derivative with each rotor's inflow solved and no rotor acceleration."""
    h = reference.held_inputs(P, s12, omega, **kw)
    f = make_derivative(P)
    return f(list(s12), list(omega), [0.0] * 6, h)


def test_fast_derivative_equals_numpy_reference_at_random_states():
    rng = np.random.default_rng(1)
    f = make_derivative(P)
    for k in range(40):
        s = list(rng.normal(0, 1, 12) * [3, 3, 2, 1, 1, 1, 5, 5, 1, 0.4, 0.4, 3])
        s[8] = -0.15 if k % 2 else -10.0  # half the cases with the feet in the ground
        om = list(rng.uniform(0, 850, 6))
        om[k % 6] = 0.0  # a stopped rotor
        omd = list(rng.normal(0, 500, 6))
        h = reference.held_inputs(
            P,
            s,
            om,
            effectiveness=list(rng.uniform(0, 1.2, 6)),
            wind_ned_m_s=list(rng.normal(0, 3, 3)),
            ground=bool(k % 2),
        )
        h[21:27] = list(rng.normal(0, 2, 6))
        fast = np.array(f(s, om, omd, h))
        ref = reference.derivative(P, s, om, omd, h)
        np.testing.assert_allclose(fast, ref, rtol=1e-9, atol=1e-9)


def test_hover_trim_gives_near_zero_accelerations():
    d = accelerations(AIR, [W_HOVER] * 6)
    assert max(abs(x) for x in d[:6]) < 1e-3 * P.gravity_m_s2
    assert max(abs(x) for x in d[6:]) == 0.0


def test_numerical_jacobian_at_hover_matches_mixing_matrix_within_2_percent():
    e = mixing_matrix(P)
    jac = np.zeros((4, 6))
    dw = 1e-3 * W_HOVER
    for i in range(6):
        up = [W_HOVER] * 6
        dn = [W_HOVER] * 6
        up[i] += dw
        dn[i] -= dw
        a_up, a_dn = accelerations(AIR, up), accelerations(AIR, dn)
        jac[:, i] = [(a_up[k] - a_dn[k]) / (2 * dw) for k in (2, 3, 4, 5)]
    scale = np.abs(e).max(axis=1, keepdims=True)
    np.testing.assert_allclose(jac / scale, e / scale, atol=0.02)
    # the pseudo-inverse of the measured Jacobian has the (2.32) structure:
    pinv = np.linalg.pinv(jac)
    assert np.allclose(pinv[:, 0], pinv[0, 0], rtol=0.02)  # collective: equal for all rotors
    np.testing.assert_allclose(pinv[[0, 3], 1], 0.0, atol=0.02 * np.abs(pinv[:, 1]).max())
    assert np.sign(pinv[:, 3]).tolist() == [-1, 1, -1, 1, -1, 1]
    np.testing.assert_allclose(pinv, np.linalg.pinv(e), rtol=0.02, atol=0.02 * np.abs(pinv).max())


@pytest.mark.parametrize("axis", [0, 1, 2, 3], ids=["collective", "roll", "pitch", "yaw"])
@pytest.mark.parametrize("formulation", ["omega", "omega_squared"])
def test_pure_axis_input_moves_only_its_own_axis_near_hover(axis, formulation):
    """Commands through pinv(E) (2.32). In rotor speed (2.22) the decoupling holds
    for small commands; in squared speed (section 2.6.4) also for large ones."""
    e = mixing_matrix(P, formulation)
    cmd = np.zeros(4)
    if formulation == "omega":
        cmd[axis] = [-0.2, 0.2, 0.2, 0.05][axis]  # m/s^2 or rad/s^2
        omega = W_HOVER + np.linalg.pinv(e) @ cmd
    else:
        cmd[axis] = [-2.0, 2.0, 2.0, 0.5][axis]
        omega = np.sqrt(W_HOVER**2 + np.linalg.pinv(e) @ cmd)
    base = np.array(accelerations(AIR, [W_HOVER] * 6))
    d = np.array(accelerations(AIR, list(omega))) - base
    got = d[[2, 3, 4, 5]]
    assert got[axis] == pytest.approx(cmd[axis], rel=0.03)
    others = np.delete(got, axis)
    assert np.all(np.abs(others) < 0.01 * abs(cmd[axis]))
    assert abs(d[0]) < 1e-6 and abs(d[1]) < 1e-6  # no horizontal acceleration either


def test_rk4_agrees_with_solve_ivp_over_a_manoeuvre():
    """A 2 s climbing, rolling, yawing manoeuvre: plant RK4 at 1 kHz vs scipy's RK45.

    The battery is made ideal (no resistance, no discharge) so that the motor targets stay
    constant, as in the reference ODE."""
    p = dataclasses.replace(
        P,
        battery_internal_resistance_ohm=0.0,
        battery_polarisation_resistance_ohm=0.0,
        battery_capacity_ah=1e9,
    )
    hx = Hexacopter(p, seed=0, initial_position_m=(0.0, 0.0, -20.0))
    s0 = [1.0, -0.5, 0.2, 0.1, -0.2, 0.3, 0.0, 0.0, -20.0, 0.05, -0.05, 0.2]
    om0 = [W_HOVER] * 6
    hx.set_state(s0, om0)
    sp = [150, 130, 140, 135, 145, 128]
    hx.set_motor_setpoints(sp)
    om_ss = list(hx._om_ss)
    g = full_state_derivative(P)

    # the reference solves the inflow continuously (every evaluation)
    def rhs(_t, y):
        hh = reference.held_inputs(P, y[:12], y[12:], omega_target=om_ss)
        return g(list(y), hh)

    sol = solve_ivp(rhs, (0.0, 2.0), s0 + om0, rtol=1e-9, atol=1e-9, method="RK45")
    hx.advance_to(2.0)
    got = np.array(hx.state_vector())
    want = sol.y[:, -1]
    np.testing.assert_allclose(got[6:9], want[6:9], atol=2e-3)  # position, m
    np.testing.assert_allclose(got[0:6], want[0:6], atol=2e-3)  # velocities, rates
    np.testing.assert_allclose(got[9:12], want[9:12], atol=2e-4)  # attitude, rad
    np.testing.assert_allclose(got[12:], want[12:], rtol=1e-6)  # rotor speeds (exact lag)
    assert abs(want[8] - s0[8]) > 1.0  # it really manoeuvred


def test_angular_momentum_is_conserved_without_thrust_and_drag():
    """No air, no gravity: body plus rotor angular momentum stays constant in the
    earth frame while the body tumbles and the motors speed up and slow down."""
    p = dataclasses.replace(P, air_density_kg_m3=0.0, gravity_m_s2=0.0)
    hx = Hexacopter(p, seed=0, initial_position_m=(0.0, 0.0, -50.0))
    om = [400.0, 420.0, 410.0, 380.0, 300.0, 390.0]
    hx.set_state([0.0] * 3 + [0.8, -0.5, 1.2] + [0.0, 0.0, -50.0, 0.1, 0.2, 0.3], om)
    hx.set_motor_setpoints([200, 0, 120, 0, 60, 30])  # motor torques are internal
    inertia = np.diag([p.inertia_xx_kg_m2, p.inertia_yy_kg_m2, p.inertia_zz_kg_m2])
    d = np.array(p.rotor_spin, dtype=float)

    def momentum_earth():
        s = hx.state_vector()
        rot = reference.rotation_earth_to_body(*s[9:12])
        h_body = inertia @ np.array(s[3:6]) + np.array(
            [0.0, 0.0, p.rotor_inertia_kg_m2 * float(np.sum(d * np.array(s[12:])))]
        )
        return rot.T @ h_body

    h0 = momentum_earth()
    hx.advance_to(5.0)
    h1 = momentum_earth()
    rates = hx.truth.body_rates_rad_s
    assert np.linalg.norm(np.array(rates) - [0.8, -0.5, 1.2]) > 0.1  # it tumbled
    assert abs(hx.truth.rotor_speed_rad_s[1] - om[1]) > 100.0  # the rotors changed speed
    np.testing.assert_allclose(h1, h0, rtol=1e-7, atol=1e-9)
    assert math.isclose(np.linalg.norm(h1), np.linalg.norm(h0), rel_tol=1e-8)


def test_unrolled_rk4_step_equals_the_textbook_formula():
    from plant.dynamics import RK4_STEP

    rng = np.random.default_rng(7)
    a = rng.normal(0, 1, (12, 12))

    def f(s, om, _omd, _h):
        return list(a @ np.array(s) + om[0])

    s = list(rng.normal(0, 1, 12))
    dt = 0.01
    om_mid, om_end = [0.3] * 6, [0.7] * 6
    omd, h = [0.0] * 6, [0.0] * 30  # unused by f; typed lists as the plant passes them
    k1 = f(s, [0.0] * 6, None, None)
    got = RK4_STEP(f, s, k1, om_mid, omd, om_end, omd, h, dt)
    x = np.array(s)
    k1 = np.array(k1)
    k2 = np.array(f(list(x + dt / 2 * k1), om_mid, None, None))
    k3 = np.array(f(list(x + dt / 2 * k2), om_mid, None, None))
    k4 = np.array(f(list(x + dt * k3), om_end, None, None))
    want = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


def test_first_stage_derivative_with_fused_inflow_equals_solving_then_evaluating():
    from plant.dynamics import make_derivative_with_inflow

    rng = np.random.default_rng(11)
    f = make_derivative(P)
    f1 = make_derivative_with_inflow(P)
    for k in range(30):
        hx = Hexacopter(P, seed=0, initial_position_m=(0.0, 0.0, -10.0))
        s = list(rng.normal(0, 1, 12) * [3, 3, 3, 1, 1, 1, 5, 5, 1, 0.4, 0.4, 3])
        s[8] = -10.0
        om = list(rng.uniform(0, 850, 6))
        om[k % 6] = 2.0  # a stopped rotor
        hx.set_state(s, om)
        hx._h[18:21] = list(rng.normal(0, 2, 3))  # wind
        guess = list(rng.uniform(0.5, 8.0, 6))
        prev = list(rng.uniform(0.5, 8.0, 6))
        regime = [int(x) for x in rng.integers(0, 4, 6)]
        omd = list(rng.normal(0, 300, 6))
        # two passes: the plant's plain inflow solver, then the derivative
        hx._vi_step, hx._vi_now, hx._vi_prev = hx._steps, list(guess), list(prev)
        hx._regime, hx._vi_reset = list(regime), False
        hx._solve_inflow(s, om)
        h_two = list(hx._h)
        d_two = f(s, om, omd, h_two)
        # one pass
        h_one = list(hx._h)
        now, reg = list(guess), list(regime)
        d_one = f1(s, om, omd, h_one, now, list(prev), reg, False)
        assert reg == hx._regime
        np.testing.assert_allclose(now, hx._vi_now, rtol=1e-12)
        np.testing.assert_allclose(h_one, h_two, rtol=1e-12)
        np.testing.assert_allclose(d_one, d_two, rtol=1e-12, atol=1e-12)
