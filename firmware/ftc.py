"""Failure-tolerant control on the FlightCtrl: the adaptive law's signals, gates and switches.

Information (issue 16 items 2, 4, 5; THESIS_GAPS 1.6): the main loop calls
:meth:`Ftc.step` after ``law_step`` in step 6 when the settings say the adaptive
law flies (``ada_controller`` 1). One frame:

1. measured rates (FTC-5), in the law's Q8 formats, unfiltered (the unit filters
   the error ``measured - model`` itself, so model and measurement see the same
   filter):

   * ``wdot_q8`` = ``-G_Q8 + acc_z x ACC_Z_TO_Q8``: the body-z specific force. The
     accelerometer neutral is calibrated level on the ground (reading -g), so the
     ring sum minus neutral is the change from -g;
   * ``pdot_q8``, ``qdot_q8``, ``rdot_q8``: the backward difference of this and the
     last frame's gyro rates (the 12-sample ring means, rad/s Q12, as the law scales
     them), x 128 Hz, to Q8: ``(g_k - g_(k-1)) << 3``. A difference, not the law's
     observer estimates ``pdot_q8``: those contain the observer's model (the command
     with nominal effectiveness), which pulls a lost rotor's deficit towards zero.
     The gyro means lag the frame by half a frame and the difference by another
     half; the unit's model uses the motor-lag state *before* this frame's command,
     one frame behind, so the two see about the same delay.

2. the command ``u_i`` = ``LawOutputs.w2_q4_i``, what the mixer commanded this
   frame (absolute omega^2, THESIS_GAPS 1.6.2);
3. the gates: armed (motors starting or running), in the air, enabled, not
   saturated (``LawOutputs.flags & 7``); enabled = the serial switch ('f' adapt;
   power-up value ``ada_enable``) and the R/C switch (``ch_adaptive`` above the
   switch threshold, or no channel set). Either one switches adaptation off;
   with it off the estimates are frozen (THESIS 7.2.1) and the mixer they gave
   keeps flying;
4. ``adaptive_step`` and the copy of its mixer 3.42 into ``LawState.mix_*`` for
   the next frame (the same format).

Integer only, C semantics (``firmware.cint``).
"""

from __future__ import annotations

from typing import Any

from firmware import law_constants as C
from firmware.cint import mulsr, sat16
from firmware.law.adaptive import adaptive_reset, adaptive_step
from firmware.law.adaptive_structs import AdaptiveInputs, AdaptiveOutputs
from firmware.law.step import MIX_FIELDS

SWITCH_THRESHOLD = 500
"""R/C switch on above this stick value (the same threshold as the hold switches)."""
CH_NONE = 255
"""``ch_adaptive`` when no receiver channel switches adaptation."""
SATURATED_FLAGS = 7
"""``LawOutputs.flags`` bits 0-2: range clipped, a rotor at the top, a rotor at idle."""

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


class Ftc:
    """The adaptive law's state on the FlightCtrl, its switches and its last outputs."""

    def __init__(self) -> None:
        self.state = adaptive_reset()
        self.out: AdaptiveOutputs | None = None
        """The last frame's outputs (None before the first frame)."""
        self.inputs: AdaptiveInputs | None = None
        """The last frame's inputs (for the debugger hook and tests)."""
        self.rate_prev_q12: list[int] = [0, 0, 0]
        """Last frame's gyro rates p, q, r, rad/s Q12."""
        self.serial_on = True
        """The serial switch ('f' adapt); set from ``ada_enable`` at power-up and on 's'."""
        self.rc_on = True
        """The R/C switch's last state while the signal was good (True: no channel set)."""
        self.status = 0
        """``STATE_*`` bits of the last frame."""

    def apply_settings(self, st: Any) -> None:
        """Power-up and accepted 's': the serial switch takes the setting ``ada_enable``."""
        self.serial_on = st.ada_enable != 0

    def rc_switch(self, st: Any, rc_ok: bool, stick: int) -> None:
        """Follow the R/C switch (``stick`` of channel ``ch_adaptive``); held while R/C is lost."""
        if st.ch_adaptive == CH_NONE:
            self.rc_on = True
        elif rc_ok:
            self.rc_on = stick > SWITCH_THRESHOLD

    def step(
        self,
        gyro: tuple[int, int, int],
        acc_z: int,
        law_out: Any,
        law_state: Any,
        armed: bool,
        in_air: bool,
    ) -> Any:
        """One frame after ``law_step``: returns the law state with the adaptive mixer.

        ``gyro``: the roll, pitch, yaw ring sums minus neutral (``LawInputs``'s);
        ``acc_z``: the z accelerometer sum minus neutral; ``law_out`` / ``law_state``:
        this frame's ``law_step`` outputs and new state (not modified: a copy with
        the mixer fields replaced is returned).
        """
        rates = [gyro_rate_q12(g) for g in gyro]
        d = [sat16((rates[a] - self.rate_prev_q12[a]) << 3) for a in range(3)]
        self.rate_prev_q12 = rates
        wdot = sat16(-C.G_Q8 + mulsr(acc_z, C.ACC_Z_TO_Q8, C.ACC_Z_TO_Q8_SHIFT))
        enabled = self.serial_on and self.rc_on
        saturated = (law_out.flags & SATURATED_FLAGS) != 0
        inp = AdaptiveInputs(
            wdot,
            d[0],
            d[1],
            d[2],
            law_out.w2_q4_1,
            law_out.w2_q4_2,
            law_out.w2_q4_3,
            law_out.w2_q4_4,
            law_out.w2_q4_5,
            law_out.w2_q4_6,
            1 if armed else 0,
            1 if in_air else 0,
            1 if enabled else 0,
            1 if saturated else 0,
        )
        out, self.state = adaptive_step(inp, self.state)
        self.inputs = inp
        self.out = out
        self.status = (
            STATE_FLYING
            | (STATE_ENABLED if enabled else 0)
            | (STATE_SERIAL_ON if self.serial_on else 0)
            | (STATE_RC_ON if self.rc_on else 0)
            | (STATE_ARMED if armed else 0)
            | (STATE_IN_AIR if in_air else 0)
            | (STATE_SATURATED if saturated else 0)
        )
        ls = law_state.copy()
        for name in MIX_FIELDS:
            setattr(ls, name, getattr(out, name))
        return ls

    def telemetry(self) -> dict[str, Any]:
        """The fields of the 'F' message (protocol.messages.FtcStatus)."""
        o = self.out
        if o is None:
            return {
                "lambda_q14": [1 << 14] * 6,
                "rotor": 0,
                "flags": 0,
                "state": self.status,
                "abandoned": 0,
                "e_uk": 0,
                "e_un": 0,
            }
        return {
            "lambda_q14": [
                o.lam_q14_1,
                o.lam_q14_2,
                o.lam_q14_3,
                o.lam_q14_4,
                o.lam_q14_5,
                o.lam_q14_6,
            ],  # fmt: skip
            "rotor": o.rotor,
            "flags": o.flags,
            "state": self.status,
            "abandoned": o.abandoned,
            "e_uk": o.e_uk,
            "e_un": o.e_un,
        }


__all__ = ["CH_NONE", "Ftc", "SWITCH_THRESHOLD", "gyro_rate_q12"]
