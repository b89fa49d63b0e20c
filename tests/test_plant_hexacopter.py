"""plant.Hexacopter: sensors, ground contact, faults and disturbances, motors and battery."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import plant
from plant import reference
from plant.dynamics import make_derivative
from plant.motor import MotorModel
from plant.params import HEXA_XL, hover_rotor_speed_rad_s, static_rotor_coefficients
from plant.sensors import (
    ACC_X,
    ACC_Z,
    BATTERY,
    GYRO_PITCH,
    GYRO_ROLL,
    GYRO_YAW,
    PRESSURE,
)

P = HEXA_XL
G = P.gravity_m_s2
W_HOVER = hover_rotor_speed_rad_s(P)
ADC_STEP_V = 3.0 / 1024  # 10-bit ADC over the 3 V reference
QUIET = dataclasses.replace(
    P,
    accel_noise_g_rms=0.0,
    accel_neutral_spread_v=0.0,
    accel_vibration_z_g_at_hover=0.0,
    accel_vibration_xy_g_at_hover=0.0,
    gyro_noise_deg_s_rms=0.0,
    gyro_neutral_spread_v=0.0,
    gyro_bias_walk_deg_s_per_sqrt_s=0.0,
    pressure_sensor_noise_v_rms=0.0,
)
GYROS = (GYRO_ROLL, GYRO_PITCH, GYRO_YAW)
"""The gyro channels about body x, y, z."""


def in_air(params=QUIET, altitude_m=20.0, rates=(0.0, 0.0, 0.0), omega=0.0, **kw):
    hx = plant.Hexacopter(params, seed=0, initial_position_m=(0.0, 0.0, -altitude_m), **kw)
    hx.set_state([0.0, 0.0, 0.0, *rates, 0.0, 0.0, -altitude_m, 0.0, 0.0, 0.0], [omega] * 6)
    return hx


# ---------------------------------------------------------------------- sensors
def test_accelerometer_resolution_is_0_00488_g_per_adc_step():
    rest = plant.Hexacopter(QUIET).sensor_volts(0.0)  # level on its legs: -1 g on z
    fall = in_air().sensor_volts(0.0)  # free fall: 0 g
    volts_per_g = fall[ACC_Z] - rest[ACC_Z]
    assert ADC_STEP_V / volts_per_g == pytest.approx(0.00488, abs=0.00001)
    assert rest[ACC_Z] == pytest.approx(P.accel_neutral_v - P.accel_v_per_g, abs=1e-3)
    assert rest[ACC_X] == pytest.approx(P.accel_neutral_v, abs=1e-9)


def test_gyro_resolution_is_0_814_deg_s_per_adc_step_and_sign_follows_rate():
    still = in_air().sensor_volts(0.0)
    rate = math.radians(100.0)
    for axis in range(3):
        rates = [0.0, 0.0, 0.0]
        rates[axis] = rate
        spun = in_air(rates=tuple(rates)).sensor_volts(0.0)
        ch = GYROS[axis]
        volts_per_deg_s = (spun[ch] - still[ch]) / 100.0
        assert ADC_STEP_V / volts_per_deg_s == pytest.approx(0.814, abs=0.001)
        assert volts_per_deg_s == pytest.approx(P.gyro_adc_v_per_deg_s, rel=1e-9)
    assert still[GYRO_ROLL] == pytest.approx(1.5, abs=1e-9)  # neutral at mid-scale of the ADC
    assert still[GYRO_ROLL] == pytest.approx(P.gyro_adc_neutral_v, abs=1e-9)


def test_pressure_resolution_is_about_0_18_m_per_adc_step():
    low = in_air(altitude_m=20.0)
    high = in_air(altitude_m=30.0)
    low.set_pressure_bias(4.4, 0.0)
    fine = (low.sensor_volts(0.0)[PRESSURE] - 2.0) / P.pressure_amp_fine_gain
    for hx in (low, high):
        hx.set_pressure_bias(4.4, fine)
    assert 0.0 < high.sensor_volts(0.0)[PRESSURE] < low.sensor_volts(0.0)[PRESSURE] < 3.0
    dv_per_m = (low.sensor_volts(0.0)[PRESSURE] - high.sensor_volts(0.0)[PRESSURE]) / 10.0
    assert ADC_STEP_V / dv_per_m == pytest.approx(0.18, abs=0.002)


def test_pressure_bias_shifts_the_amplified_output_into_the_adc_range():
    hx = plant.Hexacopter(QUIET)
    hx.set_pressure_bias(0.0, 0.0)
    assert hx.sensor_volts(0.0)[PRESSURE] == P.pressure_amp_rail_high_v  # clipped at the rail
    # a coarse setting that leaves the output between 0 and 3 V, then fine-tune to 1.5 V
    hx.set_pressure_bias(4.4, 0.0)
    coarse_only = hx.sensor_volts(0.0)[PRESSURE]
    assert P.pressure_amp_rail_low_v < coarse_only < P.pressure_amp_rail_high_v
    fine = (coarse_only - 1.5) / P.pressure_amp_fine_gain
    hx.set_pressure_bias(4.4, fine)
    assert hx.sensor_volts(0.0)[PRESSURE] == pytest.approx(1.5, abs=1e-9)
    hx.set_pressure_bias(5.0, 5.0)
    assert hx.sensor_volts(0.0)[PRESSURE] == P.pressure_amp_rail_low_v


def test_gyro_saturates_at_its_output_swing():
    hx = in_air(rates=(math.radians(1000.0), -math.radians(1000.0), 0.0))
    v = hx.sensor_volts(0.0)
    assert v[GYRO_ROLL] == pytest.approx(P.gyro_rail_high_v * P.gyro_board_divider_ratio)
    assert v[GYRO_PITCH] == pytest.approx(P.gyro_rail_low_v * P.gyro_board_divider_ratio)


def test_battery_divider_reads_the_terminal_voltage():
    hx = plant.Hexacopter(P)
    assert hx.sensor_volts(0.0)[BATTERY] == pytest.approx(hx.battery_voltage_v / 11.0)
    assert 16.5 < hx.battery_voltage_v <= 16.8


def test_sensor_volts_between_steps_follow_the_rate_derivative():
    hx = in_air()
    hx.schedule(plant.AngularAcceleration(0.0, 1.0, (2.0, 0.0, 0.0)))
    hx.step()
    t0 = hx.time_s
    a, b, c = (hx.sensor_volts(t0 + f * hx.dt_s)[GYRO_ROLL] for f in (0.0, 0.5, 1.0))
    assert a < b < c
    assert b - a == pytest.approx(c - b, rel=1e-9)
    hx.step()
    assert hx.sensor_volts(hx.time_s)[GYRO_ROLL] == pytest.approx(c, rel=1e-6)


def test_noise_is_deterministic_for_a_seed_and_differs_between_seeds():
    def run(seed):
        hx = plant.Hexacopter(P, seed=seed)
        hx.set_motor_setpoints([100] * 6)
        out = []
        for _ in range(300):
            hx.step()
            out.extend(hx.sensor_volts(hx.time_s + 0.3 * hx.dt_s))
        return out, hx.truth

    a, ta = run(3)
    b, tb = run(3)
    c, _ = run(4)
    assert a == b and ta == tb
    assert a != c


def test_accelerometer_z_is_corrupted_by_vibration_only_when_rotors_spin():
    p = dataclasses.replace(P, accel_noise_g_rms=0.0)
    hx = plant.Hexacopter(p)
    still = [hx.sensor_volts(hx.time_s + k * 1e-4)[ACC_Z] for k in range(10)]
    assert max(still) - min(still) < 1e-12
    flying = in_air(p, omega=W_HOVER)
    samples = []
    for _ in range(50):
        flying.step()
        samples.append(flying.sensor_volts(flying.time_s)[ACC_Z])
    assert (max(samples) - min(samples)) / P.accel_v_per_g > 0.5  # tenths of a g of shake


# ---------------------------------------------------------------------- ground
def test_rests_on_its_legs_with_motors_off():
    hx = plant.Hexacopter(P)
    z0 = hx.truth.position_m[2]
    hx.advance_to(2.0)
    t = hx.truth
    assert t.on_ground and not t.crashed
    assert abs(t.position_m[2] - z0) < 1e-4
    assert max(abs(x) for x in t.euler_rad) < 1e-6


def test_slow_landing_is_not_a_crash():
    hx = in_air(P, altitude_m=0.3, omega=W_HOVER)
    s = hx.state_vector()
    s[2] = 0.6  # descending at 0.6 m/s, feet 10 cm above the ground
    hx.set_state(s[:12], s[12:])
    m = MotorModel(P)
    sp = min(
        range(256),
        key=lambda k: abs(m.steady_speed_rad_s(k, hx.battery_voltage_v) - 0.97 * W_HOVER),
    )
    hx.set_motor_setpoints([sp] * 6)  # a little less than hover thrust: it sinks
    touchdown = None
    while hx.time_s < 1.5:
        hx.step()
        if touchdown is None and hx.truth.on_ground:
            touchdown = hx.truth.velocity_m_s[2]
    assert touchdown is not None and 0.3 < touchdown < 1.5
    hx.set_motor_setpoints([0] * 6)
    hx.advance_to(3.0)
    t = hx.truth
    assert t.on_ground and not t.crashed, t.crash_reason
    assert abs(t.velocity_m_s[2]) < 0.01


def test_fall_from_5_m_is_a_crash():
    hx = plant.Hexacopter(P, initial_position_m=(0.0, 0.0, -5.2))
    hx.advance_to(1.5)
    t = hx.truth
    assert t.crashed and "hard impact" in t.crash_reason
    assert t.velocity_m_s == (0.0, 0.0, 0.0)
    hx.advance_to(2.0)  # stays put
    assert hx.truth.position_m == t.position_m


def test_tipping_over_on_the_ground_is_a_crash():
    hx = plant.Hexacopter(P)
    hx.schedule(plant.AngularAcceleration(0.1, 3.0, (30.0, 0.0, 0.0)))
    hx.advance_to(3.0)
    t = hx.truth
    assert t.crashed and "flip" in t.crash_reason


# ---------------------------------------------------------------------- faults (appendix B)
def _accel(omega, eff):
    s = [0.0] * 8 + [-20.0, 0.0, 0.0, 0.0]
    h = reference.held_inputs(P, s, omega, effectiveness=eff)
    return make_derivative(P)(s, list(omega), [0.0] * 6, h)


def test_total_loss_of_rotor_1_pitches_down_and_yaws_positive():
    d = _accel([W_HOVER] * 6, [0.0, 1, 1, 1, 1, 1])
    assert d[4] < -1.0  # nose down: the front rotor's lift is gone
    assert abs(d[3]) < 1e-9  # no roll by symmetry
    assert d[5] > 0.1  # its (negative) reaction torque is gone: yaw accelerates positive


def test_after_rotor_1_loss_hover_needs_the_opposite_rotor_stopped():
    """Appendix B: with rotor 1 gone, roll, pitch and yaw balance only with T4 = 0."""
    c_t, _ = static_rotor_coefficients(P)
    weight = P.mass_kg * G

    def speeds(thrusts):
        return [math.sqrt(max(t, 0.0) / c_t) for t in thrusts]

    eff = [0.0, 1, 1, 1, 1, 1]
    quarter = weight / 4
    balanced = _accel(speeds([0, quarter, quarter, 0, quarter, quarter]), eff)
    assert max(abs(x) for x in balanced[2:6]) < 2e-3  # hover is an equilibrium
    for delta in (0.2, 0.5):  # any thrust on rotor 4, pitch and roll re-balanced by 2 and 6
        t = [0, quarter + delta, quarter, delta, quarter, quarter + delta]
        t = [x * weight / sum(t) for x in t]
        d = _accel(speeds(t), eff)
        assert abs(d[3]) < 1e-2 and abs(d[4]) < 1e-2
        assert d[5] > 0.05  # three same-direction rotors (2, 4, 6) win: uncontrolled yaw


def test_partial_effectiveness_scales_the_rotor_thrust():
    full = _accel([W_HOVER] * 6, [1.0] * 6)
    half = _accel([W_HOVER] * 6, [1, 1, 1, 0.5, 1, 1])
    assert half[2] - full[2] == pytest.approx(0.5 * c_thrust_accel(), rel=1e-3)


def c_thrust_accel():
    c_t, _ = static_rotor_coefficients(P)
    return c_t * W_HOVER**2 / P.mass_kg


# ---------------------------------------------------------------------- disturbances
def test_body_acceleration_event_adds_its_acceleration_for_its_duration():
    hx = in_air(P, omega=W_HOVER)
    hx.schedule(plant.BodyAcceleration(0.1, 0.2, (0.5 * G, 0.0, 0.0)))
    hx.advance_to(0.1)
    u0 = hx.truth.velocity_body_m_s[0]
    hx.advance_to(0.3)
    u1 = hx.truth.velocity_body_m_s[0]
    assert (u1 - u0) / 0.2 == pytest.approx(0.5 * G, rel=0.05)
    hx.advance_to(0.4)
    assert abs(hx.truth.velocity_body_m_s[0] - u1) < 0.05


@pytest.mark.parametrize("axis,deg_s2", [(0, 20.0), (1, 20.0), (2, 5.0), (2, 18.0)])
def test_angular_acceleration_event_spins_the_body(axis, deg_s2):
    hx = in_air(P)  # rotors stopped: no rotor damping of the body rates
    vec = [0.0, 0.0, 0.0]
    vec[axis] = deg_s2
    hx.schedule(plant.AngularAcceleration.from_deg_s2(0.0, 0.5, tuple(vec)))
    hx.advance_to(0.5)
    rate = hx.truth.body_rates_rad_s[axis]
    assert rate / 0.5 == pytest.approx(math.radians(deg_s2), rel=0.05)


def test_wind_pushes_the_vehicle_downwind():
    hx = in_air(P, omega=W_HOVER)
    hx.set_motor_setpoints([125] * 6)
    hx.schedule(plant.Wind(0.0, (5.0, 0.0, 0.0)))
    hx.advance_to(1.0)
    assert hx.truth.velocity_m_s[0] > 0.3


def test_bad_events_and_inputs_are_clear_errors():
    with pytest.raises(ValueError, match="rotor must be"):
        plant.RotorEffectiveness(1.0, 7, 0.0)
    with pytest.raises(ValueError, match="factor"):
        plant.RotorEffectiveness(1.0, 1, -0.5)
    with pytest.raises(ValueError, match="three"):
        plant.BodyAcceleration(1.0, 1.0, (1.0, 2.0))
    with pytest.raises(ValueError, match="duration"):
        plant.AngularAcceleration(1.0, -1.0, (1.0, 2.0, 3.0))
    with pytest.raises(ValueError, match="time"):
        plant.Wind(float("nan"), (1.0, 0.0, 0.0))
    hx = plant.Hexacopter(P)
    with pytest.raises(ValueError, match="6 setpoints"):
        hx.set_motor_setpoints([1, 2, 3])
    with pytest.raises(ValueError, match="0..255"):
        hx.set_motor_setpoints([0, 0, 0, 0, 0, 256])
    with pytest.raises(ValueError, match="motor index"):
        hx.motor_current_a(6)
    with pytest.raises(ValueError, match="rate_hz"):
        plant.Hexacopter(P, rate_hz=0)
    with pytest.raises(ValueError, match="finite time"):
        hx.advance_to(float("inf"))
    with pytest.raises(TypeError, match="not a plant event"):
        hx.schedule("wind")  # type: ignore[arg-type]


# ---------------------------------------------------------------------- motors, battery
def test_motor_map_reaches_max_speed_at_full_setpoint_and_nominal_voltage():
    m = MotorModel(P)
    assert m.steady_speed_rad_s(255, P.nominal_battery_voltage_v) == pytest.approx(
        P.rotor_max_speed_rad_s, rel=0.01
    )
    assert m.steady_speed_rad_s(P.setpoint_min_running - 1, 16.8) == 0.0
    speeds = [m.steady_speed_rad_s(sp, 15.0) for sp in range(0, 256, 5)]
    assert speeds == sorted(speeds)
    assert m.steady_speed_rad_s(200, 13.2) < m.steady_speed_rad_s(200, 16.8)


def test_setpoint_for_speed_inverts_the_motor_map():
    m = MotorModel(P)
    for v in (13.2, 14.8, 16.8):
        for sp in (10, 60, 125, 200, 255):
            w = m.steady_speed_rad_s(sp, v)
            assert m.setpoint_for_speed(w, v) == sp
    assert m.setpoint_for_speed(0.0, 15.0) == 0
    assert m.setpoint_for_speed(5000.0, 15.0) == 255


def test_rotor_speed_lags_with_the_motor_time_constant_and_never_reverses():
    stiff = dataclasses.replace(
        P, battery_internal_resistance_ohm=0.0, battery_polarisation_resistance_ohm=0.0
    )
    hx = in_air(stiff)  # no sag, so the steady state does not move during spin-up
    hx.set_motor_setpoints([200] * 6)
    target = MotorModel(P).steady_speed_rad_s(200, hx.battery_voltage_v)
    hx.advance_to(P.motor_time_constant_s)
    assert hx.rotor_speed_rad_s(0) / target == pytest.approx(1 - math.exp(-1), abs=0.01)
    hx.advance_to(0.5)
    hx.set_motor_setpoints([0] * 6)
    lowest = []
    for _ in range(1000):
        hx.step()
        lowest.append(min(hx.truth.rotor_speed_rad_s))
    assert min(lowest) >= 0.0
    assert lowest[-1] < 1.0


def test_battery_sags_under_hover_current_and_recovers():
    hx = plant.Hexacopter(P)
    idle_v = hx.battery_voltage_v
    hx.set_motor_setpoints([125] * 6)
    hx.advance_to(3.0)
    loaded_v = hx.battery_voltage_v
    current = hx.battery.current_a
    assert 10.0 < current < 25.0  # thesis: 6.6 Ah in about 30 minutes
    assert idle_v - loaded_v == pytest.approx(current * P.battery_internal_resistance_ohm, rel=0.5)
    assert 3.0 < hx.motor_current_a(0) < 6.0
    hx.set_motor_setpoints([0] * 6)
    hx.advance_to(4.0)
    assert hx.battery_voltage_v > loaded_v + 0.2
    assert hx.battery.current_a == pytest.approx(P.electronics_current_a, abs=0.05)


def test_motor_heats_under_load():
    hx = plant.Hexacopter(P)
    hx.set_motor_setpoints([200] * 6)
    hx.advance_to(5.0)
    assert hx.motor_temperature_c(2) > P.ambient_temperature_c + 0.1


def test_hover_with_trim_setpoints_holds_altitude_roughly():
    """Open loop at the trim setpoint the vehicle neither shoots up nor drops."""
    hx = in_air(P, altitude_m=10.0, omega=W_HOVER)
    m = MotorModel(P)
    sp = min(range(256), key=lambda k: abs(m.steady_speed_rad_s(k, hx.battery_voltage_v) - W_HOVER))
    hx.set_motor_setpoints([sp] * 6)
    hx.advance_to(1.0)
    assert abs(hx.truth.velocity_m_s[2]) < 0.5
    assert np.allclose(hx.truth.euler_rad, 0.0, atol=1e-9)


def test_set_state_on_the_legs_then_dropping_from_height_still_detects_the_impact():
    hx = plant.Hexacopter(P)  # resting: feet in contact
    s = hx.state_vector()
    s[8] = -6.0
    hx.set_state(s[:12], s[12:])
    assert not hx.truth.on_ground
    hx.advance_to(2.0)
    assert hx.truth.crashed and "hard impact" in hx.truth.crash_reason


@pytest.mark.parametrize("rotor", [1, 2, 3, 4, 5, 6])
def test_total_loss_of_any_rotor_removes_its_column_of_the_mixing_matrix(rotor):
    """From hover, losing rotor n changes (w_dot, p_dot, q_dot, r_dot) by minus
    column n of E (per unit omega^2) times omega_h^2: its lift, its lever moment
    and its reaction torque (the yaw/roll-pitch coupling of appendix B)."""
    from plant.params import mixing_matrix

    eff = [1.0] * 6
    eff[rotor - 1] = 0.0
    base = np.array(_accel([W_HOVER] * 6, [1.0] * 6))
    lost = np.array(_accel([W_HOVER] * 6, eff))
    expected = -mixing_matrix(P, "omega_squared")[:, rotor - 1] * W_HOVER**2
    got = (lost - base)[[2, 3, 4, 5]]
    np.testing.assert_allclose(got, expected, rtol=0.02, atol=1e-9)
    assert got[3] != 0.0 and np.sign(got[3]) == P.rotor_spin[rotor - 1]  # yaw kick


def test_changing_setpoints_between_steps_patches_the_derivative_exactly():
    hx = in_air(P, omega=W_HOVER)
    hx.set_motor_setpoints([125] * 6)
    for _ in range(5):
        hx.step()
    hx.set_motor_setpoints([140, 110, 140, 110, 140, 110])  # a yaw command
    patched = list(hx._k1)
    hx._prepare()  # full recomputation
    np.testing.assert_allclose(patched, hx._k1, rtol=1e-12, atol=1e-12)
