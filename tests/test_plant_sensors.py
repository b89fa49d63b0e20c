"""plant.sensors: channels numbered as the board wires them, one function per channel, one stream."""

from __future__ import annotations

import pytest

import plant
from emulator.devices import board as emu_board
from firmware import board as fw_board
from plant import sensors
from plant.params import HEXA_XL, hover_rotor_speed_rad_s

CHANNEL_FUNCTIONS = {
    sensors.GYRO_YAW: sensors.gyro_yaw_v,
    sensors.GYRO_ROLL: sensors.gyro_roll_v,
    sensors.GYRO_PITCH: sensors.gyro_pitch_v,
    sensors.PRESSURE: sensors.pressure_v,
    sensors.BATTERY: sensors.battery_v,
    sensors.ACC_Z: sensors.acc_z_v,
    sensors.ACC_Y: sensors.acc_y_v,
    sensors.ACC_X: sensors.acc_x_v,
}


def flying(seed: int = 11) -> plant.Hexacopter:
    """A plant in the air with spinning rotors, a bias and an angular acceleration."""
    hx = plant.Hexacopter(HEXA_XL, seed=seed, initial_position_m=(0.0, 0.0, -2.0))
    w = hover_rotor_speed_rad_s(HEXA_XL)
    hx.set_state([0.1, 0.0, -0.2, 0.3, -0.2, 0.1, 0.0, 0.0, -2.0, 0.05, -0.03, 0.2], [w] * 6)
    hx.set_motor_setpoints([120, 130, 110, 125, 140, 105])
    hx.set_pressure_bias(4.4, 0.5)
    hx.schedule(plant.AngularAcceleration(0.0, 1.0, (1.0, 2.0, 3.0)))
    for _ in range(7):
        hx.step()
    return hx


@pytest.mark.parametrize("wiring", [emu_board, fw_board], ids=["emulator", "firmware"])
def test_each_sensor_is_numbered_by_the_adc_channel_the_board_wires_it_to(wiring):
    """The rig passes the board's ADC channel straight to the plant: the numbers must agree."""
    assert len(sensors.SENSOR_CHANNELS) == sensors.N_CHANNELS == wiring.N_ADC_CHANNELS
    for k, name in enumerate(sensors.SENSOR_CHANNELS):
        assert getattr(sensors, name.upper()) == k
        assert getattr(wiring, "ADC_" + name.upper()) == k, name


def test_one_channel_read_is_the_all_channel_entry_and_advances_the_stream_alike():
    a, b = flying(), flying()
    for step in range(600):  # 600 x 9 reads: past a noise block (4,096 samples) refill
        for j in range(9):
            t_s = a.time_s + j * 0.9e-4
            ch = (step + j) % sensors.N_CHANNELS
            assert a.sensors.volts(ch, t_s) == b.sensors.all_volts(t_s)[ch], (step, ch)
        a.step()
        b.step()
    assert a.sensors.noise_index == b.sensors.noise_index
    assert a.sensors.noise == b.sensors.noise


def test_each_channel_function_gives_its_entry_of_the_all_channel_read():
    hx = flying()
    s = hx.sensors
    t_s = hx.time_s + 0.37 * hx.dt_s
    i = s.noise_index
    full = s.all_volts(t_s)
    assert s.noise_index == i + sensors.NOISE_PER_SAMPLE
    for ch, fn in CHANNEL_FUNCTIONS.items():
        assert fn(s, t_s - s.t_base_s, i) == full[ch], sensors.SENSOR_CHANNELS[ch]


def test_the_hexacopter_reads_are_the_sensors_reads():
    a, b = flying(), flying()
    t_s = a.time_s + 0.5 * a.dt_s
    assert a.sensor_volts(t_s) == b.sensors.all_volts(t_s)
    assert a.sensor_volts_channel(sensors.PRESSURE, t_s) == b.sensors.volts(sensors.PRESSURE, t_s)


def test_a_read_before_the_step_start_is_taken_at_the_start():
    a, b = flying(), flying()
    t0 = a.sensors.t_base_s
    assert a.sensors.all_volts(t0 - 1e-3) == b.sensors.all_volts(t0)


def test_unknown_channel_is_refused():
    hx = flying()
    with pytest.raises(ValueError, match="channel"):
        hx.sensors.volts(sensors.N_CHANNELS, hx.time_s)
    with pytest.raises(ValueError, match="channel"):
        hx.sensors.volts(-1, hx.time_s)
