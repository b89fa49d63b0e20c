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

The integer computation is the pure ``firmware.law.ftc`` (``ftc_frame`` for items 1-3
and the switches, ``ftc_publish`` for item 4), whose C twin ``firmware/avr/ftc.c`` is
proved bit for bit on simavr (docs/flash_equivalence.md); this class only holds the
state between frames and hands the records over. Integer only, C semantics
(``firmware.cint``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from firmware import costs
from firmware.law.adaptive import adaptive_reset, adaptive_step, adaptive_table, factory_table
from firmware.law.adaptive_structs import (
    AdaptiveInputs,
    AdaptiveOutputs,
    AdaptiveState,
    AdaptiveTable,
    FtcInputs,
    FtcState,
)
from firmware.law.ftc import (
    CH_NONE,
    SATURATED_FLAGS,
    STATE_ARMED,
    STATE_ENABLED,
    STATE_FLYING,
    STATE_IN_AIR,
    STATE_RC_ON,
    STATE_SATURATED,
    STATE_SERIAL_ON,
    SWITCH_THRESHOLD,
    ftc_frame,
    ftc_publish,
    ftc_reset,
    gyro_rate_q12,
    rc_switch_on,
)

_FACTORY = factory_table()
"""The factory parameter table (``Ftc.extra_cycles`` compares with it)."""
_RC_HOLD = (0, False, 0)
"""``Ftc.step``'s R/C inputs when the caller gives none: signal lost, the switch holds."""


class Ftc:
    """The adaptive law's state on the FlightCtrl, its switches and its last outputs."""

    def __init__(self, reversible_rotor: int = 0) -> None:
        self.reversible_rotor = reversible_rotor
        """The build option ``BuildOptions.reversible_rotor`` (NOT THE HARDWARE): the rotor
        1..6 whose BL-Ctrl takes the direction marker, 0 none (``firmware.law.ftc``)."""
        self.state = adaptive_reset()
        self.table: AdaptiveTable = factory_table()
        """The unit's RAM parameter table (gamma, eps, clamps, abandonment), set from the
        settings by :meth:`apply_settings`; the factory one until then."""
        self.out: AdaptiveOutputs | None = None
        """The last frame's outputs (None before the first frame)."""
        self.inputs: AdaptiveInputs | None = None
        """The last frame's inputs (for the debugger hook and tests)."""
        self.fs = ftc_reset()
        """The glue's carried state (``FtcState``: last rates, switches, status)."""
        self.reverse: tuple[int, int, int] | None = None
        """``(rotor 1..6, setpoint 1..255, direction 1 reverse / 0 forward)`` of the
        reversible rotor when the glue mixed it signed this frame (NOT THE HARDWARE),
        else None: the main loop sends that setpoint with the direction marker."""
        self.hook: Callable[[FtcInputs, FtcState, AdaptiveState, Any], None] | None = None
        """Called each frame before the glue runs, with its inputs, the glue's and the unit's
        states and the law state it will publish into (records replayed on simavr by
        ``emulator.testbed.avr.ftc_equiv --flight``); None: no call."""

    @property
    def serial_on(self) -> bool:
        """The serial switch ('f' adapt); set from ``ada_enable`` at power-up and on 's'."""
        return self.fs.serial_on != 0

    @serial_on.setter
    def serial_on(self, on: bool) -> None:
        self.fs.serial_on = 1 if on else 0

    @property
    def rc_on(self) -> bool:
        """The R/C switch's last state while the signal was good (True: no channel set)."""
        return self.fs.rc_on != 0

    @property
    def status(self) -> int:
        """``STATE_*`` bits of the last frame."""
        return self.fs.status

    @property
    def rate_prev_q12(self) -> list[int]:
        """Last frame's gyro rates p, q, r, rad/s Q12."""
        fs = self.fs
        return [fs.rate_p_q12, fs.rate_q_q12, fs.rate_r_q12]

    def apply_settings(self, st: Any) -> None:
        """Power-up and accepted 's' (motors stopped): the serial switch takes the setting
        ``ada_enable``, and the unit's parameter table is converted from the settings'
        ``ada_gamma_q8``, ``ada_eps_ru``, ``ada_lambda_min_q14``, ``ada_lambda_max_q14``,
        ``ada_abandon_q14`` (``firmware.law.adaptive.adaptive_table``; not in the frame)."""
        self.serial_on = st.ada_enable != 0
        self.table = adaptive_table(
            st.ada_gamma_q8,
            st.ada_eps_ru,
            st.ada_lambda_min_q14,
            st.ada_lambda_max_q14,
            st.ada_abandon_q14,
        )

    @property
    def extra_cycles(self) -> int:
        """Cycles the unit's frame costs beyond ``costs.ADAPTIVE_UNIT_CYCLES`` with this
        table: 0 when it is the factory table in every field 3.41 reads (the C twin then
        runs its compiled-constant build of 3.41, ``ada_factory`` in adaptive.c; the
        abandonment threshold does not matter), else
        ``costs.ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES`` (measured)."""
        t, f = self.table, _FACTORY
        factory = (
            t.tg == f.tg
            and t.tg_shift == f.tg_shift
            and t.eps_ru == f.eps_ru
            and t.inv_eps_q14 == f.inv_eps_q14
            and t.inv_eps_shift == f.inv_eps_shift
            and t.lambda_min_q16 == f.lambda_min_q16
            and t.lambda_max_q16 == f.lambda_max_q16
        )
        return 0 if factory else costs.ADAPTIVE_OTHER_TABLE_EXTRA_CYCLES

    def rc_switch(self, st: Any, rc_ok: bool, stick: int) -> None:
        """Follow the R/C switch (``stick`` of channel ``ch_adaptive``); held while R/C is lost.

        (``step`` does the same with its ``rc`` inputs; this is the switch alone.)
        """
        self.fs.rc_on = rc_switch_on(self.fs.rc_on, st.ch_adaptive, 1 if rc_ok else 0, stick)

    def step(
        self,
        gyro: tuple[int, int, int],
        acc_z: int,
        law_out: Any,
        law_state: Any,
        armed: bool,
        in_air: bool,
        rc: tuple[int, bool, int] = _RC_HOLD,
        battery_mv: int = 0,
    ) -> Any:
        """One frame after ``law_step``: returns the law state with the adaptive mixer.

        ``gyro``: the roll, pitch, yaw ring sums minus neutral (``LawInputs``'s);
        ``acc_z``: the z accelerometer sum minus neutral; ``law_out`` / ``law_state``:
        this frame's ``law_step`` outputs and new state (not modified: a copy with
        the mixer fields replaced is returned); ``rc``: ``(ch_adaptive, rc_ok, stick)``
        for the R/C switch (default: signal lost, the switch holds); ``battery_mv``: the
        law's ``LawInputs.battery_mv`` (the reversible rotor's setpoint map).
        With a reversible rotor mixed signed this frame (:attr:`reverse`), the caller
        flies :attr:`reverse`'s setpoint and direction for that rotor instead of the
        law's (``firmware.law.ftc``).
        """
        ch, rc_ok, stick = rc
        fin = FtcInputs(
            gyro[0],
            gyro[1],
            gyro[2],
            acc_z,
            law_out.flags,
            law_out.w2_q4_1,
            law_out.w2_q4_2,
            law_out.w2_q4_3,
            law_out.w2_q4_4,
            law_out.w2_q4_5,
            law_out.w2_q4_6,
            1 if armed else 0,
            1 if in_air else 0,
            1 if rc_ok else 0,
            ch,
            stick,
            self.reversible_rotor,
            law_out.cmd_az_q8,
            law_out.cmd_pdot_q8,
            law_out.cmd_qdot_q8,
            law_out.cmd_rdot_q8,
            battery_mv,
        )
        if self.hook is not None:
            self.hook(fin, self.fs, self.state, law_state)
        inp, self.fs = ftc_frame(fin, self.fs)
        fs = self.fs
        # this frame's signed command of the reversible rotor, decided by the last publish
        self.reverse = (fs.rev_rotor, fs.rev_sp, fs.rev_dir) if fs.rev_sp else None
        out, self.state = adaptive_step(inp, self.state, self.table)
        self.inputs = inp
        self.out = out
        new_ls, self.fs = ftc_publish(out, law_state, fs)
        return new_ls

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


__all__ = [
    "CH_NONE",
    "Ftc",
    "SATURATED_FLAGS",
    "STATE_ARMED",
    "STATE_ENABLED",
    "STATE_FLYING",
    "STATE_IN_AIR",
    "STATE_RC_ON",
    "STATE_SATURATED",
    "STATE_SERIAL_ON",
    "SWITCH_THRESHOLD",
    "gyro_rate_q12",
]
