"""The FlightCtrl's analog sensors: the voltage at each ADC pin, computed from the plant's state.

Information
-----------
Eight analog outputs, each named here and numbered by the ATmega1284p ADC
channel the FlightCtrl v2.1 board wires it to (ADC0..ADC7), so a reader of
ADC channel ``k`` asks for sensor ``k``; no translation table.
``tests/test_plant_sensors.py`` checks the numbers against the board's
``ADC_*`` constants (``emulator.devices.board``, ``firmware.board``).

=========  ===========  ====================================================
channel    name         output at the ADC pin [V]
=========  ===========  ====================================================
0          gyro_yaw     ADXRS620 about body z (r) through the 3/5 divider
1          gyro_roll    ADXRS620 about body x (p) through the 3/5 divider
2          gyro_pitch   ADXRS620 about body y (q) through the 3/5 divider
3          pressure     MPX4115 amplified by the bias op-amp (x30.12)
4          battery      battery terminal voltage through the 1/11 divider
5          acc_z        LIS344ALH, specific force along body z
6          acc_y        LIS344ALH, specific force along body y
7          acc_x        LIS344ALH, specific force along body x
=========  ===========  ====================================================

A gyro's voltage rises with a positive body rate about its +axis; an
accelerometer's with positive specific force along its +axis (level at rest,
acc z sits 0.6 V below its neutral). Volts are not quantised (the ADC's job).
Transfer functions and parameters: ``docs/plant.md`` ("Sensors").

``Sensors`` holds what the sensors see of the body over one plant step (the
plant's ``_prepare`` calls ``hold``), their constants, the per-unit offsets and
the white-noise stream. A read at any time between two steps extrapolates the
body rates with the step's angular acceleration and the altitude with its
vertical speed; the specific force is held. Each read (one channel,
``Sensors.volts``, or all eight, ``Sensors.all_volts``) takes one *sample* of
``NOISE_PER_SAMPLE`` standard normals from the stream, and each channel uses
its own slot of the sample, so a one-channel read gives exactly the value the
eight-channel read at the same point of the stream would, and both advance the
stream alike. The stream is drawn from the plant's seeded
``numpy.random.Generator`` in blocks of ``NOISE_BLOCK_SAMPLES`` samples; the
gyro bias random walk draws from the same stream.

One function per channel (``gyro_yaw_v`` ... ``acc_x_v``) computes its volts
from the held state, ``dt_s`` after the start of the step, with the noise
sample that starts at index ``i`` of ``Sensors.noise``. The rig reads about
10,000 channels per emulated second, so this module is compiled (``accel``):
constants are typed attributes, not tuples, and the channel functions are
plain module functions (direct calls when compiled).
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from plant.params import STANDARD_GRAVITY_M_S2, HexacopterParams

GYRO_YAW: Final = 0
"""ADC0: yaw gyro (body z)."""
GYRO_ROLL: Final = 1
"""ADC1: roll gyro (body x)."""
GYRO_PITCH: Final = 2
"""ADC2: pitch gyro (body y)."""
PRESSURE: Final = 3
"""ADC3: amplified pressure sensor (op-amp output)."""
BATTERY: Final = 4
"""ADC4: battery divider."""
ACC_Z: Final = 5
"""ADC5: accelerometer z."""
ACC_Y: Final = 6
"""ADC6: accelerometer y."""
ACC_X: Final = 7
"""ADC7: accelerometer x."""
N_CHANNELS: Final = 8
SENSOR_CHANNELS: Final = (
    "gyro_yaw",
    "gyro_roll",
    "gyro_pitch",
    "pressure",
    "battery",
    "acc_z",
    "acc_y",
    "acc_x",
)
"""Channel names by channel number (the order of ``Sensors.all_volts``)."""

NOISE_PER_SAMPLE: Final = 8
"""Standard normals taken from the stream by one read."""
NOISE_BLOCK_SAMPLES: Final = 4096
"""Samples of noise drawn from the generator at a time."""
# the slot of each channel in a sample (the order the plant has always drawn them in;
# the battery divider has no noise, slot 7 is unused)
_SLOT_GYRO_ROLL: Final = 0
_SLOT_GYRO_PITCH: Final = 1
_SLOT_GYRO_YAW: Final = 2
_SLOT_ACC_X: Final = 3
_SLOT_ACC_Y: Final = 4
_SLOT_ACC_Z: Final = 5
_SLOT_PRESSURE: Final = 6


class Sensors:
    """The eight analog sensors of one airframe: constants, offsets, held state, noise.

    Args:
        params: the airframe's sensor parameters (``plant.params``).
        rng: the plant's generator; draws the per-unit neutral voltages (gyro x, y,
            z, then accelerometer x, y, z) and then the first noise block.
        vibration_speed_rad_s: rotor speed [rad/s] at which the rotor vibration has
            the amplitudes of ``params`` (the hover speed); it scales with speed squared.

    Attributes written by the plant (held between its steps):
        t_base_s: start of the present step [s].
        p_rad_s, q_rad_s, r_rad_s: body rates [rad/s].
        pdot_rad_s2, qdot_rad_s2, rdot_rad_s2: body angular accelerations [rad/s^2].
        sf_x_g, sf_y_g, sf_z_g: specific force along body x, y, z [g].
        z_base_m: earth z (NED, down) of the cg [m]; zdot_m_s its rate [m/s].
        om_mean_rad_s: mean rotor speed [rad/s] (the vibration frequency).
        vib_phase_rad: vibration phase at the start of the step [rad].
        vib_xy_g, vib_z_g: vibration amplitudes [g].
        bias_coarse_v, bias_fine_v: the pressure op-amp's bias inputs [V].
        battery_terminal_v: battery terminal voltage [V].
    """

    def __init__(
        self, params: HexacopterParams, rng: np.random.Generator, vibration_speed_rad_s: float
    ) -> None:
        p = params
        self._rng = rng
        # constants
        self.gyro_v_per_rad_s: float = p.gyro_v_per_deg_s * (180.0 / math.pi)
        """Gyro sensitivity at the sensor [V/(rad/s)]."""
        self.gyro_noise_v: float = p.gyro_noise_deg_s_rms * p.gyro_v_per_deg_s
        """Gyro white noise at the sensor [V rms]."""
        self.gyro_v_per_deg_s: float = p.gyro_v_per_deg_s
        """Gyro sensitivity at the sensor [V/(deg/s)] (for the bias)."""
        self.gyro_rail_low_v: float = p.gyro_rail_low_v
        self.gyro_rail_high_v: float = p.gyro_rail_high_v
        self.gyro_divider: float = p.gyro_board_divider_ratio
        """Board divider from the gyro output to the ADC pin."""
        self.gyro_bias_walk_deg_s_per_sqrt_s: float = p.gyro_bias_walk_deg_s_per_sqrt_s
        self.acc_v_per_g: float = p.accel_v_per_g
        self.acc_noise_g: float = p.accel_noise_g_rms
        self.acc_rail_low_v: float = p.accel_rail_low_v
        self.acc_rail_high_v: float = p.accel_rail_high_v
        self.site_altitude_m: float = p.site_altitude_m
        self.pressure_reference_kpa: float = p.pressure_reference_kpa
        self.pressure_kpa_per_m: float = p.pressure_kpa_per_m
        self.pressure_v_per_kpa: float = p.pressure_sensor_v_per_kpa
        self.pressure_offset_v: float = p.pressure_sensor_offset_v
        self.pressure_noise_v: float = p.pressure_sensor_noise_v_rms
        self.amp_gain: float = p.pressure_amp_gain
        self.amp_coarse_gain: float = p.pressure_amp_coarse_gain
        self.amp_fine_gain: float = p.pressure_amp_fine_gain
        self.amp_rail_low_v: float = p.pressure_amp_rail_low_v
        self.amp_rail_high_v: float = p.pressure_amp_rail_high_v
        self.battery_divider: float = p.battery_divider_ratio
        self.gravity_m_s2: float = p.gravity_m_s2
        self.inv_vibration_speed2: float = 1.0 / vibration_speed_rad_s**2
        """1 / the vibration reference speed squared [(rad/s)^-2]."""
        self.vib_z_g_at_reference: float = p.accel_vibration_z_g_at_hover
        self.vib_xy_g_at_reference: float = p.accel_vibration_xy_g_at_hover
        # per-unit neutral voltages [V], drawn once from the seed
        gyro = [
            p.gyro_neutral_v + p.gyro_neutral_spread_v * float(rng.standard_normal())
            for _ in range(3)
        ]
        acc = [
            p.accel_neutral_v + p.accel_neutral_spread_v * float(rng.standard_normal())
            for _ in range(3)
        ]
        self.gyro_neutral_x_v: float = gyro[0]
        self.gyro_neutral_y_v: float = gyro[1]
        self.gyro_neutral_z_v: float = gyro[2]
        self.acc_neutral_x_v: float = acc[0]
        self.acc_neutral_y_v: float = acc[1]
        self.acc_neutral_z_v: float = acc[2]
        # gyro bias [deg/s], a random walk (drift_gyro_bias)
        self.gyro_bias_x_deg_s: float = 0.0
        self.gyro_bias_y_deg_s: float = 0.0
        self.gyro_bias_z_deg_s: float = 0.0
        # held state of the present step (see the class docstring)
        self.t_base_s: float = 0.0
        self.p_rad_s: float = 0.0
        self.q_rad_s: float = 0.0
        self.r_rad_s: float = 0.0
        self.pdot_rad_s2: float = 0.0
        self.qdot_rad_s2: float = 0.0
        self.rdot_rad_s2: float = 0.0
        self.sf_x_g: float = 0.0
        self.sf_y_g: float = 0.0
        self.sf_z_g: float = 0.0
        self.z_base_m: float = 0.0
        self.zdot_m_s: float = 0.0
        self.om_mean_rad_s: float = 0.0
        self.vib_phase_rad: float = 0.0
        self.vib_xy_g: float = 0.0
        self.vib_z_g: float = 0.0
        self.bias_coarse_v: float = 0.0
        self.bias_fine_v: float = 0.0
        self.battery_terminal_v: float = 0.0
        # white noise: standard normals, drawn in blocks
        self.noise: list[float] = []
        self.noise_index: int = 0
        self.refill_noise()

    # ------------------------------------------------------------------ noise
    def refill_noise(self) -> None:
        """Draw the next block of ``NOISE_BLOCK_SAMPLES`` samples and start reading it."""
        self.noise = self._rng.standard_normal(NOISE_BLOCK_SAMPLES * NOISE_PER_SAMPLE).tolist()
        self.noise_index = 0

    def next_noise(self) -> float:
        """One standard normal from the stream (the gyro bias walk's draws)."""
        if self.noise_index >= len(self.noise):
            self.refill_noise()
        x = self.noise[self.noise_index]
        self.noise_index += 1
        return x

    def take_sample(self) -> int:
        """Index in ``noise`` of the next sample of ``NOISE_PER_SAMPLE`` values (advances)."""
        i = self.noise_index
        if i + NOISE_PER_SAMPLE > len(self.noise):
            self.refill_noise()
            i = 0
        self.noise_index = i + NOISE_PER_SAMPLE
        return i

    def drift_gyro_bias(self, dt_s: float) -> None:
        """Advance the gyro bias random walk by ``dt_s`` [s] (x, y, z: three draws)."""
        walk = self.gyro_bias_walk_deg_s_per_sqrt_s * math.sqrt(dt_s)
        self.gyro_bias_x_deg_s += walk * self.next_noise()
        self.gyro_bias_y_deg_s += walk * self.next_noise()
        self.gyro_bias_z_deg_s += walk * self.next_noise()

    # ------------------------------------------------------------------ held state
    def hold(self, t_s: float, s: list[float], d: list[float], om_mean_rad_s: float) -> None:
        """What the sensors see from the step starting at ``t_s`` [s] until the next one.

        ``s`` is the 12-state body vector and ``d`` its derivative (``plant.dynamics``
        order: u, v, w [m/s], p, q, r [rad/s], x, y, z [m], phi, theta, psi [rad]);
        ``om_mean_rad_s`` the mean rotor speed [rad/s], which sets the vibration's
        frequency and, with its square, its amplitudes.
        """
        u, v, w, pr, qr, rr = s[0], s[1], s[2], s[3], s[4], s[5]
        g = self.gravity_m_s2
        phi, th = s[9], s[10]
        sph, cph, sth, cth = math.sin(phi), math.cos(phi), math.sin(th), math.cos(th)
        # specific force = non-gravitational force / m, in g
        inv_g = 1.0 / STANDARD_GRAVITY_M_S2
        self.sf_x_g = (d[0] - v * rr + w * qr + g * sth) * inv_g
        self.sf_y_g = (d[1] + u * rr - w * pr - g * sph * cth) * inv_g
        self.sf_z_g = (d[2] - u * qr + v * pr - g * cph * cth) * inv_g
        self.t_base_s = t_s
        self.p_rad_s = pr
        self.q_rad_s = qr
        self.r_rad_s = rr
        self.pdot_rad_s2 = d[3]
        self.qdot_rad_s2 = d[4]
        self.rdot_rad_s2 = d[5]
        self.z_base_m = s[8]
        self.zdot_m_s = d[8]
        self.om_mean_rad_s = om_mean_rad_s
        vib = om_mean_rad_s * om_mean_rad_s * self.inv_vibration_speed2
        self.vib_z_g = self.vib_z_g_at_reference * vib
        self.vib_xy_g = self.vib_xy_g_at_reference * vib

    # ------------------------------------------------------------------ reads
    def volts(self, channel: int, t_s: float) -> float:
        """The voltage [V] of ADC channel ``channel`` (0..7, see the table) at ``t_s`` [s].

        ``t_s`` lies between the last plant step and the next (earlier is taken as the
        step's start). Takes one noise sample; raises ``ValueError`` (after taking it)
        for a channel outside 0..7.
        """
        dt = t_s - self.t_base_s
        if dt < 0.0:
            dt = 0.0
        # take_sample written out (the rig's hot path: one call fewer per read)
        i = self.noise_index
        if i + NOISE_PER_SAMPLE > len(self.noise):
            self.refill_noise()
            i = 0
        self.noise_index = i + NOISE_PER_SAMPLE
        if channel == GYRO_YAW:
            return gyro_yaw_v(self, dt, i)
        if channel == GYRO_ROLL:
            return gyro_roll_v(self, dt, i)
        if channel == GYRO_PITCH:
            return gyro_pitch_v(self, dt, i)
        if channel == PRESSURE:
            return pressure_v(self, dt, i)
        if channel == BATTERY:
            return battery_v(self, dt, i)
        if channel == ACC_Z:
            return acc_z_v(self, dt, i)
        if channel == ACC_Y:
            return acc_y_v(self, dt, i)
        if channel == ACC_X:
            return acc_x_v(self, dt, i)
        raise ValueError(f"sensor channel must be 0..{N_CHANNELS - 1}, got {channel!r}")

    def all_volts(
        self, t_s: float
    ) -> tuple[float, float, float, float, float, float, float, float]:
        """All eight channels [V] at ``t_s`` [s], by channel number, from one noise sample.

        Entry ``k`` equals what ``volts(k, t_s)`` would return at the same point of the
        noise stream, bit for bit.
        """
        dt = t_s - self.t_base_s
        if dt < 0.0:
            dt = 0.0
        i = self.take_sample()
        return (
            gyro_yaw_v(self, dt, i),
            gyro_roll_v(self, dt, i),
            gyro_pitch_v(self, dt, i),
            pressure_v(self, dt, i),
            battery_v(self, dt, i),
            acc_z_v(self, dt, i),
            acc_y_v(self, dt, i),
            acc_x_v(self, dt, i),
        )


# ---------------------------------------------------------------------- one function per channel
# Each: volts [V] at the ADC pin, ``dt_s`` [s] after the held step's start, with the
# noise sample at ``s.noise[i:i + NOISE_PER_SAMPLE]``; outputs clipped at the part's
# rails (written out in each: this runs 10,000 times per emulated second).


def gyro_roll_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC1: roll gyro, body rate p [rad/s] extrapolated by ``dt_s`` [s] -> [V]."""
    v = (
        s.gyro_neutral_x_v
        + s.gyro_v_per_deg_s * s.gyro_bias_x_deg_s
        + s.gyro_v_per_rad_s * (s.p_rad_s + s.pdot_rad_s2 * dt_s)
        + s.gyro_noise_v * s.noise[i + _SLOT_GYRO_ROLL]
    )
    lo = s.gyro_rail_low_v
    hi = s.gyro_rail_high_v
    return s.gyro_divider * (lo if v < lo else hi if v > hi else v)


def gyro_pitch_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC2: pitch gyro, body rate q [rad/s] extrapolated by ``dt_s`` [s] -> [V]."""
    v = (
        s.gyro_neutral_y_v
        + s.gyro_v_per_deg_s * s.gyro_bias_y_deg_s
        + s.gyro_v_per_rad_s * (s.q_rad_s + s.qdot_rad_s2 * dt_s)
        + s.gyro_noise_v * s.noise[i + _SLOT_GYRO_PITCH]
    )
    lo = s.gyro_rail_low_v
    hi = s.gyro_rail_high_v
    return s.gyro_divider * (lo if v < lo else hi if v > hi else v)


def gyro_yaw_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC0: yaw gyro, body rate r [rad/s] extrapolated by ``dt_s`` [s] -> [V]."""
    v = (
        s.gyro_neutral_z_v
        + s.gyro_v_per_deg_s * s.gyro_bias_z_deg_s
        + s.gyro_v_per_rad_s * (s.r_rad_s + s.rdot_rad_s2 * dt_s)
        + s.gyro_noise_v * s.noise[i + _SLOT_GYRO_YAW]
    )
    lo = s.gyro_rail_low_v
    hi = s.gyro_rail_high_v
    return s.gyro_divider * (lo if v < lo else hi if v > hi else v)


def acc_x_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC7: accelerometer x, specific force [g] plus vibration -> [V]."""
    vib = math.sin(s.vib_phase_rad + s.om_mean_rad_s * dt_s)  # rotor vibration
    v = s.acc_neutral_x_v + s.acc_v_per_g * (
        s.sf_x_g + s.vib_xy_g * vib + s.acc_noise_g * s.noise[i + _SLOT_ACC_X]
    )
    lo = s.acc_rail_low_v
    hi = s.acc_rail_high_v
    return lo if v < lo else hi if v > hi else v


def acc_y_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC6: accelerometer y, specific force [g] minus vibration -> [V]."""
    vib = math.sin(s.vib_phase_rad + s.om_mean_rad_s * dt_s)  # rotor vibration
    v = s.acc_neutral_y_v + s.acc_v_per_g * (
        s.sf_y_g - s.vib_xy_g * vib + s.acc_noise_g * s.noise[i + _SLOT_ACC_Y]
    )
    lo = s.acc_rail_low_v
    hi = s.acc_rail_high_v
    return lo if v < lo else hi if v > hi else v


def acc_z_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC5: accelerometer z, specific force [g] plus vibration -> [V]."""
    vib = math.sin(s.vib_phase_rad + s.om_mean_rad_s * dt_s)  # rotor vibration
    v = s.acc_neutral_z_v + s.acc_v_per_g * (
        s.sf_z_g + s.vib_z_g * vib + s.acc_noise_g * s.noise[i + _SLOT_ACC_Z]
    )
    lo = s.acc_rail_low_v
    hi = s.acc_rail_high_v
    return lo if v < lo else hi if v > hi else v


def pressure_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC3: pressure at the altitude extrapolated by ``dt_s`` [s], amplified -> [V].

    Sensor: V_s = v_per_kpa P + offset (+ noise) with P = P_ref - kpa_per_m h [kPa],
    h [m] above sea level; op-amp: gain V_s - coarse_gain V_coarse - fine_gain V_fine,
    clipped at its rails.
    """
    altitude = s.site_altitude_m - (s.z_base_m + s.zdot_m_s * dt_s)
    vs = (
        s.pressure_v_per_kpa * (s.pressure_reference_kpa - s.pressure_kpa_per_m * altitude)
        + s.pressure_offset_v
        + s.pressure_noise_v * s.noise[i + _SLOT_PRESSURE]
    )
    va = s.amp_gain * vs - s.amp_coarse_gain * s.bias_coarse_v - s.amp_fine_gain * s.bias_fine_v
    lo = s.amp_rail_low_v
    hi = s.amp_rail_high_v
    return lo if va < lo else hi if va > hi else va


def battery_v(s: Sensors, dt_s: float, i: int) -> float:
    """ADC4: battery terminal voltage [V] through the divider -> [V] (no noise)."""
    return s.battery_terminal_v * s.battery_divider
