"""The FlightCtrl's failure-tolerant-control glue as pure integer functions.

Information
-----------
``firmware/ftc.py`` (class ``Ftc``) wires the adaptive unit (``firmware/law/adaptive.py``)
into main-loop step 6; everything it computes is here, as pure functions of plain
integers with C semantics (``firmware.cint``), so that it has a C twin
(``firmware/avr/ftc.c``) proved bit for bit on simavr
(``emulator/testbed/avr/ftc_equiv.py``, docs/flash_equivalence.md). One frame, after
``law_step``::

    ada_in, fs = ftc_frame(FtcInputs(...), fs)      # switches, rates, command, gates
    ada_out, ada_state = adaptive_step(ada_in, ada_state, tab)  # tab: Ftc.table
    law_state, fs = ftc_publish(ada_out, law_state, fs)   # the mixer 3.42 for the next frame

:func:`ftc_frame`:

1. the R/C switch (:func:`rc_switch_on`): on with no channel set (``CH_NONE``); else,
   while the R/C signal is good, on when the channel's stick is above
   ``SWITCH_THRESHOLD`` (500, the hold switches' threshold: 500 is off, 501 on);
   held while the signal is lost;
2. measured rates (FTC-5), the law's Q8 formats, unfiltered (the unit filters the
   error ``measured - model`` itself):

   * ``wdot_q8 = sat16(-G_Q8 + mulsr(acc_z, ACC_Z_TO_Q8, ACC_Z_TO_Q8_SHIFT))``: the
     body-z specific force, m/s^2 Q8 (the neutral is calibrated level on the ground,
     at -g, so the sum minus neutral is the change from -g); ``|acc_z x 8368| <
     2**28``, no wrap;
   * ``pdot_q8 = sat16((p_k - p_(k-1)) << 3)`` and likewise q, r: the backward
     difference of this and the last frame's gyro rates (rad/s Q12, scaled exactly as
     ``law_step`` scales them, :func:`gyro_rate_q12`), x 128 Hz (2**7) to Q8 (2**-4):
     ``<< 3``; the difference of two int16 is below 2**17, times 8 below 2**20;

3. the command ``u_q4_i = w2_q4_i`` (absolute omega^2, THESIS_GAPS 1.6.2), copied;
4. the gates, 0/1: armed, in the air, enabled = serial switch and R/C switch both on,
   saturated = ``law_flags & SATURATED_FLAGS`` non-zero;
5. the state: this frame's rates (for the next difference), the switches, and the
   ``STATE_*`` bits of the frame (the 'F' message's ``state`` byte).

Byte-valued flags read as C reads them: 0 false, any other value true.

A reversible rotor (NOT THE HARDWARE; docs/control.md "Signed commands for a
reversible rotor"). With ``rev_rotor`` = n (the build option naming the rotor whose
BL-Ctrl takes the direction marker, ``docs/plant.md``), :func:`ftc_publish` decides for
the next frame: when the estimate of the rotor opposite n (n +- 3, 1-based) is below
``REVERSE_BELOW_Q14`` (0.9), rotor n is mixed signed by the glue (``rev_on``): its row
of the mixer 3.42 is kept in the glue's state and published to the law as 0, so
``law_step`` leaves it out of its range shift, its idle floor and its flags, and
:func:`ftc_frame` of the next frame mixes it from the law's commands itself:

* ``w2 = wrap32(sum_j mulsr(cmd_j, m_j, MIX_SHIFT_j))`` (the law's mixing, without the
  collective shift: that rotor carries no collective once its opposite is abandoned),
  clipped to ``+-WSQ_MAX_Q4`` (signed omega |omega|, Q4);
* the setpoint magnitude from ``|w2|`` by the law's own map (:func:`setpoint_of`,
  battery compensated, clipped to ``SP_MIN_RUNNING .. SP_MAX``, 4..255), the
  direction 1 when ``w2 < 0``; a clip at either end counts as saturated for the gate;
* the adaptive unit's command for that rotor is that signed ``w2``.

Without a reversible rotor (the hardware, ``rev_rotor`` 0) none of this runs and every
output is what it was.
"""

from __future__ import annotations

from firmware import adaptive_constants as A
from firmware import law_constants as C
from firmware.cint import clamp, isqrt32, mulsr, sat16, wrap32
from firmware.law.adaptive_structs import AdaptiveInputs, AdaptiveOutputs, FtcInputs, FtcState
from firmware.law.step import MIX_FIELDS
from firmware.law.structs import LawState

SWITCH_THRESHOLD = 500
"""R/C switch on above this stick value (the same threshold as the hold switches)."""
CH_NONE = 255
"""``ch_adaptive`` when no receiver channel switches adaptation."""
SATURATED_FLAGS = 7
"""``LawOutputs.flags`` bits 0-2: range clipped, a rotor at the top, a rotor at idle."""
RATE_DIFF_SHIFT = 3
"""Q12 rate difference per frame -> Q8 per second: x 128 Hz / 16 = x 8."""

STATE_FLYING = 1
STATE_ENABLED = 2
STATE_SERIAL_ON = 4
STATE_RC_ON = 8
STATE_ARMED = 16
STATE_IN_AIR = 32
STATE_SATURATED = 64
"""Bits of the 'F' ``state`` byte (protocol.messages.FtcStatus)."""


REV_MIX_FIELDS = ("rev_m0", "rev_m1", "rev_m2", "rev_m3")
"""``FtcState`` fields of the reversible rotor's mixer row (columns a_z, pdot, qdot, rdot)."""


def opposite_rotor(n: int) -> int:
    """The rotor 180 deg from rotor ``n`` (1..6), 1-based: n + 3 or n - 3."""
    return n + 3 if n <= 3 else n - 3


def battery_q14(battery_mv: int) -> int:
    """The setpoint map's compensation V0 / V, Q14, exactly as ``law_step`` computes it
    (``1 - x + x^2`` with ``x = (V - V0) / V0``; 1 when the voltage is 0, not measured)."""
    if battery_mv == 0:
        return 1 << 14
    vb = clamp(battery_mv, C.BATT_MIN_MV, C.BATT_MAX_MV)
    x = mulsr(vb - C.BATT_NOMINAL_MV, C.BATT_DV_TO_Q15, C.BATT_DV_TO_Q15_SHIFT)
    return (1 << 14) - (x >> 1) + mulsr(x, x, 16)


def setpoint_of(w2: int, batt_q14: int) -> tuple[int, bool]:
    """``(setpoint, at_top)``: ``law_step``'s map from rotor speed squared ``0 <= w2 <=
    WSQ_MAX_Q4`` ((rad/s)^2 Q4) to the BL-Ctrl setpoint ``SP_MIN_RUNNING .. SP_MAX``
    (back-EMF and winding drop, battery compensated), and whether it hit ``SP_MAX``."""
    omega_q2 = isqrt32(w2)
    mv = (
        mulsr(omega_q2, C.SP_KE_MV, C.SP_KE_MV_SHIFT)
        + mulsr(w2 >> C.SP_WSQ_SHIFT, C.SP_KR_MV, C.SP_KR_MV_SHIFT)
        + C.SP_I0_MV
    )
    sp_q4 = mulsr(mv, C.SP_PER_MV_Q4, C.SP_PER_MV_Q4_SHIFT)
    sp = (mulsr(sp_q4, batt_q14, 14) + 8) >> 4
    if sp >= C.SP_MAX:
        return C.SP_MAX, True
    if sp < C.SP_MIN_RUNNING:
        return C.SP_MIN_RUNNING, False
    return sp, False


def gyro_rate_q12(gyro_sum: int) -> int:
    """Gyro ring sum (neutral removed) -> rate, rad/s Q12, exactly as ``law_step`` scales it."""
    return sat16(mulsr(gyro_sum, C.GYRO_TO_RATE_Q12, C.GYRO_TO_RATE_Q12_SHIFT))


def ftc_reset() -> FtcState:
    """The power-up state: rates 0, both switches on, no status yet.

    (``Ftc.apply_settings`` then sets the serial switch from ``ada_enable``.)
    """
    return FtcState(0, 0, 0, 1, 1, 0)


def rc_switch_on(rc_on: int, ch_adaptive: int, rc_ok: int, stick: int) -> int:
    """The R/C switch after this frame: 1 on, 0 off, or ``rc_on`` held while R/C is lost.

    ``ch_adaptive``: the switch channel (``CH_NONE``: always on); ``rc_ok``: the signal
    is good (non-zero); ``stick``: the channel's value, -1000..1000.
    """
    if ch_adaptive == CH_NONE:
        return 1
    if rc_ok:
        return 1 if stick > SWITCH_THRESHOLD else 0
    return rc_on


def ftc_frame(inp: FtcInputs, st: FtcState) -> tuple[AdaptiveInputs, FtcState]:
    """One frame of the glue (module docstring): the adaptive unit's inputs and the new state."""
    rc_on = rc_switch_on(st.rc_on, inp.ch_adaptive, inp.rc_ok, inp.stick)
    p = gyro_rate_q12(inp.gyro_roll)
    q = gyro_rate_q12(inp.gyro_pitch)
    r = gyro_rate_q12(inp.gyro_yaw)
    wdot = sat16(-C.G_Q8 + mulsr(inp.acc_z, C.ACC_Z_TO_Q8, C.ACC_Z_TO_Q8_SHIFT))
    armed = 1 if inp.armed else 0
    in_air = 1 if inp.in_air else 0
    serial_on = 1 if st.serial_on else 0
    rc = 1 if rc_on else 0
    enabled = serial_on & rc
    u = [inp.w2_q4_1, inp.w2_q4_2, inp.w2_q4_3, inp.w2_q4_4, inp.w2_q4_5, inp.w2_q4_6]
    # the reversible rotor, mixed signed (NOT THE HARDWARE; module docstring)
    rev_sp = rev_dir = rev_sat = 0
    n = st.rev_rotor
    if st.rev_on and 1 <= n <= 6:
        v = wrap32(
            mulsr(inp.cmd_az_q8, st.rev_m0, C.MIX_SHIFT_0)
            + mulsr(inp.cmd_pdot_q8, st.rev_m1, C.MIX_SHIFT_1)
            + mulsr(inp.cmd_qdot_q8, st.rev_m2, C.MIX_SHIFT_2)
            + mulsr(inp.cmd_rdot_q8, st.rev_m3, C.MIX_SHIFT_3)
        )  # each term below 2**29 in magnitude (int16 x int16 >> 1 at least)
        if v >= C.WSQ_MAX_Q4:
            v = C.WSQ_MAX_Q4
            rev_sat = 1
        elif v <= -C.WSQ_MAX_Q4:
            v = -C.WSQ_MAX_Q4
            rev_sat = 1
        sp, top = setpoint_of(-v if v < 0 else v, battery_q14(inp.battery_mv))
        if top:
            rev_sat = 1
        rev_sp = sp
        rev_dir = 1 if v < 0 else 0
        u[n - 1] = v
    saturated = 1 if inp.law_flags & SATURATED_FLAGS or rev_sat else 0
    ada = AdaptiveInputs(
        wdot,
        sat16((p - st.rate_p_q12) << RATE_DIFF_SHIFT),
        sat16((q - st.rate_q_q12) << RATE_DIFF_SHIFT),
        sat16((r - st.rate_r_q12) << RATE_DIFF_SHIFT),
        u[0],
        u[1],
        u[2],
        u[3],
        u[4],
        u[5],
        armed,
        in_air,
        enabled,
        saturated,
    )
    status = (
        STATE_FLYING
        | (STATE_ENABLED if enabled else 0)
        | (STATE_SERIAL_ON if serial_on else 0)
        | (STATE_RC_ON if rc else 0)
        | (STATE_ARMED if armed else 0)
        | (STATE_IN_AIR if in_air else 0)
        | (STATE_SATURATED if saturated else 0)
    )
    return ada, FtcState(
        p,
        q,
        r,
        st.serial_on,
        rc_on,
        status,
        st.rev_on,
        inp.rev_rotor,
        st.rev_m0,
        st.rev_m1,
        st.rev_m2,
        st.rev_m3,
        rev_sp,
        rev_dir,
        rev_sat,
    )


def ftc_publish(out: AdaptiveOutputs, ls: LawState, fs: FtcState) -> tuple[LawState, FtcState]:
    """``ls`` with its mixer ``mix_<i>_<j>`` replaced by the unit's 3.42 (the same format),
    and the glue state with the reversible rotor's decision for the next frame.

    With ``fs.rev_rotor`` = n in 1..6 and ``out.lam_q14`` of the rotor opposite n below
    ``REVERSE_BELOW_Q14``, rotor n goes signed (``rev_on`` 1): its row is kept in
    ``rev_m0..3`` and published as 0; otherwise ``rev_on`` and the row are 0 and the
    mixer is copied whole. Neither argument is modified: copies are returned (the C twin
    writes in place).
    """
    new = ls.copy()
    for name in MIX_FIELDS:
        setattr(new, name, getattr(out, name))
    nfs = fs.copy()
    n = fs.rev_rotor
    on = 0
    if 1 <= n <= 6:
        lam_opp = getattr(out, f"lam_q14_{opposite_rotor(n)}")
        on = 1 if lam_opp < A.REVERSE_BELOW_Q14 else 0
    nfs.rev_on = on
    for j, name in enumerate(REV_MIX_FIELDS):
        if on:
            field = MIX_FIELDS[4 * (n - 1) + j]
            setattr(nfs, name, getattr(out, field))
            setattr(new, field, 0)
        else:
            setattr(nfs, name, 0)
    return new, nfs


__all__ = [
    "CH_NONE",
    "RATE_DIFF_SHIFT",
    "SATURATED_FLAGS",
    "STATE_ARMED",
    "STATE_ENABLED",
    "STATE_FLYING",
    "STATE_IN_AIR",
    "STATE_RC_ON",
    "STATE_SATURATED",
    "STATE_SERIAL_ON",
    "SWITCH_THRESHOLD",
    "REV_MIX_FIELDS",
    "battery_q14",
    "ftc_frame",
    "ftc_publish",
    "ftc_reset",
    "gyro_rate_q12",
    "opposite_rotor",
    "rc_switch_on",
    "setpoint_of",
]
