"""Quantise the float design into the integer constants of the law.

Information: every product in the law is ``mulsr(x, K, S)`` =
``(x * K + 2**(S-1)) >> S`` (``firmware.cint.mulsr``) with an int16 operand
``x``, a constant ``K`` and a constant shift ``S``. A real factor ``f`` (output
LSB per input LSB) becomes the pair ``(K, S)`` with the largest ``S`` for which
``|K| = |round(f * 2**S)| <= K_MAX``; so every constant keeps 14 significant
bits (or all of them if ``f`` is a small integer ratio), and since the law's
int16 operands never exceed 2**16 in magnitude, no product reaches 2**30: the
int32 products and sums cannot overflow (``tests/test_law.py`` checks that at
the extremes). Names carry the formats; each constant's docstring in the
generated file gives the real value it encodes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware.design import gains as G
from firmware.design.gains import FloatDesign
from firmware.design.physical import RING_SUM

K_MAX = 16383
"""Largest magnitude of a multiplier constant (2**14 - 1)."""
SHIFT_MAX = 30
"""Largest shift of a multiplier constant."""

Q_RATE = 12
"""Body rates, rad/s, Q12 (int16: +-8 rad/s)."""
Q_ANGLE = 12
"""Attitude angles and their errors, rad, Q12 (int16: +-8 rad)."""
Q_ANGLE_ACC = 19
"""Attitude integrators, rad, Q19 (int32); one frame of a Q12 rate adds the rate itself."""
Q_ACC = 8
"""Angular accelerations (rad/s^2) and linear accelerations / specific force (m/s^2), Q8."""
Q_POS = 7
"""Position observers and integrators, mm, Q7 (int32); one frame of a mm/s speed adds itself."""
Q_VEL = 4
"""Velocity observer states, mm/s, Q4 (int32); fed back as mm/s."""
VEL_Q4_MAX = 32767 * 16
"""Clamp of the velocity observer states (+-32767 mm/s)."""
Q_BIAS = 16
"""Altitude observer's acceleration bias, m/s^2, Q16 (int32): fine enough that small
innovations still move it (in Q8 an innovation under ~0.2 m would round to no change)."""
Q_WSQ = 4
"""Rotor speed squared, (rad/s)^2, Q4 (int32); its integer square root is rad/s, Q2."""
Q_BATT = 14
"""Battery compensation factor V_nominal / V, Q14."""
WSQ_SETPOINT_SHIFT = 9
"""wsq_q4 >> this before the resistive term of the setpoint map (int16 range)."""


@dataclass(frozen=True)
class Constant:
    """One generated constant: an int (or a tuple of ints), its C type and its meaning."""

    name: str
    value: int | tuple[int, ...]
    ctype: str
    doc: str


def qk(f: float) -> tuple[int, int]:
    """The ``(K, S)`` pair of a real factor ``f`` (see the module docstring)."""
    if f == 0.0:
        return 0, 0
    s = 0
    while s < SHIFT_MAX and abs(round(f * 2 ** (s + 1))) <= K_MAX:
        s += 1
    k = round(f * 2**s)
    if abs(k) > K_MAX:
        raise ValueError(f"factor {f!r} does not fit a 14-bit multiplier without a left shift")
    return k, s


class _Builder:
    def __init__(self) -> None:
        self.items: list[Constant] = []

    def int_(self, name: str, value: int, doc: str, ctype: str = "int32_t") -> None:
        self.items.append(Constant(name, int(value), ctype, doc))

    def factor(self, name: str, f: float, doc: str) -> None:
        k, s = qk(f)
        self.items.append(Constant(name, k, "int16_t", f"{doc} (x {f:.6g} = {k} / 2**{s})"))
        self.items.append(Constant(name + "_SHIFT", s, "uint8_t", f"shift of {name}"))

    def table(self, name: str, values: list[int], doc: str, ctype: str = "int16_t") -> None:
        self.items.append(Constant(name, tuple(int(v) for v in values), ctype, doc))


def quantise(d: FloatDesign) -> list[Constant]:
    """All integer constants of the law, in a fixed order."""
    ph = d.phys
    g = ph.gravity_m_s2
    t = d.t_s
    b = _Builder()
    acc_scale = 2.0**Q_ACC
    # ---------------------------------------------------------------- which law
    b.int_(
        "LAW_ID",
        G.LAWS.index(d.law),
        f"Which law these constants are: {d.law} ("
        + ", ".join(f"{i} {n}" for i, n in enumerate(G.LAWS))
        + "; the EEPROM setting 'law' selects by this number).",
        "uint8_t",
    )
    b.int_(
        "BIAS_FEEDFORWARD",
        1 if d.bias_feedforward else 0,
        "1: feed the observers' acceleration biases forward (the tilt that cancels the "
        "horizontal bias in position mode, the vertical bias in the collective); "
        "0: not (the thesis's baseline).",
        "uint8_t",
    )
    b.int_(
        "TILT_COMPENSATION",
        1 if d.tilt_compensation else 0,
        "1: collective x (1 + (phi^2 + theta^2) / 2) in altitude / position hold; "
        "0: not (the thesis's baseline).",
        "uint8_t",
    )
    # ---------------------------------------------------------------- frame and sensors
    b.int_("FRAME_HZ", round(1 / t), "Law rate, Hz.", "uint8_t")
    b.factor(
        "GYRO_TO_RATE_Q12",
        ph.gyro_rad_s_per_count / RING_SUM * 2**Q_RATE,
        "Gyro sum LSB -> rate, rad/s Q12",
    )
    b.factor(
        "ACC_TO_ANGLE_Q12",
        ph.acc_g_per_count / RING_SUM * 2**Q_ANGLE,
        "Accelerometer sum LSB (g/12 per count) -> small-angle tilt, rad Q12",
    )
    b.factor(
        "BARO_TO_MM",
        ph.baro_m_per_count / RING_SUM * 1000.0,
        "Pressure sum LSB (ground minus now) -> altitude, mm",
    )
    b.int_("G_Q8", round(g * acc_scale), "Gravity, m/s^2 Q8.", "int16_t")
    b.factor(
        "ACC_Z_TO_Q8",
        ph.acc_g_per_count / RING_SUM * g * acc_scale,
        "Accelerometer z sum LSB (neutral removed) -> specific-force change, m/s^2 Q8"
        " (the adaptive law's measured wdot, firmware/ftc.py)",
    )
    b.factor("TILT_TO_ACC_Q8", g * acc_scale / 2**Q_ANGLE, "Tilt rad Q12 -> g*tilt, m/s^2 Q8")
    b.factor(
        "ACC_TO_TILT_Q12",
        2**Q_ANGLE / (g * acc_scale),
        "Horizontal accel m/s^2 Q8 -> tilt that cancels it, rad Q12 (small angle)",
    )
    b.int_("PI_Q19", round(math.pi * 2**Q_ANGLE_ACC), "pi, rad Q19.")
    b.int_("TWO_PI_Q19", round(2 * math.pi * 2**Q_ANGLE_ACC), "2 pi, rad Q19.")
    b.factor(
        "PSI_TO_BAM16",
        65536.0 / (2 * math.pi * 2**Q_ANGLE),
        "Heading rad Q12 -> binary angle (65536 = one turn)",
    )
    b.table(
        "SIN_TABLE_Q14",
        [round(16384 * math.sin(i * math.pi / 128)) for i in range(65)],
        "sin over one quadrant, 65 points (i * pi / 128), Q14, for the heading rotation.",
    )
    b.int_("VEL_Q4_MAX", VEL_Q4_MAX, "Clamp of the velocity observers, mm/s Q4.")
    b.int_("POS_IN_MAX_MM", round(G.POS_INPUT_MAX_M * 1000), "Clamp of position inputs, mm.")
    b.int_(
        "ABIAS_MAX_Q16",
        round(G.ALT_BIAS_MAX_M_S2 * 2**Q_BIAS),
        "Clamp of the vertical accel bias, m/s^2 Q16.",
    )
    b.int_(
        "TILT2_MAX_Q12",
        round(G.TILT2_MAX_RAD2 * 2**Q_ANGLE),
        "Clamp of phi^2 + theta^2 for thrust tilt compensation, rad^2 Q12.",
        "int16_t",
    )
    # ---------------------------------------------------------------- pilot
    b.int_("STICK_FULL", G.STICK_FULL, "Full stick deflection.", "int16_t")
    b.factor(
        "STICK_TO_ANGLE_Q12",
        G.ANGLE_CMD_MAX_RAD / G.STICK_FULL * 2**Q_ANGLE,
        "Roll/pitch stick -> attitude command, rad Q12",
    )
    b.factor(
        "STICK_TO_YAW_RATE_Q12",
        G.YAW_RATE_CMD_MAX_RAD_S / G.STICK_FULL * 2**Q_RATE,
        "Yaw stick -> yaw-rate command, rad/s Q12",
    )
    b.factor(
        "THROTTLE_TO_AZ_Q8",
        g / G.THROTTLE_HOVER * acc_scale,
        "Throttle -> upward specific force, m/s^2 Q8 (1 g at THROTTLE_HOVER)",
    )
    b.int_("THROTTLE_MID", G.STICK_FULL // 2, "Throttle mid position (altitude hold).", "int16_t")
    b.int_("THROTTLE_DEADBAND", G.THROTTLE_DEADBAND, "Altitude-hold deadband.", "int16_t")
    b.factor(
        "THROTTLE_TO_CLIMB_MM_S",
        G.CLIMB_RATE_MAX_M_S * 1000.0 / (G.STICK_FULL // 2 - G.THROTTLE_DEADBAND),
        "Throttle beyond the deadband -> climb rate, mm/s",
    )
    # ---------------------------------------------------------------- attitude estimate
    for name, tau in (
        ("ACC_GAIN_GROUND", G.ACC_TAU_GROUND_S),
        ("ACC_GAIN_AIR", G.ACC_TAU_AIR_S),
        ("WASHOUT_GAIN", G.WASHOUT_TAU_S),
    ):
        b.factor(
            name,
            2.0 ** (Q_ANGLE_ACC - Q_ANGLE) * t / tau,
            f"Per-frame pull (tau = {tau} s): Q12 error -> Q19 correction",
        )
    # ---------------------------------------------------------------- attitude observers
    a, bb = d.att_a, d.att_b
    m = d.att_m["roll"]
    rq = 2.0 ** (Q_RATE - Q_ACC)
    b.factor("OBS_LAG", bb[0], "Observer: motor-lag step 1 - exp(-T/tau), Q8 -> Q8")
    b.factor("OBS_A21", a[1, 0] * rq, "Observer: pdot Q8 -> rate step Q12")
    b.factor("OBS_B2", bb[1] * rq, "Observer: command Q8 -> rate step Q12")
    b.factor("OBS_M_ACC", m[0] / rq, "Observer: rate innovation Q12 -> pdot correction Q8")
    b.factor("OBS_M_RATE", m[1], "Observer: rate innovation Q12 -> rate correction Q12")
    a, bb, m = d.yaw_a, d.yaw_b, d.att_m["yaw"]
    b.factor("OBS_YAW_LAG", bb[0], "Yaw observer: rotor-torque lag step, Q8 -> Q8")
    b.factor("OBS_YAW_A21", a[1, 0] * rq, "Yaw observer: Y Q8 -> rate step Q12")
    b.factor("OBS_YAW_B2", bb[1] * rq, "Yaw observer: command Q8 -> rate step Q12 (spin-up)")
    b.factor("OBS_YAW_M_ACC", m[0] / rq, "Yaw observer: rate innovation Q12 -> Y correction Q8")
    b.factor("OBS_YAW_M_RATE", m[1], "Yaw observer: rate innovation Q12 -> rate correction Q12")
    # ---------------------------------------------------------------- altitude observer
    mm_per_q8 = 1000.0 / acc_scale
    b.factor(
        "ALT_A_TO_W",
        d.alt_a[0, 2] * mm_per_q8 * 2**Q_VEL,
        "Altitude observer: accel Q8 -> w step, mm/s Q4",
    )
    b.factor(
        "ALT_A_TO_Z",
        d.alt_a[1, 2] * mm_per_q8 * 2**Q_POS,
        "Altitude observer: accel Q8 -> z step, mm Q7",
    )
    for tag, mv in (("BARO", d.alt_m_baro), ("POS", d.alt_m_pos)):
        b.factor(
            f"ALT_M_W_{tag}",
            mv[0] * 2**Q_VEL,
            f"Altitude observer ({tag}): innovation mm -> w, mm/s Q4",
        )
        b.factor(f"ALT_M_Z_{tag}", mv[1] * 2**Q_POS, f"Altitude observer ({tag}): mm -> z, mm Q7")
        b.factor(
            f"ALT_M_B_{tag}",
            mv[2] * 2**Q_BIAS / 1000.0,
            f"Altitude observer ({tag}): mm -> accel bias, m/s^2 Q16",
        )
    # ---------------------------------------------------------------- horizontal observer
    b.factor(
        "POS_A_TO_V",
        d.pos_b[0] * mm_per_q8 * 2**Q_VEL,
        "Position observer: accel Q8 -> v step, mm/s Q4",
    )
    b.factor(
        "POS_A_TO_X",
        d.pos_b[1] * mm_per_q8 * 2**Q_POS,
        "Position observer: accel Q8 -> x step, mm Q7",
    )
    b.factor("POS_M_V", d.pos_m[0] * 2**Q_VEL, "Position observer: innovation mm -> v, mm/s Q4")
    b.factor("POS_M_X", d.pos_m[1] * 2**Q_POS, "Position observer: innovation mm -> x, mm Q7")
    b.factor(
        "POS_M_B",
        d.pos_m[2] * 2**Q_BIAS / 1000.0,
        "Position observer: innovation mm -> accel bias, m/s^2 Q16",
    )
    b.int_(
        "POS_BIAS_MAX_Q16",
        round(G.POS_BIAS_MAX_M_S2 * 2**Q_BIAS),
        "Clamp of the horizontal accel bias, m/s^2 Q16.",
    )
    # ---------------------------------------------------------------- state feedback
    per_rate = acc_scale / 2**Q_RATE
    per_angle = acc_scale / 2**Q_ANGLE
    per_mm = acc_scale / 1000.0
    for axis, prefix in (("roll", "ROLL"), ("pitch", "PITCH"), ("yaw", "YAW")):
        k = d.k_disc[axis]
        b.factor(f"K_{prefix}_ACC", k[0], f"{axis}: angular-accel Q8 -> command Q8")
        b.factor(f"K_{prefix}_RATE", k[1] * per_rate, f"{axis}: rate Q12 -> command Q8")
        b.factor(f"K_{prefix}_ANGLE", k[2] * per_angle, f"{axis}: angle error Q12 -> command Q8")
        b.factor(f"K_{prefix}_INT", k[3] * per_angle, f"{axis}: integral rad*s Q12 -> command Q8")
    for axis, prefix in (("roll_pos", "EAST"), ("pitch_pos", "NORTH")):
        k = d.k_disc[axis]
        b.factor(f"K_{prefix}_ACC", k[0], f"{axis}: angular-accel Q8 -> command Q8")
        b.factor(f"K_{prefix}_RATE", k[1] * per_rate, f"{axis}: rate Q12 -> command Q8")
        b.factor(f"K_{prefix}_ANGLE", k[2] * per_angle, f"{axis}: angle Q12 -> command Q8")
        b.factor(f"K_{prefix}_VEL", k[3] * per_mm, f"{axis}: velocity mm/s -> command Q8")
        b.factor(f"K_{prefix}_POS", k[4] * per_mm, f"{axis}: position error mm -> command Q8")
        b.factor(f"K_{prefix}_INT", k[5] * per_mm, f"{axis}: integral mm*s -> command Q8")
    k = d.k_disc["alt"]
    b.factor("K_ALT_VEL", k[0] * per_mm, "altitude: w mm/s -> command Q8")
    b.factor("K_ALT_POS", k[1] * per_mm, "altitude: z error mm -> command Q8")
    b.factor("K_ALT_INT", k[2] * per_mm, "altitude: integral mm*s -> command Q8")
    # ---------------------------------------------------------------- saturation and windup
    kn, ka = d.k_disc["pitch_pos"], d.k_disc["alt"]
    b.factor(
        "TRANSIT_XY_TO_ELIM",
        abs(kn[3] / kn[4]),
        "Eq. 2.35: transit speed mm/s -> position-error limit mm (k_u / k_x)",
    )
    b.factor(
        "TRANSIT_Z_TO_ELIM",
        abs(ka[0] / ka[1]),
        "Eq. 2.35: climb speed mm/s -> altitude-error limit mm (k_zdot / k_z)",
    )
    b.int_(
        "TRANSIT_XY_DEFAULT_MM_S",
        round(G.TRANSIT_XY_DEFAULT_M_S * 1000),
        "Default lateral transit speed.",
        "int16_t",
    )
    b.int_(
        "TRANSIT_Z_DEFAULT_MM_S",
        round(G.TRANSIT_Z_DEFAULT_M_S * 1000),
        "Default vertical transit speed.",
        "int16_t",
    )
    b.int_(
        "POS_ERR_MAX_MM",
        round(G.POS_ERR_ABS_MAX_M * 1000),
        "Hard clamp of position error, mm.",
        "int16_t",
    )
    b.int_(
        "Z_ERR_MAX_MM",
        round(G.Z_ERR_ABS_MAX_M * 1000),
        "Hard clamp of altitude error, mm.",
        "int16_t",
    )
    b.int_(
        "ANGLE_ERR_MAX_Q12",
        round(G.ANGLE_ERR_MAX_RAD * 2**Q_ANGLE),
        "Attitude error clamp, rad Q12.",
        "int16_t",
    )
    b.int_(
        "YAW_ERR_MAX_Q12",
        round(G.YAW_ERR_MAX_RAD * 2**Q_ANGLE),
        "Heading error clamp, rad Q12.",
        "int16_t",
    )
    b.int_(
        "INT_REGION_ANGLE_Q12",
        round(G.INT_REGION_ANGLE_RAD * 2**Q_ANGLE),
        "Anti-windup region, rad Q12.",
        "int16_t",
    )
    b.int_(
        "INT_REGION_YAW_Q12",
        round(G.INT_REGION_YAW_RAD * 2**Q_ANGLE),
        "Anti-windup region, rad Q12.",
        "int16_t",
    )
    b.int_(
        "INT_REGION_POS_MM", round(G.INT_REGION_POS_M * 1000), "Anti-windup region, mm.", "int16_t"
    )
    b.int_(
        "INT_HOLD_SPEED_SHIFT",
        G.INT_HOLD_SPEED_SHIFT,
        "Integrators hold outside their region only above transit speed >> this.",
        "uint8_t",
    )
    b.int_("INT_REGION_Z_MM", round(G.INT_REGION_Z_M * 1000), "Anti-windup region, mm.", "int16_t")
    kr, kp, ky = d.k_disc["roll"], d.k_disc["pitch"], d.k_disc["yaw"]
    ke = d.k_disc["roll_pos"]
    b.int_(
        "INT_MAX_ROLL_Q19",
        round(G.INT_MAX_ATT_RAD_S2 / kr[3] * 2**Q_ANGLE_ACC),
        "Roll integrator clamp, rad*s Q19.",
    )
    b.int_(
        "INT_MAX_PITCH_Q19",
        round(G.INT_MAX_ATT_RAD_S2 / kp[3] * 2**Q_ANGLE_ACC),
        "Pitch integrator clamp, rad*s Q19.",
    )
    b.int_(
        "INT_MAX_YAW_Q19",
        round(G.INT_MAX_YAW_RAD_S2 / ky[3] * 2**Q_ANGLE_ACC),
        "Yaw integrator clamp, rad*s Q19.",
    )
    b.int_(
        "INT_MAX_POS_Q7",
        round(G.INT_MAX_POS_RAD_S2 / abs(ke[5]) * 1000 * 2**Q_POS),
        "Position integrator clamp, mm*s Q7.",
    )
    b.int_(
        "INT_MAX_Z_Q7",
        round(G.INT_MAX_Z_M_S2 / ka[2] * 1000 * 2**Q_POS),
        "Altitude integrator clamp, mm*s Q7.",
    )
    b.int_(
        "CMD_MAX_RP_Q8",
        round(G.CMD_MAX_RP_RAD_S2 * acc_scale),
        "Roll/pitch command clamp, rad/s^2 Q8.",
        "int16_t",
    )
    b.int_(
        "CMD_MAX_YAW_Q8",
        round(G.CMD_MAX_YAW_RAD_S2 * acc_scale),
        "Yaw command clamp, rad/s^2 Q8.",
        "int16_t",
    )
    b.int_(
        "AZ_MIN_Q8",
        -round(G.AZ_MAX_G * g * acc_scale),
        "Most negative (largest upward) a_z command, m/s^2 Q8.",
        "int16_t",
    )
    # ---------------------------------------------------------------- mixer
    mixers = d.mixers
    scale = 2.0**Q_WSQ / acc_scale
    shifts = []
    for j in range(4):
        col_max = max(float(np.max(np.abs(mx[:, j]))) for mx in mixers) * scale
        shifts.append(qk(col_max)[1])
    for j, s in enumerate(shifts):
        b.int_(
            f"MIX_SHIFT_{j}", s, f"Shift of mixer column {j} (a_z, pdot, qdot, rdot).", "uint8_t"
        )
    flat = []
    for mx in mixers:
        for i in range(6):
            for j in range(4):
                flat.append(round(mx[i, j] * scale * 2 ** shifts[j]))
    b.int_(
        "N_MIXERS",
        len(mixers),
        "Mixing matrices in MIXERS (1 nominal + 6 reconfigured).",
        "uint8_t",
    )
    b.table(
        "MIXERS",
        flat,
        "Mixing matrices, [k][6*i + j]: rotor i (0..5) speed^2 Q4 per command j Q8, "
        "x 2**MIX_SHIFT_j; k = 0 nominal pinv(E) (2.32), k = i + 1 rotor i abandoned (3.42).",
    )
    wsq_idle = round(d.omega_idle**2 * 2**Q_WSQ)
    wsq_max = round(d.omega_cmd_max**2 * 2**Q_WSQ)
    b.int_(
        "WSQ_IDLE_Q4", wsq_idle, f"Idle rotor speed^2 while running ({d.omega_idle:.1f} rad/s), Q4."
    )
    b.int_(
        "WSQ_MAX_Q4", wsq_max, f"Largest commanded rotor speed^2 ({d.omega_cmd_max:.1f} rad/s), Q4."
    )
    # ---------------------------------------------------------------- setpoint map
    b.factor("SP_KE_MV", ph.k_e_v_s * 1000.0 / 2**2, "Back-EMF: omega Q2 -> mV")
    b.int_("SP_WSQ_SHIFT", WSQ_SETPOINT_SHIFT, "wsq_q4 >> this before SP_KR_MV.", "uint8_t")
    b.factor(
        "SP_KR_MV",
        ph.r_motor_ohm * ph.c_q / ph.k_e_v_s * 1000.0 * 2**WSQ_SETPOINT_SHIFT / 2**Q_WSQ,
        "Winding drop of the rotor torque: (wsq_q4 >> SP_WSQ_SHIFT) -> mV",
    )
    b.int_(
        "SP_I0_MV",
        round(ph.r_motor_ohm * ph.i0_a * 1000.0),
        "Winding drop of the no-load current, mV.",
        "int16_t",
    )
    v0_mv = round(ph.battery_nominal_v * 1000)
    b.int_("BATT_NOMINAL_MV", v0_mv, "Nominal battery voltage, mV.", "int16_t")
    b.int_(
        "BATT_MIN_MV",
        round(G.BATTERY_MIN_V_PER_CELL * ph.battery_cells * 1000),
        "Compensation clamp, mV.",
        "int16_t",
    )
    b.int_(
        "BATT_MAX_MV",
        round(G.BATTERY_MAX_V_PER_CELL * ph.battery_cells * 1000),
        "Compensation clamp, mV.",
        "int16_t",
    )
    b.factor(
        "SP_PER_MV_Q4",
        ph.setpoint_max / v0_mv * 16.0,
        "Motor mV at nominal battery -> setpoint, Q4",
    )
    b.factor("BATT_DV_TO_Q15", 2.0**15 / v0_mv, "Battery deviation mV -> (V - V0) / V0, Q15")
    b.int_("SP_MAX", ph.setpoint_max, "Largest BL-Ctrl setpoint.", "uint8_t")
    b.int_(
        "SP_MIN_RUNNING",
        ph.setpoint_min_running + 1,
        "Smallest setpoint sent while running.",
        "uint8_t",
    )
    return b.items
