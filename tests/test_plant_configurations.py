"""Plant configurations for a total loss (FTC-8): the reversible rotor and the arm drop."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from emulator.devices.blctrl import DIRECTION_FORWARD, DIRECTION_REVERSE, BlCtrl
from plant import events as ev
from plant.dynamics import make_derivative_with_inflow
from plant.hexacopter import Hexacopter
from plant.params import HEXA_XL, arm_drop_change, arm_drop_params, opposite_rotor

NO_GRAVITY = dataclasses.replace(HEXA_XL, gravity_m_s2=0.0)
REV4 = dataclasses.replace(NO_GRAVITY, reversible_rotor=4)


def _accel_at_rest(params, rotor_speeds):
    """Body accelerations (u_dot, v_dot, w_dot, p_dot, q_dot, r_dot) at rest in still air."""
    f = make_derivative_with_inflow(params)
    s = [0.0] * 8 + [-5.0, 0.0, 0.0, 0.0]
    h = [0.0] * 30
    h[12:18] = [1.0] * 6
    d = f(s, list(rotor_speeds), [0.0] * 6, h, [0.0] * 6, [0.0] * 6, [3] * 6, True)
    return np.array(d[:6])


def test_reversed_rotor_pushes_down_with_the_mirror_image_of_its_forward_loads():
    w = 600.0
    fwd = _accel_at_rest(REV4, (0, 0, 0, w, 0, 0))
    rev = _accel_at_rest(REV4, (0, 0, 0, -w, 0, 0))
    assert fwd[2] < 0.0 < rev[2]  # body z is down: forward lifts, reverse pushes down
    assert rev[2] == pytest.approx(-fwd[2], rel=1e-12)  # T ~ omega |omega|
    assert rev[4] == pytest.approx(-fwd[4], rel=1e-12)  # pitch moment of rotor 4 flips
    assert rev[5] == pytest.approx(-fwd[5], rel=1e-12)  # reaction torque flips
    half = _accel_at_rest(REV4, (0, 0, 0, -w / 2, 0, 0))
    assert half[2] == pytest.approx(rev[2] / 4, rel=1e-9)


def test_only_the_configured_rotor_takes_a_negative_setpoint():
    rev4 = dataclasses.replace(HEXA_XL, reversible_rotor=4)
    falls = []
    for sp in (0, -200):
        hx = Hexacopter(rev4, initial_position_m=(0, 0, -5))
        hx.set_motor_setpoints([0, 0, 0, sp, 0, 0])
        hx.advance_to(0.2)  # (before the pitch moment of rotor 4 has turned it far)
        falls.append(hx.truth.velocity_m_s[2])
    assert hx.rotor_speed_rad_s(3) < -400.0
    assert falls[1] > falls[0] + 0.1  # pushed down: falls faster than under gravity alone
    assert hx.motor_current_a(3) > 1.0  # the reversed motor draws current
    with pytest.raises(ValueError, match="only the reversible rotor"):
        hx.set_motor_setpoints([0, 0, -200, 0, 0, 0])
    with pytest.raises(ValueError, match="only the reversible rotor"):
        Hexacopter(HEXA_XL).set_motor_setpoints([0, 0, 0, -200, 0, 0])


def test_a_reversible_blctrl_signs_the_command_and_the_hardware_one_ignores_the_marker():
    got: list[int] = []
    hw, rev = BlCtrl(3), BlCtrl(3)
    rev.reversible = True
    for b in (hw, rev):
        b.on_setpoint = lambda _m, sp, _c: got.append(sp)
        for byte in (120, DIRECTION_REVERSE):
            assert b.twi_write(byte, 0)
        b.twi_stop(0)
        b.twi_write(80, 0)  # the direction holds
        b.twi_stop(0)
        for byte in (50, DIRECTION_FORWARD):
            b.twi_write(byte, 0)
        b.twi_stop(0)
    assert got == [120, 80, 50, 120, -120, -80, -50, 50]


def test_opposite_rotor_pairs():
    assert [opposite_rotor(k) for k in range(1, 7)] == [4, 5, 6, 1, 2, 3]


@pytest.mark.parametrize("rotor", [1, 2, 4, 6])
def test_arm_drop_removes_the_derived_mass_and_moves_the_cg_and_inertia(rotor):
    p = HEXA_XL
    ch = arm_drop_change(p, rotor)
    assert ch.mass_kg == pytest.approx(0.095 + 0.040 + 0.012)
    # an independent discretisation of the parts: hub point, rod of 2000 slices, BL-Ctrl
    a = np.radians(p.rotor_azimuth_deg[rotor - 1])
    e = np.array([np.cos(a), np.sin(a), 0.0])
    r = (np.arange(2000) + 0.5) / 2000 * (0.36 - 0.05) + 0.05
    pts = [(0.095, 0.36 * e), (0.012, 0.08 * e)] + [(0.040 / 2000, ri * e) for ri in r]
    m_rest = p.mass_kg - ch.mass_kg
    c = -sum(m * x for m, x in pts) / m_rest
    assert np.allclose(ch.cg_shift_m, c[:2], atol=1e-7)
    assert np.hypot(*ch.cg_shift_m) == pytest.approx(0.0216, abs=2e-4)  # docs/plant.md

    def tensor(m, x):
        return m * (x @ x * np.eye(3) - np.outer(x, x))

    j_old = np.diag([p.inertia_xx_kg_m2, p.inertia_yy_kg_m2, p.inertia_zz_kg_m2])
    j_new = j_old - sum(tensor(m, x) for m, x in pts) - tensor(m_rest, c)
    jxx, jyy, jzz, jxy = ch.inertia_kg_m2
    assert np.allclose(
        [jxx, jyy, jzz, jxy], [j_new[0, 0], j_new[1, 1], j_new[2, 2], j_new[0, 1]], atol=1e-6
    )
    new = arm_drop_params(p, rotor)
    assert new.mass_kg == pytest.approx(2.003)
    # the other rotors' levers are measured from the new cg
    for k, (x, y) in enumerate(new.rotor_positions_m()):
        lx, ly = HEXA_XL.rotor_positions_m()[k]
        assert (x, y) == pytest.approx((lx - c[0], ly - c[1]))


def test_arm_drop_in_flight_removes_the_rotor_for_good():
    def fly(drop: bool, sp1: int) -> Hexacopter:
        hx = Hexacopter(HEXA_XL, initial_position_m=(0, 0, -5))
        hx.set_motor_setpoints([150] * 6)
        if drop:
            hx.schedule(ev.ArmDrop(0.1, 1))
        hx.advance_to(0.2)
        hx.set_motor_setpoints([sp1, 150, 150, 150, 150, 150])
        hx.advance_to(0.4)
        return hx

    with pytest.raises(ValueError, match="one arm drop per flight"):
        hx = Hexacopter(HEXA_XL)
        hx.schedule(ev.ArmDrop(1.0, 1))
        hx.schedule(ev.ArmDrop(2.0, 4))
    a, b = fly(True, 150), fly(True, 255)
    assert a.dropped_rotor == 1 and a.rotor_effectiveness == (0.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    assert a.rotor_speed_rad_s(0) == 0.0
    assert a.params.mass_kg == pytest.approx(arm_drop_params(HEXA_XL, 1).mass_kg)
    assert a.state_vector() == b.state_vector()  # the dropped motor's command does nothing
    intact = fly(False, 150)
    assert intact.truth.body_rates_rad_s[1] == pytest.approx(0.0, abs=1e-9)
    assert a.truth.body_rates_rad_s[1] < -0.1  # thrust now behind the cg: nose down


def test_the_rig_wires_the_reversible_blctrl_to_the_plant_and_drops_an_arm_from_the_bus():
    from emulator.testbed.flight.backend import RigBackend, plant_params
    from emulator.testbed.flight.scenarios import get

    sc = get("fail-prop1-reversible")
    be = RigBackend(params=plant_params(sc))
    try:
        ctl = be.rig.blctrl[3]
        assert ctl.reversible and not any(
            b.reversible for i, b in enumerate(be.rig.blctrl) if i != 3
        )
        ctl.twi_address(False, 0)
        ctl.twi_write(150, 0)
        ctl.twi_write(DIRECTION_REVERSE, 0)
        assert be.rig.setpoints[3] == -150 and be.rig.plant._setpoints[3] == -150
    finally:
        be.close()
    be = RigBackend()
    try:
        assert not any(b.reversible for b in be.rig.blctrl)
        drop = get("fail-prop2-armdrop")
        be.schedule_plant_event(drop.events[0], 20.0)
        assert be.rig.blctrl[1].answers_at(round(19.9 * be.f_cpu))
        assert not be.rig.blctrl[1].answers_at(round(20.0 * be.f_cpu))
    finally:
        be.close()


def test_the_coupled_euler_equations_after_an_off_axis_arm_drop():
    from plant.dynamics import make_derivative

    p = arm_drop_params(HEXA_XL, 2)
    assert p.inertia_xy_kg_m2 > 0.0
    f = make_derivative(p)
    j = np.array(
        [
            [p.inertia_xx_kg_m2, p.inertia_xy_kg_m2, 0.0],
            [p.inertia_xy_kg_m2, p.inertia_yy_kg_m2, 0.0],
            [0.0, 0.0, p.inertia_zz_kg_m2],
        ]
    )
    rng = np.random.default_rng(7)
    for _ in range(5):
        w = rng.normal(0.0, 2.0, 3)
        m = rng.normal(0.0, 0.5, 3)
        s = [0.0, 0.0, 0.0, *w, 0.0, 0.0, -10.0, 0.1, -0.2, 0.3]
        h = [0.0] * 30
        h[24:27] = m
        got = f(s, [0.0] * 6, [0.0] * 6, h)[3:6]
        want = np.linalg.solve(j, m - np.cross(w, j @ w))
        assert np.allclose(got, want, rtol=1e-12, atol=1e-12)
