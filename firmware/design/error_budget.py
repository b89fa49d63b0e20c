"""Quantisation error budget: how far the integer law may differ from its float reference.

Information: ``firmware.design.reference`` is the law as designed, in SI floats;
``firmware/law/step.py`` is the same algorithm in integers. This module bounds
their difference, per quantity (keys of ``differences``: SI units, setpoints in
BL-Ctrl counts). Two comparisons (docs/control.md, "Quantisation"):

* state-synchronised: ``Reference.state_from_law(st)`` converts the integer law's
  carried state exactly to SI, one ``step`` from it differs from ``law_step`` by that
  frame's rounding alone, at most ``step_bounds(env=Envelope.of_trace(...))``, a
  budget derived operation by operation from the Q-formats (``_budget``);
* free running (each law its own state from reset): at most
  ``free_running_bounds(frames, env=...)``, which grow with the run length where the
  law integrates rounding (heading, heading integrator, altitude observer bias);
  ``TRACKING_BOUNDS`` (measured on short scripted sequences) for the rest.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from firmware import law_constants as C
from firmware.design import gains as G
from firmware.design.gains import FloatDesign, motor_volts
from firmware.design.physical import RING_SUM
from firmware.design.quantise import Q_ACC, Q_WSQ
from firmware.design.reference import (
    MODE_ALT_HOLD,
    MODE_POSITION,
    Reference,
    RefOutputs,
    RefState,
    wrap_angle,
)
from firmware.law.laws import CONSTANTS_MODULES, LAW_NAMES
from firmware.law.structs import LawInputs, LawState

TRACKING_BOUNDS: dict[str, float] = {
    "setpoint": 3.0,
    "angle_rad": 5.0e-4,
    "rate_rad_s": 5.0e-4,
    "ang_acc_rad_s2": 0.15,
    "alt_m": 0.003,
    "climb_m_s": 0.008,
    "vel_m_s": 0.01,
    "cmd_rp_rad_s2": 0.3,
    "cmd_yaw_rad_s2": 0.1,
    "cmd_az_m_s2": 0.05,
}
"""Largest difference between the integer law and this reference, per quantity, over the
scripted sequences of tests/test_law_reference.py (about 2x the measured worst case;
measured values are listed in docs/control.md). Setpoints in BL-Ctrl counts."""


def differences(out: Any, ref: RefOutputs) -> dict[str, float]:
    """Absolute differences between integer ``LawOutputs`` and the reference, SI units."""
    sp = (out.motor1, out.motor2, out.motor3, out.motor4, out.motor5, out.motor6)
    q12, q8 = 2.0**-12, 2.0**-8
    return {
        "setpoint": max(abs(a - b) for a, b in zip(sp, ref.setpoints, strict=True)),
        "angle_rad": max(
            abs(out.phi_q12 * q12 - ref.phi),
            abs(out.theta_q12 * q12 - ref.theta),
            abs(wrap_angle(out.psi_q12 * q12 - ref.psi)),
        ),
        "rate_rad_s": max(
            abs(out.p_q12 * q12 - ref.rate[0]),
            abs(out.q_q12 * q12 - ref.rate[1]),
            abs(out.r_q12 * q12 - ref.rate[2]),
        ),
        "ang_acc_rad_s2": max(
            abs(out.pdot_q8 * q8 - ref.acc[0]),
            abs(out.qdot_q8 * q8 - ref.acc[1]),
            abs(out.rdot_q8 * q8 - ref.acc[2]),
        ),
        "alt_m": abs(out.alt_mm * 1e-3 - ref.alt_m),
        "climb_m_s": abs(out.climb_mm_s * 1e-3 - ref.climb_m_s),
        "vel_m_s": max(
            abs(out.vel_n_mm_s * 1e-3 - ref.vel_n), abs(out.vel_e_mm_s * 1e-3 - ref.vel_e)
        ),
        "cmd_rp_rad_s2": max(
            abs(out.cmd_pdot_q8 * q8 - ref.cmd[1]), abs(out.cmd_qdot_q8 * q8 - ref.cmd[2])
        ),
        "cmd_yaw_rad_s2": abs(out.cmd_rdot_q8 * q8 - ref.cmd[3]),
        "cmd_az_m_s2": abs(out.cmd_az_q8 * q8 - ref.cmd[0]),
    }


# ------------------------------------------------------------------ quantisation error budget
HALF = 0.5
"""Rounding error of ``mulsr`` and of every ``(x + 2**(s-1)) >> s``: half an output LSB."""
FLOOR = 1.0
"""Truncation error of a plain ``x >> s`` (gcc's arithmetic shift floors): under one LSB."""

_INT16 = 32767


def _factor_rel_error() -> float:
    """Largest relative error of a generated multiplier constant ``K / 2**S``.

    ``quantise.qk`` picks the largest shift that keeps ``|K| <= 16383``, so a constant is
    rounded by at most half an LSB of ``K`` and ``|K| >= 8191`` unless its shift hit
    ``SHIFT_MAX``; the worst relative error is therefore ``0.5 / min |K|`` over the
    constants the law multiplies by (read from the generated file).
    """
    names = [
        n
        for n in dir(C)
        if n.isupper() and hasattr(C, n + "_SHIFT") and isinstance(getattr(C, n), int)
    ]
    smallest = min(abs(getattr(C, n)) for n in names if getattr(C, n) != 0)
    return HALF / smallest


@dataclass(frozen=True)
class Envelope:
    """Largest magnitudes of the law's operands over the frames a bound is to cover.

    The constants' own quantisation (relative error ``rel``) and the heading rotation's
    angle error scale with the operand they multiply; the defaults are the full ranges
    (int16, clamps), ``Envelope.of_trace`` takes them from a recorded trace.
    """

    rate_q12: float = _INT16
    """Gyro rate, observed rate, rate innovation, rad/s Q12."""
    acc_q8: float = _INT16
    """Observed angular accelerations, rad/s^2 Q8."""
    tilt_q12: float = _INT16
    """Attitude (roll, pitch) and accelerometer tilt, rad Q12."""
    cmd_q8: float = max(C.CMD_MAX_RP_Q8, C.CMD_MAX_YAW_Q8)
    """Roll, pitch and yaw commands, rad/s^2 Q8."""
    az_q8: float = -C.AZ_MIN_Q8
    """Collective command, m/s^2 Q8."""
    vel_mm_s: float = _INT16
    """Observed horizontal and vertical speeds, mm/s."""
    pos_err_mm: float = C.POS_ERR_MAX_MM
    """Position and altitude errors, and observer innovations, mm."""
    alt_mm: float = 65535 * C.BARO_TO_MM / 2**C.BARO_TO_MM_SHIFT
    """Barometric altitude (pressure sum difference converted), mm."""
    yaw_cmd_q12: float = C.STICK_FULL * C.STICK_TO_YAW_RATE_Q12 / 2**C.STICK_TO_YAW_RATE_Q12_SHIFT
    """Yaw-rate command, rad/s Q12 (0: the yaw stick stayed centred)."""

    @classmethod
    def of_trace(cls, states: list[LawState], inputs: list[LawInputs]) -> Envelope:
        """The envelope of a recorded run (the integer law's own values, not differences).

        ``states`` are the states the frames start from plus the last returned one (so
        every frame's commands are among them), ``inputs`` the frames' inputs.
        """
        k_acc = C.ACC_TO_ANGLE_Q12 / 2**C.ACC_TO_ANGLE_Q12_SHIFT
        k_g = C.GYRO_TO_RATE_Q12 / 2**C.GYRO_TO_RATE_Q12_SHIFT
        rate = max(
            max(abs(i.gyro_roll), abs(i.gyro_pitch), abs(i.gyro_yaw)) * k_g + 1 for i in inputs
        )
        rate = max([rate] + [max(abs(s.p_q12), abs(s.q_q12), abs(s.r_q12)) for s in states])
        tilt = max(max(abs(i.acc_x), abs(i.acc_y)) * k_acc + 1 for i in inputs)
        tilt = max([tilt] + [max(abs(s.phi_q19), abs(s.theta_q19)) / 128 + 1 for s in states])
        pos_err = max(
            max(
                abs(s.xn_q7 - (i.target_n_mm << 7)) / 128,
                abs(s.xe_q7 - (i.target_e_mm << 7)) / 128,
                abs(s.z_q7 - s.z_ref_q7) / 128,
                abs(i.pos_n_mm - s.xn_q7 / 128) if i.pos_valid else 0.0,
                abs(i.pos_e_mm - s.xe_q7 / 128) if i.pos_valid else 0.0,
            )
            for s, i in zip(states, inputs, strict=False)
        )
        return cls(
            rate_q12=2 * rate,  # an innovation is at most the sum of two rates
            acc_q8=max(max(abs(s.pdot_q8), abs(s.qdot_q8), abs(s.rdot_q8)) for s in states),
            tilt_q12=2 * tilt,  # the correction's argument: accelerometer tilt - attitude
            cmd_q8=max(
                max(abs(s.cmd_pdot_q8), abs(s.cmd_qdot_q8), abs(s.cmd_rdot_q8)) for s in states
            ),
            az_q8=max(abs(s.cmd_az_q8) for s in states),
            vel_mm_s=max(max(abs(s.vn_q4), abs(s.ve_q4), abs(s.w_q4)) / 16 + 1 for s in states),
            pos_err_mm=min(pos_err + 1, C.POS_ERR_MAX_MM),
            yaw_cmd_q12=max(  # the law zeroes the command unless airborne
                min(abs(i.stick_yaw), C.STICK_FULL) if i.motors_running and i.in_air else 0
                for i in inputs
            )
            * C.STICK_TO_YAW_RATE_Q12
            / 2**C.STICK_TO_YAW_RATE_Q12_SHIFT,
            alt_mm=max(abs(i.pressure_ground - i.pressure) for i in inputs)
            * C.BARO_TO_MM
            / 2**C.BARO_TO_MM_SHIFT
            + 1,
        )


def _attitude_budget_q19(d: FloatDesign, env: Envelope) -> tuple[float, float, float]:
    """Per-frame error of the Q19 attitude update, Q19 LSB: roll/pitch on the ground,
    roll/pitch in the air, heading."""
    rel = _factor_rel_error()
    # attitude (Q19 state, one frame); a Q12 rate LSB integrates to one Q19 LSB
    e_gyro_q12 = HALF + rel * env.rate_q12  # gp, gq, gr; Q12 rad/s (= Q19 rad per frame)
    k_ground = C.ACC_GAIN_GROUND / 2**C.ACC_GAIN_GROUND_SHIFT  # Q19 per Q12
    k_wash = C.WASHOUT_GAIN / 2**C.WASHOUT_GAIN_SHIFT
    k_air = C.ACC_GAIN_AIR / 2**C.ACC_GAIN_AIR_SHIFT
    e_accang_q12 = HALF + rel * env.tilt_q12  # acc_phi / acc_theta conversion, saturated at int16
    e_att = []
    for corr, washout in ((k_ground, 0.0), (k_air + k_wash, HALF)):
        e_att.append(
            e_gyro_q12
            + HALF  # accelerometer correction rounded
            + corr * (e_accang_q12 + FLOOR)  # its argument: converted tilt, phi >> 7 floored
            + rel * corr * env.tilt_q12  # the gain itself, over its argument
            + washout  # washout rounded (in the air)
        )
    e_psi_q19 = e_gyro_q12
    return e_att[0], e_att[1], e_psi_q19


def _yaw_cmd_budget_q12(env: Envelope) -> float:
    """Rounding of the yaw-rate command, rad/s Q12 (= Q19 rad of ``psi_ref`` per frame);
    ``mulsr`` of a centred stick is exactly 0."""
    if env.yaw_cmd_q12 == 0:
        return 0.0
    return HALF + _factor_rel_error() * env.yaw_cmd_q12


def law_constants_of(design: FloatDesign | None) -> ModuleType:
    """The generated constants module of the law ``design`` describes (``design.law``:
    ``firmware.law_constants`` for hexamac, ``law_constants_thesis`` ...). The laws differ
    only in gains, the limits derived from them and the two baseline switches, so the
    budget's other operands are the same in every module."""
    if design is None:
        return C
    return importlib.import_module(CONSTANTS_MODULES[LAW_NAMES.index(design.law)])


def step_bounds(design: FloatDesign | None = None, env: Envelope | None = None) -> dict[str, float]:
    """Per-frame bound on |integer law - float reference| from the same state (``_budget``)."""
    return {k: v for k, v in _budget(design, env).items() if not k.startswith("_")}


def _budget(  # noqa: PLR0915
    design: FloatDesign | None = None, env: Envelope | None = None, random_only: bool = False
) -> dict[str, float]:
    """Per-frame bound on |integer law - float reference| when both start from the same state.

    The reference is fed ``Reference.state_from_law(st)`` (the integer law's carried state,
    converted exactly), so the only differences are this frame's roundings. Each term is
    the rounding of one operation of ``firmware/law/step.py`` (``HALF`` for ``mulsr`` and
    rounded shifts, ``FLOOR`` for plain ``>>``), propagated through the gains that follow
    it, plus the constant's own quantisation (relative error ``rel``, times the largest
    operand the clamps allow). Derivation in docs/control.md; keys as ``differences()``,
    SI units, setpoints in counts.
    """
    d = G.design() if design is None else design
    C = law_constants_of(d)  # noqa: N806 - the law's own gains and limits (its module, as step.py)
    ph = d.phys
    g = ph.gravity_m_s2
    # random_only: only the roundings of round-to-nearest operations (zero mean when the
    # operand's residues are well mixed); the rest (constants' own error, G_Q8 against g,
    # floors) is systematic: _altitude_chain_bounds accumulates it in the worst case.
    rel = 0.0 if random_only else _factor_rel_error()
    floor = 0.0 if random_only else FLOOR
    env = Envelope() if env is None else env
    q12, q8 = 2.0**-12, 2.0**-8
    e_att_ground, e_att_air, e_psi_q19 = _attitude_budget_q19(d, env)
    e_att_q19 = max(e_att_ground, e_att_air)
    e_rcmd_q12 = _yaw_cmd_budget_q12(env)
    e_gyro_q12 = e_psi_q19  # the heading's only error is the gyro conversion's
    e_angle12 = max(e_att_q19, e_psi_q19) / 128 + floor  # Q12 angle out (>> 7), vs exact
    # ---- rate observers (Q8 acceleration, Q12 rate)
    acc_lim, cmd_lim = env.acc_q8, env.cmd_q8
    e_rate, e_acc = 0.0, 0.0
    for a21, b2, lag, m_acc, m_rate in (
        (C.OBS_A21 / 2**C.OBS_A21_SHIFT, C.OBS_B2 / 2**C.OBS_B2_SHIFT,
         C.OBS_LAG / 2**C.OBS_LAG_SHIFT, C.OBS_M_ACC / 2**C.OBS_M_ACC_SHIFT,
         C.OBS_M_RATE / 2**C.OBS_M_RATE_SHIFT),
        (C.OBS_YAW_A21 / 2**C.OBS_YAW_A21_SHIFT, C.OBS_YAW_B2 / 2**C.OBS_YAW_B2_SHIFT,
         C.OBS_YAW_LAG / 2**C.OBS_YAW_LAG_SHIFT, C.OBS_YAW_M_ACC / 2**C.OBS_YAW_M_ACC_SHIFT,
         C.OBS_YAW_M_RATE / 2**C.OBS_YAW_M_RATE_SHIFT),
    ):  # fmt: skip
        e_bar = 2 * HALF + rel * (abs(a21) * acc_lim + abs(b2) * cmd_lim)  # rate_bar, Q12
        e_innov = e_bar + e_gyro_q12  # meas - rate_bar
        e_r = abs(1 - m_rate) * e_bar + abs(m_rate) * e_gyro_q12 + HALF + rel * env.rate_q12
        e_abar = HALF + rel * abs(lag) * (acc_lim + cmd_lim)  # acc_bar, Q8
        e_a = e_abar + HALF + abs(m_acc) * e_innov + rel * abs(m_acc) * env.rate_q12
        e_rate, e_acc = max(e_rate, e_r), max(e_acc, e_a)
    # ---- altitude observer (w mm/s Q4, z mm Q7, bias m/s^2 Q16)
    e_g_q8 = 0.0 if random_only else abs(C.G_Q8 - g * 256)
    e_accz_q8 = e_g_q8 + HALF  # G_Q8 and the bias rounded to Q8 (cmd_az is carried state)
    accz_lim = C.G_Q8 - C.AZ_MIN_Q8 + (C.ABIAS_MAX_Q16 >> 8)
    a_w, a_z = C.ALT_A_TO_W / 2**C.ALT_A_TO_W_SHIFT, C.ALT_A_TO_Z / 2**C.ALT_A_TO_Z_SHIFT
    e_wbar_q4 = HALF + a_w * e_accz_q8 + rel * a_w * accz_lim
    # w_q4 rounded to mm/s, which one frame adds as Q7 mm (1 mm/s x T = 1 Q7 LSB): HALF
    e_zbar_q7 = HALF + HALF + a_z * e_accz_q8 + rel * a_z * accz_lim
    e_w_q4 = e_z_q7 = e_b_q16 = 0.0
    for mw, mz, mb, e_zmeas_mm in (
        (C.ALT_M_W_BARO / 2**C.ALT_M_W_BARO_SHIFT, C.ALT_M_Z_BARO / 2**C.ALT_M_Z_BARO_SHIFT,
         C.ALT_M_B_BARO / 2**C.ALT_M_B_BARO_SHIFT, HALF + rel * env.alt_mm),
        (C.ALT_M_W_POS / 2**C.ALT_M_W_POS_SHIFT, C.ALT_M_Z_POS / 2**C.ALT_M_Z_POS_SHIFT,
         C.ALT_M_B_POS / 2**C.ALT_M_B_POS_SHIFT, 0.0),  # the position input is exact
    ):  # fmt: skip
        e_innov_mm = e_zmeas_mm + HALF + e_zbar_q7 / 128  # z_bar rounded to mm
        e_w_q4 = max(e_w_q4, e_wbar_q4 + HALF + mw * e_innov_mm + rel * mw * env.pos_err_mm)
        e_z_q7 = max(e_z_q7, e_zbar_q7 + HALF + mz * e_innov_mm + rel * mz * env.pos_err_mm)
        e_b_q16 = max(e_b_q16, HALF + mb * e_innov_mm + rel * mb * env.pos_err_mm)
    e_alt_mm = HALF + e_z_q7 / 128  # output rounded to mm
    e_climb_mm_s = HALF + e_w_q4 / 16
    # ---- horizontal observers (v mm/s Q4, x mm Q7); rotation by the heading table
    step_rad = math.pi / 128  # table spacing
    e_sincos = (
        HALF / 2**14 * 2  # table entry and interpolation rounded (Q14)
        + step_rad**2 / 8  # linear interpolation of sin between table points
        + (e_angle12 + HALF * 2**12 * 2 * math.pi / 65536) * q12  # psi12 and its binary angle
        + rel
    )
    tilt = C.TILT_TO_ACC_Q8 / 2**C.TILT_TO_ACC_Q8_SHIFT
    a_tilt_lim = tilt * env.tilt_q12  # g * tilt, Q8
    e_afr_q8 = HALF + tilt * e_angle12 + rel * a_tilt_lim  # a_fwd / a_right
    e_an_q8 = 2 * (HALF + e_afr_q8 + a_tilt_lim * e_sincos) + HALF  # rotated, + bias (Q8)
    p_v, p_x = C.POS_A_TO_V / 2**C.POS_A_TO_V_SHIFT, C.POS_A_TO_X / 2**C.POS_A_TO_X_SHIFT
    an_lim = 2 * a_tilt_lim + (C.POS_BIAS_MAX_Q16 >> 8)
    e_vbar_q4 = HALF + p_v * e_an_q8 + rel * p_v * an_lim
    e_xbar_q7 = HALF + HALF + p_x * e_an_q8 + rel * p_x * an_lim  # speed to mm/s, as z_bar
    e_pinnov_mm = HALF + e_xbar_q7 / 128
    m_v, m_x = C.POS_M_V / 2**C.POS_M_V_SHIFT, C.POS_M_X / 2**C.POS_M_X_SHIFT
    m_bp = C.POS_M_B / 2**C.POS_M_B_SHIFT
    e_v_q4 = e_vbar_q4 + HALF + m_v * e_pinnov_mm + rel * m_v * env.pos_err_mm
    e_x_q7 = e_xbar_q7 + HALF + m_x * e_pinnov_mm + rel * m_x * env.pos_err_mm
    e_bp_q16 = HALF + m_bp * e_pinnov_mm + rel * m_bp * env.pos_err_mm
    e_vel_mm_s = HALF + e_v_q4 / 16

    # ---- state feedback, command Q8 (clamp is 1-Lipschitz)
    def k_of(name: str) -> float:
        return abs(getattr(C, name)) / 2 ** getattr(C, name + "_SHIFT")

    def k_rel(*names_and_limits: tuple[str, float]) -> float:
        return sum(rel * k_of(n) * lim for n, lim in names_and_limits)

    stick = C.STICK_TO_ANGLE_Q12 / 2**C.STICK_TO_ANGLE_Q12_SHIFT
    e_cmdang = HALF + rel * stick * C.STICK_FULL  # phi_cmd, theta_cmd (Q12)
    e_err12 = e_angle12 + e_cmdang  # e_phi / e_theta, Q12
    e_int12 = floor + e_err12 / 128  # integral >> 7 after adding this frame's error
    e_rp_att = max(
        4 * HALF
        + k_of(p + "ACC") * e_acc
        + k_of(p + "RATE") * e_rate
        + k_of(p + "ANGLE") * e_err12
        + k_of(p + "INT") * e_int12
        + k_rel(
            (p + "ACC", env.acc_q8),
            (p + "RATE", env.rate_q12),
            (p + "ANGLE", C.ANGLE_ERR_MAX_Q12),
            (p + "INT", _INT16),
        )  # fmt: skip
        for p in ("K_ROLL_", "K_PITCH_")
    )
    e_vmm = HALF + e_v_q4 / 16
    e_emm = HALF + e_x_q7 / 128  # position rounded to mm; the target is exact
    e_imm = floor + e_emm / 128
    e_bq8 = HALF + e_bp_q16 / 256
    vel_lim, pos_lim = env.vel_mm_s, env.pos_err_mm
    e_rot = lambda e, lim: 2 * (HALF + e + lim * e_sincos)  # noqa: E731  rotated pair, one output
    acc2tilt = C.ACC_TO_TILT_Q12 / 2**C.ACC_TO_TILT_Q12_SHIFT
    e_ff12 = HALF + acc2tilt * e_rot(e_bq8, C.POS_BIAS_MAX_Q16 >> 8) + rel * acc2tilt * _INT16
    e_rp_pos = max(
        6 * HALF
        + k_of(p + "ACC") * e_acc
        + k_of(p + "RATE") * e_rate
        + k_of(p + "ANGLE") * (e_angle12 + e_ff12)
        + k_of(p + "VEL") * e_rot(e_vmm, vel_lim)
        + k_of(p + "POS") * e_rot(e_emm, pos_lim)
        + k_of(p + "INT") * e_rot(e_imm, C.INT_MAX_POS_Q7 >> 7)
        + k_rel(
            (p + "ACC", env.acc_q8),
            (p + "RATE", env.rate_q12),
            (p + "ANGLE", env.tilt_q12),
            (p + "VEL", vel_lim),
            (p + "POS", pos_lim),
            (p + "INT", C.INT_MAX_POS_Q7 >> 7),
        )  # fmt: skip
        for p in ("K_NORTH_", "K_EAST_")
    )
    e_rp = max(e_rp_att, e_rp_pos)
    e_yerr12 = floor + (e_psi_q19 + e_rcmd_q12) / 128  # (psi - psi_ref) >> 7, both updated
    e_yaw = (
        4 * HALF
        + k_of("K_YAW_ACC") * e_acc
        + k_of("K_YAW_RATE") * (e_rate + e_rcmd_q12)  # r - r_cmd
        + k_of("K_YAW_ANGLE") * e_yerr12
        + k_of("K_YAW_INT") * (floor + e_yerr12 / 128)
        + k_rel(
            ("K_YAW_ACC", env.acc_q8),
            ("K_YAW_RATE", env.rate_q12),
            ("K_YAW_ANGLE", C.YAW_ERR_MAX_Q12),
            ("K_YAW_INT", C.INT_MAX_YAW_Q19 >> 7),
        )  # fmt: skip
    )
    # collective: altitude law (hold / position) or open-loop throttle
    e_ez = 2 * HALF + e_z_q7 / 128  # z and z_ref rounded to mm
    az_lim = env.az_q8 + accz_lim
    e_az_alt = (
        3 * HALF
        + k_of("K_ALT_VEL") * (HALF + e_w_q4 / 16)
        + k_of("K_ALT_POS") * e_ez
        + k_of("K_ALT_INT") * (floor + e_ez / 128)
        + k_rel(
            ("K_ALT_VEL", env.vel_mm_s),
            ("K_ALT_POS", env.pos_err_mm),
            ("K_ALT_INT", C.INT_MAX_Z_Q7 >> 7),
        )
        + e_g_q8
        + HALF
        + e_b_q16 / 256  # the fed-forward bias rounded to Q8
    )
    tilt2_lim = C.TILT2_MAX_Q12
    e_tilt2_q12 = floor + 2 * 2 * env.tilt_q12 * e_angle12 / 4096  # (phi^2 + theta^2) >> 12
    e_tilt2_q12 = min(e_tilt2_q12, tilt2_lim)
    e_az_alt = e_az_alt * (1 + tilt2_lim / 2 / 4096) + az_lim * (floor + e_tilt2_q12) / 2 / 4096
    e_az_alt += HALF
    thr = C.THROTTLE_TO_AZ_Q8 / 2**C.THROTTLE_TO_AZ_Q8_SHIFT
    e_az = max(e_az_alt, HALF + rel * thr * C.STICK_FULL)
    # ---- mixer and setpoints
    sh = (C.MIX_SHIFT_0, C.MIX_SHIFT_1, C.MIX_SHIFT_2, C.MIX_SHIFT_3)
    e_cmd = (e_az, e_rp, e_rp, e_yaw)
    lim_cmd = (env.az_q8, env.cmd_q8, env.cmd_q8, env.cmd_q8)
    per_lsb = [2.0**-s for s in sh]
    e_wsq = 0.0
    for k in range(len(d.mixers)):
        for i in range(6):
            row = [C.MIXERS[(k * 6 + i) * 4 + j] * per_lsb[j] for j in range(4)]
            exact = d.mixers[k][i] * 2.0 ** (Q_WSQ - Q_ACC)
            e_i = sum(
                HALF + abs(row[j]) * e_cmd[j] + abs(row[j] - exact[j]) * lim_cmd[j]
                for j in range(4)
            )
            e_wsq = max(e_wsq, e_i)
    e_w2 = 2 * e_wsq + 1  # the common shift follows the extreme rotor (+ the >> 1 of centring)
    omega_idle_q2 = C.WSQ_IDLE_Q4**0.5
    e_omega_q2 = floor + e_w2 / (2 * omega_idle_q2)  # isqrt floors; d sqrt = dx / (2 sqrt)
    ke, kr = k_of("SP_KE_MV"), k_of("SP_KR_MV")
    omega_lim = C.WSQ_MAX_Q4**0.5
    e_mv = (
        2 * HALF
        + ke * e_omega_q2
        + kr * (floor + e_w2 / 2**C.SP_WSQ_SHIFT)
        + rel * (ke * omega_lim + kr * (C.WSQ_MAX_Q4 >> C.SP_WSQ_SHIFT))
        + HALF  # SP_I0_MV rounded to a mV
        + abs(  # the model's own constants against motor_volts (k_e, R I0, R c_Q / k_e)
            motor_volts(ph, omega_lim / 4) * 1000
            - (ke * omega_lim + kr * (C.WSQ_MAX_Q4 >> C.SP_WSQ_SHIFT) + C.SP_I0_MV)
        )
    )
    spm = k_of("SP_PER_MV_Q4")
    mv_lim = ke * omega_lim + kr * (C.WSQ_MAX_Q4 >> C.SP_WSQ_SHIFT) + C.SP_I0_MV
    e_spq4 = HALF + spm * e_mv + rel * spm * mv_lim
    v0 = C.BATT_NOMINAL_MV
    x_ext = max(abs(C.BATT_MIN_MV - v0), abs(C.BATT_MAX_MV - v0)) / v0
    series = x_ext**3 / (1 - x_ext)  # |1/(1+x) - (1 - x + x^2)| = |x|^3 / (1 + x)
    e_batt = series + (HALF + HALF + 2 * x_ext * (HALF + rel * x_ext * 2**15) / 2) / 2**14
    batt_max = 1 + x_ext + x_ext**2
    sp_q4_lim = spm * mv_lim
    e_sp = HALF + (HALF + batt_max * e_spq4 + sp_q4_lim * e_batt) / 16
    return {
        "setpoint": e_sp,
        "angle_rad": e_angle12 * q12,
        "rate_rad_s": e_rate * q12,
        "ang_acc_rad_s2": e_acc * q8,
        "alt_m": e_alt_mm * 1e-3,
        "climb_m_s": e_climb_mm_s * 1e-3,
        "vel_m_s": e_vel_mm_s * 1e-3,
        "cmd_rp_rad_s2": e_rp * q8,
        "cmd_yaw_rad_s2": e_yaw * q8,
        "cmd_az_m_s2": e_az * q8,
        # carried altitude-chain states (SI), for free_running_bounds
        "_w_m_s": e_w_q4 / 16 * 1e-3,
        "_z_m": e_z_q7 / 128 * 1e-3,
        # a frame that switches the altitude source restarts z at the rounded measurement
        "_z_switch_m": (HALF + rel * env.alt_mm) * 1e-3 + e_z_q7 / 128 * 1e-3,
        "_abias_m_s2": e_b_q16 / 2**16,
        "_int_z_m_s": e_ez * 1e-3 * d.t_s,
        "_az_m_s2": e_az * q8,
    }


def free_running_bounds(
    frames: int, design: FloatDesign | None = None, env: Envelope | None = None
) -> dict[str, float]:
    """Bounds on |integer law - float reference| after ``frames`` frames, each from reset.

    Free running, the reference carries its own state, so each frame's rounding is
    carried on by the law's own dynamics. The per-frame budget of ``step_bounds`` then:

    * roll, pitch: the complementary filter contracts a difference by ``a`` per frame
      (``T / tau_acc + T / tau_washout`` in the air, ``T / tau_ground`` on the ground), so
      ``B' = (1 - a) B + e`` never exceeds ``max(e_ground / a_ground, e_air / a_air)``
      whatever the order of the modes, nor ``max(e) * frames``; plus the output's floor;
    * heading: pure integration (no magnetometer), at most ``e_psi * frames``;
    * yaw command: its heading-error term follows ``psi - psi_ref`` (``psi_ref`` integrates
      the rounded yaw-rate command), at most ``(e_psi + e_rcmd) * frames``, and the heading
      integrator sums that plus the floor of ``(psi - psi_ref) >> 7`` every frame:
      ``T * sum_k ((e_psi + e_rcmd) k + 1 Q12 LSB)`` (quadratic in ``frames``).

    Other keys: ``TRACKING_BOUNDS`` (see docs/control.md for what is and is not derived).
    """
    d = G.design() if design is None else design
    env = Envelope() if env is None else env
    e_ground, e_air, e_psi = _attitude_budget_q19(d, env)
    e_head = e_psi + _yaw_cmd_budget_q12(env)
    t = d.t_s
    a_air = t / G.ACC_TAU_AIR_S + t / G.WASHOUT_TAU_S
    a_ground = t / G.ACC_TAU_GROUND_S
    q19, q12 = 2.0**-19, 2.0**-12
    att = min(max(e_ground / a_ground, e_air / a_air), max(e_ground, e_air) * frames) * q19
    psi = e_psi * frames * q19
    out = dict(TRACKING_BOUNDS)
    out["angle_rad"] = max(att, psi) + FLOOR * q12
    k = d.k_disc["yaw"]
    e_yaw = e_head * frames * q19
    int_yaw = t * (e_head * q19 * frames * (frames + 1) / 2 + FLOOR * q12 * frames)
    out["cmd_yaw_rad_s2"] = (
        step_bounds(d, env)["cmd_yaw_rad_s2"] + abs(k[2]) * e_yaw + abs(k[3]) * int_yaw
    )
    out.update(_altitude_chain_bounds(d, env, frames, out["angle_rad"]))
    return out


ALT_CHAIN = ("w", "z", "abias", "int_z", "cmd_az")
"""The altitude chain's carried states (RefState names; ``cmd_az`` is ``cmd[0]``)."""


def altitude_chain_matrix(d: FloatDesign, position_mode: bool) -> np.ndarray:
    """One airborne frame of the reference's altitude chain as a matrix on ``ALT_CHAIN``.

    In altitude hold and position mode the chain (observer speed, altitude and bias,
    altitude integral, collective command) is linear in its own states once the inputs
    (measured altitude, target) are fixed, so the frame maps a state difference
    ``dx`` to ``A dx``; ``A`` is taken column by column from ``Reference.step`` (exact up
    to float rounding: the map is affine) at level attitude inside the integrator region.
    """
    ref = Reference(d)
    inp = LawInputs(
        motors_running=1,
        in_air=1,
        alt_hold=0 if position_mode else 1,
        pos_valid=1 if position_mode else 0,
        stick_throttle=C.THROTTLE_MID,
        pos_d_mm=-1000,
        target_d_mm=-1000,
        pressure=6000,
        pressure_ground=6000 + round(1.0 / (d.phys.baro_m_per_count / RING_SUM)),
    )
    base = ref.reset()
    base.mode = MODE_POSITION if position_mode else MODE_ALT_HOLD
    base.pos_src = 1 if position_mode else 0
    base.z = base.z_ref = -1.0
    base.cmd = [-d.phys.gravity_m_s2, 0.0, 0.0, 0.0]

    def run(st: RefState) -> np.ndarray:
        _, nxt = ref.step(inp, st)
        return np.array([nxt.w, nxt.z, nxt.abias, nxt.int_z, nxt.cmd[0]])

    y0 = run(base)
    h = 1e-4
    cols = []
    for name in ALT_CHAIN:
        st = RefState(**{k: getattr(base, k) for k in base.__dataclass_fields__})
        st.cmd = list(base.cmd)
        if name == "cmd_az":
            st.cmd[0] += h
        else:
            setattr(st, name, getattr(st, name) + h)
        cols.append((run(st) - y0) / h)
    return np.array(cols).T


SIGMAS = 6.0
"""Width of the statistical bound of the altitude chain, standard deviations."""


def _altitude_chain_bounds(
    d: FloatDesign, env: Envelope, frames: int, angle_bound_rad: float
) -> dict[str, float]:
    """Free-running bounds of altitude, climb speed and collective command.

    The integer chain is ``x_int' = f(x_int) + e`` (``e``: this frame's rounding, at most
    ``_budget`` per state) and the reference's ``x' = f(x)``, so the difference obeys
    ``dx' = A dx + e``: ``dx_n = sum_{k<n} A^k e_{n-1-k}``. ``A`` has an eigenvalue of
    exactly 1: a bias difference is fed forward into the command and cancels in the
    observer's own prediction, so the observer never sees it, and it is carried for ever.
    The worst case (every frame's rounding at its extreme, in phase) then grows linearly
    without limit, to several m/s^2 within a minute, which bounds nothing. Instead the
    roundings are modelled as independent from frame to frame, each uniform within its
    budget (so of standard deviation at most ``budget / sqrt 3``; the operands carry sensor
    noise of many LSBs), with mean zero for round-to-nearest and ``-LSB/2`` for the
    integrator's floor in the command: ``|c sum A^k mu| + SIGMAS sqrt(sum_k (|c A^k| s)^2)``
    for output row ``c`` over the earlier frames, plus this frame's budget at its worst
    (the per-state errors of one frame are combined in their worst phase, ``|c A^k| s``);
    the random walk of the carried bias grows as ``sqrt(n)``. Both
    the baro and the position gains are evaluated and the larger kept; a tilt-compensation
    term ``|a_z| (phi dphi + theta dtheta)`` is added to the command's per-frame budget.
    """
    tilt_rad = env.tilt_q12 / 2 / 4096  # the envelope holds twice the attitude
    tilt_term = env.az_q8 / 256 * 2 * tilt_rad * angle_bound_rad  # systematic (worst case)
    keys = ("_w_m_s", "_z_m", "_abias_m_s2", "_int_z_m_s", "_az_m_s2")
    full, rnd = _budget(d, env), _budget(d, env, random_only=True)
    e = np.array([full[k] for k in keys]) + np.array([0, 0, 0, 0, tilt_term])
    sd = np.array([rnd[k] for k in keys]) / math.sqrt(3.0)  # uniform within the budget
    mu = e - np.array([rnd[k] for k in keys])  # systematic part, per frame, either sign
    n_states = len(ALT_CHAIN)
    worst = np.zeros(n_states)
    for pos_mode in (False, True):
        a = altitude_chain_matrix(d, pos_mode)
        p = a.copy()  # the current frame's own rounding is taken at its worst (e itself)
        syst = np.zeros(n_states)
        var = np.zeros(n_states)
        for _ in range(1, frames):
            syst += np.abs(p) @ mu
            var += (np.abs(p) @ sd) ** 2
            p = a @ p
        worst = np.maximum(worst, e + syst + SIGMAS * np.sqrt(var))
    return {
        "alt_m": float(worst[1]) + HALF * 1e-3,  # output rounded to mm
        "climb_m_s": float(worst[0]) + HALF * 1e-3,
        "cmd_az_m_s2": float(worst[4]),
    }
