"""MK serial unit: the MikroKopter commands of ``PROTOCOL.md``, answers and the debug subscription.

Information (thesis 5.3.1 mains 1 and 8): step 1 takes each complete frame
the USART0 handler put in the ring, verifies and decodes it (``protocol``'s
framing and layouts; the receive buffer is the firmware's, ``RX_FRAME_MAX``)
and acts on it by address and command. Anything that fails -- checksum,
shape, an unknown command, a payload of the wrong size, a value out of range,
a command not allowed in the current mode -- is dropped and counted, never
acted on. Answers are queued (``ANSWER_QUEUE_LEN``); step 8 sends the oldest
answer first, then a due DebugOut, one frame per main loop into the
transmitter's next-frame slot, so the line runs back to back when busy.

Rules:

* ``v`` (address 1 or 0): version ``V``. ``a``: label ``A``.
* ``d``: DebugOut every ``interval`` x 10 ms, 0 stops; the subscription
  lapses ``DEBUG_LAPSE_MS`` after the last ``d``.
* ``q``: settings block ``Q`` (index 0, the active block; others dropped).
* ``s``: validated field by field (``protocol.messages.SETTINGS_LIMITS`` and
  the cross checks of ``firmware.eeprom.validate``), refused while the
  motors run; accepted blocks take effect at once and are written to EEPROM
  in the background; the ``S`` answer follows the write (accepted) or comes
  at once (refused, naming the field and the reason).
* ``w``: forwarded to the BL-Ctrl over TWI while the motors are off; ``W``
  carries the result (ok, absent, nack, refused_running, invalid).
* ``t``: motor test setpoints, honoured only while the motors are inhibited
  and on the ground, for ``MOTOR_TEST_HOLD_MS`` after the last ``t``.
* ``R``: reset through the watchdog, honoured only while the motors are off.
* ``b``: vision estimate, answered with ``E`` (status).
"""

from __future__ import annotations

from typing import Any

from firmware import costs, debug, eeprom
from firmware.cint import wrapu16
from protocol.framing import ADDR_ANY, ADDR_FC, FrameDecoder, encode_frame
from protocol.messages import (
    BlCtrlResult,
    MessageError,
    SettingsResult,
    build_payload,
    parse_frame,
)

SW_MAJOR, SW_MINOR, SW_PATCH = 0, 1, 0
PROTO_MAJOR, PROTO_MINOR = 11, 0
"""MikroKopter serial protocol version the FlightCtrl reports (``V``)."""
ANSWER_QUEUE_LEN = 8
DEBUG_LAPSE_MS = 4000
DEBUG_INTERVAL_UNIT_MS = 10
MOTOR_TEST_HOLD_MS = 500
VISION_STALE_MS = 500
FRAME_MAX = 80
"""Largest frame the firmware's receive buffer holds (``firmware.uart.RX_FRAME_MAX``)."""


class MkSerial:
    """Command dispatch, answer queue and debug subscription."""

    def __init__(self, fw: Any) -> None:
        self.fw = fw
        self.decoder = FrameDecoder("mk", max_frame_bytes=FRAME_MAX)
        self.answers: list[tuple[str, bytes]] = []
        self.answers_dropped: int = 0
        self.frames_ok: int = 0
        """Frames acted on, uint16_t."""
        self.invalid: int = 0
        """Frames that decoded but were refused: unknown command, bad size or value, not allowed now."""
        self.not_for_us: int = 0
        """Frames addressed to another device (ignored, not an error)."""
        self.debug_interval_ms: int = 0
        self.debug_deadline: int = 0
        self.debug_last_request: int = 0
        self.debug_pending: bool = False
        self.debug_sent: int = 0
        self.settings_pending_reply: bool = False
        self.param_pending: tuple[int, bytes] | None = None
        """A 'w' waiting for its TWI round: (motor, the parameters' payload)."""
        self.param_in_flight: bool = False
        self.motor_test: list[int] = [0] * 6
        self.motor_test_since: int = 0
        self.motor_test_active: bool = False
        self.vision: Any = None
        self.vision_ms: int = 0
        self.status_sequence: int = 0
        self.reset_requested: bool = False

    # --- step 1 ----------------------------------------------------------------
    def decode_errors(self) -> int:
        c = self.decoder.counters
        return c.checksum_errors + c.malformed + c.overlong + c.truncated

    def process(self) -> int:
        """Main-loop step 1: act on every complete frame in the ring; returns the cycle cost."""
        fw = self.fw
        cost = costs.COST_STEP1_IDLE
        while True:
            raw = fw.uart.take_frame()
            if raw is None:
                break
            cost += costs.COST_STEP1_PER_BYTE * len(raw)
            self.decoder.reset()
            frames = self.decoder.feed(raw)
            if not frames:
                continue
            cost += costs.COST_STEP1_COMMAND
            self._act(frames[0])
        # debug subscription lapse
        t = fw.timing
        if self.debug_interval_ms and t.stopwatch_ms(self.debug_last_request) >= DEBUG_LAPSE_MS:
            self.debug_interval_ms = 0
            self.debug_pending = False
            fw.mcu.log("debug subscription lapsed (no 'd' for 4 s)")
        if self.motor_test_active and (
            t.stopwatch_ms(self.motor_test_since) >= MOTOR_TEST_HOLD_MS or not fw.modes_allow_test()
        ):
            self.motor_test_active = False
            self.motor_test = [0] * 6
        return cost

    def _refuse(self) -> None:
        self.invalid = wrapu16(self.invalid + 1)

    def _answer(self, command: str, payload: bytes) -> None:
        if len(self.answers) >= ANSWER_QUEUE_LEN:
            self.answers_dropped = wrapu16(self.answers_dropped + 1)
            return
        self.answers.append((command, payload))

    def _act(self, frame: Any) -> None:
        fw = self.fw
        if frame.address not in (ADDR_FC, ADDR_ANY):
            self.not_for_us = wrapu16(self.not_for_us + 1)
            return
        try:
            msg = parse_frame(frame, "to_fc")
        except MessageError:
            self._refuse()
            return
        cmd = msg.command
        f = msg.fields
        if frame.address == ADDR_ANY and cmd not in ("v",):
            self.not_for_us = wrapu16(self.not_for_us + 1)
            return
        self.frames_ok = wrapu16(self.frames_ok + 1)
        if cmd == "v":
            self._answer(
                "V",
                build_payload(
                    "V",
                    sw_major=SW_MAJOR,
                    sw_minor=SW_MINOR,
                    proto_major=PROTO_MAJOR,
                    proto_minor=PROTO_MINOR,
                    sw_patch=SW_PATCH,
                    hardware_error=fw.hardware_error(),
                ),
            )
        elif cmd == "a":
            if f.index >= len(debug.LABELS):
                self._refuse()
                return
            self._answer("A", build_payload("A", index=f.index, label=debug.LABELS[f.index]))
        elif cmd == "d":
            t = fw.timing
            self.debug_last_request = t.stopwatch_start()
            self.debug_interval_ms = f.interval * DEBUG_INTERVAL_UNIT_MS
            if f.interval:
                self.debug_deadline = t.set_delay(0)
            else:
                self.debug_pending = False
        elif cmd == "q":
            if f.index != 0:
                self._refuse()
                return
            self._answer("Q", fw.settings.to_bytes())
        elif cmd == "s":
            self._settings_write(msg)
        elif cmd == "w":
            self._blctrl_params(msg)
        elif cmd == "t":
            if not fw.modes_allow_test():
                self._refuse()
                return
            self.motor_test = [int(v) for v in f.setpoint]
            self.motor_test_since = fw.timing.stopwatch_start()
            self.motor_test_active = True
        elif cmd == "R":
            if not fw.modes.motors_off:
                self._refuse()
                return
            self.reset_requested = True
        elif cmd == "b":
            self.vision = f
            self.vision_ms = fw.timing.stopwatch_start()
            self._answer("E", self.status_payload())
        else:  # a letter the FlightCtrl does not take (layouts exist for it)
            self._refuse()

    def _settings_write(self, msg: Any) -> None:
        fw = self.fw
        values = {name: int(msg.fields[name]) for name in eeprom.SETTINGS_FIELDS}
        if not fw.modes.motors_off:
            field, reason = eeprom.FIELD_NONE, "motors running"
        else:
            field, reason = eeprom.validate(values)
        if field != eeprom.FIELD_NONE or reason:
            self._refuse()
            name = eeprom.SETTINGS_FIELDS[field] if field != eeprom.FIELD_NONE else "-"
            fw.mcu.log(f"settings write refused: {name}: {reason}")
            self._answer(
                "S",
                build_payload(
                    "S",
                    index=values["index"],
                    result=SettingsResult["refused"],
                    field=field,
                    reason=reason,
                ),
            )
            return
        fw.apply_settings(eeprom.Settings(values))
        fw.eeprom.store(fw.settings)
        self.settings_pending_reply = True
        fw.mcu.log("settings accepted, writing EEPROM")

    def settings_written(self) -> None:
        """The EEPROM writer finished: answer the pending 's'."""
        if self.settings_pending_reply:
            self.settings_pending_reply = False
            self._answer(
                "S",
                build_payload(
                    "S",
                    index=0,
                    result=SettingsResult["accepted"],
                    field=eeprom.FIELD_NONE,
                    reason="",
                ),
            )

    def _blctrl_params(self, msg: Any) -> None:
        fw = self.fw
        f = msg.fields
        payload = build_payload("w", f)
        if f.motor >= 6:
            self._answer_w(BlCtrlResult["invalid"], payload)
        elif not fw.modes.motors_off:
            self._answer_w(BlCtrlResult["refused_running"], payload)
        elif not fw.motors.present & (1 << f.motor):
            self._answer_w(BlCtrlResult["absent"], payload)
        elif self.param_pending is not None or self.param_in_flight:
            self._refuse()
        else:
            self.param_pending = (int(f.motor), payload)

    def _answer_w(self, result: int, params_payload: bytes) -> None:
        self._answer("W", bytes([result]) + params_payload)

    def param_round_done(self, ok: bool) -> None:
        """Step 7 saw the parameter round finish."""
        if self.param_pending is not None:
            _, payload = self.param_pending
            self.param_pending = None
            self.param_in_flight = False
            self._answer_w(BlCtrlResult["ok"] if ok else BlCtrlResult["nack"], payload)

    def vision_stale(self) -> bool:
        return self.vision is None or self.fw.timing.stopwatch_ms(self.vision_ms) >= VISION_STALE_MS

    def status_payload(self) -> bytes:
        """The 'E' status for the vision computer."""
        fw = self.fw
        m = fw.modes
        req = (
            (1 if fw.position_hold else 0)
            | (2 if self.vision_stale() else 0)
            | (4 if m.in_air else 0)
            | (8 if m.rc_lost else 0)
        )
        self.status_sequence = wrapu16(self.status_sequence + 1)
        return build_payload(
            "E",
            mode=m.mode,
            requests=req,
            altitude_setpoint_mm=fw.altitude_setpoint_mm,
            sequence=self.status_sequence,
        )

    def queue_position_hold(self, hold: bool) -> None:
        """The pilot's position-hold switch changed: unsolicited 'H'."""
        self._answer(
            "H", build_payload("H", hold=1 if hold else 0, sequence=self.status_sequence & 0xFF)
        )

    # --- step 8 ----------------------------------------------------------------
    def output(self) -> tuple[int, bytes | None]:
        """Main-loop step 8, first part: ``(cycles, frame)``, the next frame to send or None.

        The caller yields the cycles and then hands the frame to the transmitter.
        """
        fw = self.fw
        t = fw.timing
        if self.debug_interval_ms and t.check_delay(self.debug_deadline):
            self.debug_pending = True
            # keep the cadence; if far behind (line busy), restart from now
            nxt = wrapu16(self.debug_deadline + self.debug_interval_ms)
            self.debug_deadline = (
                nxt if not t.check_delay(nxt) else t.set_delay(self.debug_interval_ms)
            )
        if not fw.uart.can_queue():
            return costs.COST_STEP8_IDLE, None
        if self.answers:
            cmd, payload = self.answers.pop(0)
        elif self.debug_pending:
            self.debug_pending = False
            cmd, payload = "D", fw.debug_payload()
            self.debug_sent = wrapu16(self.debug_sent + 1)
        else:
            return costs.COST_STEP8_IDLE, None
        frame = encode_frame(ADDR_FC, cmd, payload)
        return costs.COST_STEP8_FRAME_BASE + costs.COST_STEP8_PER_PAYLOAD_BYTE * len(payload), frame

    def errors(self) -> int:
        """Every dropped serial input: byte level, frame level, refused commands, and
        requests left unanswered because the answer queue was full."""
        return wrapu16(
            self.fw.uart.rx_errors() + self.decode_errors() + self.invalid + self.answers_dropped
        )
