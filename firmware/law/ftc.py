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
    ada_out, ada_state = adaptive_step(ada_in, ada_state)
    law_state = ftc_publish(ada_out, law_state)     # the mixer 3.42 for the next frame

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
"""

from __future__ import annotations

from firmware import law_constants as C
from firmware.cint import mulsr, sat16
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
    saturated = 1 if inp.law_flags & SATURATED_FLAGS else 0
    ada = AdaptiveInputs(
        wdot,
        sat16((p - st.rate_p_q12) << RATE_DIFF_SHIFT),
        sat16((q - st.rate_q_q12) << RATE_DIFF_SHIFT),
        sat16((r - st.rate_r_q12) << RATE_DIFF_SHIFT),
        inp.w2_q4_1,
        inp.w2_q4_2,
        inp.w2_q4_3,
        inp.w2_q4_4,
        inp.w2_q4_5,
        inp.w2_q4_6,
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
    return ada, FtcState(p, q, r, st.serial_on, rc_on, status)


def ftc_publish(out: AdaptiveOutputs, ls: LawState) -> LawState:
    """``ls`` with its mixer ``mix_<i>_<j>`` replaced by the unit's 3.42 (the same format).

    ``ls`` is not modified: a copy is returned (the C twin writes in place).
    """
    new = ls.copy()
    for name in MIX_FIELDS:
        setattr(new, name, getattr(out, name))
    return new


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
    "ftc_frame",
    "ftc_publish",
    "ftc_reset",
    "gyro_rate_q12",
    "rc_switch_on",
]
