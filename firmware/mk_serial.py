"""MK serial unit: the MikroKopter commands of ``PROTOCOL.md``, answers and the debug subscription.

Information (thesis 5.3.1 mains 1 and 8): the USART0 receive handler
(``firmware.uart``) is the only framing pass: it cuts ``'#'`` .. ``'\\r'``
out of the byte stream into its ring of whole frames. Step 1 hands each of
those frames to :meth:`MkSerial.receive`, which decodes it once -- shape,
checksum, address, command, the 6-bit payload code (integer loops, as the C
firmware's decoder would; ``protocol.messages`` only for the payload
layouts) -- and handles it by address and command. Anything that fails --
checksum, shape, an unknown command, a payload of the wrong size, a value out
of range, a command not allowed in the current mode -- is dropped and
counted, never acted on.

Unit boundary: the unit sees the UART (``can_queue``, the receive error
counters), the timing unit, the modes (read only) and a log line. What needs
the rest of the firmware comes back from :meth:`MkSerial.receive` as a
:class:`Request` for the main loop to act on (it owns the vision estimate,
the motor test, the BL-Ctrl parameter round, the settings and the reset);
answers that report firmware state are queued through the ``answer_*``
methods with the values the main loop passes in. Answers are queued
(``ANSWER_QUEUE_LEN``); step 8 (:meth:`MkSerial.output`) sends the oldest
answer first, then a due DebugOut, one frame per main loop into the
transmitter's next-frame slot, so the line runs back to back when busy.

Rules:

* ``v`` (address 1 or 0): version ``V`` (request ``REQ_VERSION``). ``a``: label ``A``.
* ``d``: DebugOut every ``interval`` x 10 ms, 0 stops; the subscription
  lapses ``DEBUG_LAPSE_MS`` after the last ``d``.
* ``q``: settings block ``Q`` (index 0, the active block, ``REQ_SETTINGS_READ``;
  others dropped).
* ``s``: validated field by field (``protocol.messages.SETTINGS_LIMITS`` and
  the cross checks of ``firmware.eeprom.validate``), refused while the
  motors run; accepted blocks (``REQ_SETTINGS_WRITE``) take effect at once
  and are written to EEPROM in the background; the ``S`` answer follows the
  write (accepted) or comes at once (refused, naming the field and the reason).
* ``w``: forwarded to the BL-Ctrl over TWI while the motors are off
  (``REQ_BLCTRL_PARAMS``), then read back; ``W`` carries the result (ok, absent,
  nack, refused_running, invalid, mismatch, checksum) and the values read back.
* ``u``: the parameters BL-Ctrl ``motor`` holds, read over TWI while the motors are
  off (``REQ_BLCTRL_READ``), answered with ``W``.
* ``t``: motor test setpoints (``REQ_MOTOR_TEST``), honoured only while the
  motors are inhibited and on the ground, for ``MOTOR_TEST_HOLD_MS`` after
  the last ``t``.
* ``R``: reset through the watchdog (``REQ_RESET``), honoured only while the
  motors are off.
* ``b``: vision estimate (``REQ_VISION``), answered with ``E`` (status).
* ``n``: transit speeds of the position controller (``REQ_NAV``), 0 or
  ``NAV_SPEED_MIN_MM_S`` .. ``NAV_SPEED_MAX_MM_S`` each; answered with ``N`` (the
  speeds in effect, also after a refused request).
* ``i``: ImuData ``I`` every ``interval`` main-loop frames (0 stops), the mean of the
  gyro rates and accelerations over those frames (:meth:`MkSerial.imu_sample`); lapses
  like ``d``. A due ``I`` goes out after the answers and before a DebugOut; while it
  waits for the line the sums go on, so it then averages more frames (``count``).
* ``f``: FtcStatus ``F`` (the adaptive law's estimates) every ``interval`` x 10 ms,
  0 stops, lapsing like ``d``; ``adapt`` 0 / 1 switches adaptation off / on
  (``REQ_ADAPT``), 255 leaves it. A due ``D`` goes before a due ``F``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Final

from firmware import costs, debug, eeprom
from firmware.cint import div, sat16, wrapu16
from protocol.framing import ADDR_ANY, ADDR_FC, Frame, encode_frame
from protocol.messages import (
    BlCtrlResult,
    MessageError,
    SettingsResult,
    build_payload,
    parse_frame,
)

if TYPE_CHECKING:
    from firmware.modes import Modes
    from firmware.timing import Timing
    from firmware.uart import Uart

SW_MAJOR, SW_MINOR, SW_PATCH = 0, 1, 0
PROTO_MAJOR, PROTO_MINOR = 11, 0
"""MikroKopter serial protocol version the FlightCtrl reports (``V``)."""
ANSWER_QUEUE_LEN = 8
DEBUG_LAPSE_MS = 4000
DEBUG_INTERVAL_UNIT_MS = 10
MOTOR_TEST_HOLD_MS = 500
VISION_STALE_MS = 500
IMU_MAX_INTERVAL = 64
"""Longest 'i' interval, main-loop frames (0.5 s); longer ones are refused."""
COST_IMU_SAMPLE = 90
"""Step 3 while 'I' is subscribed: six Q12 conversions and sums (int32) [estimate]."""
COST_IMU_MEAN = 160
"""Step 8 sending an 'I': six int32 divisions by the count (avr-gcc's __divmodsi4) [estimate]."""
IMU_MAX_COUNT = 255
"""Most frames one 'I' averages (its u8 ``count``, 2 s)."""
NAV_SPEED_MIN_MM_S = 50
NAV_SPEED_MAX_MM_S = 10000
"""Transit speeds an 'n' may set, mm/s (0 = the law's default): below 5 cm/s a transit
would take minutes (and the law's anti-windup rule, a quarter of the speed, would hold
the integrators almost always); 10 m/s is 3.5 x the thesis's fastest transit (2.85 m/s,
figure 6.18) and far inside the law's own cap of 32,767 mm/s."""

# --- the frame layout (docs/protocol.md; checksum "mk") ----------------------
OFFSET: Final = 0x3D
"""``'='``: a 6-bit payload or checksum character is ``OFFSET + value``."""
ADDR_BASE: Final = 0x61
"""``'a'``: the address character of address 0."""
ADDR_MAX: Final = 25
CHECKSUM_CHARS: Final = 2
"""Additive checksum: sum of ``'#'`` .. last payload character mod 4096, two characters."""
HEADER_BYTES: Final = 3
"""``'#'``, address, command."""

# --- what the main loop is asked to do (Request.kind) -------------------------
REQ_VERSION: Final = 1
"""'v': answer with :meth:`MkSerial.answer_version` and the hardware-error bytes."""
REQ_SETTINGS_READ: Final = 2
"""'q' 0: answer with :meth:`MkSerial.answer_settings` and the active settings."""
REQ_SETTINGS_WRITE: Final = 3
"""'s' accepted: adopt ``Request.settings`` and write it to EEPROM (answered after the write)."""
REQ_BLCTRL_PARAMS: Final = 4
"""'w' while the motors are off: the parameter round for ``motor`` (answered with ``W``)."""
REQ_MOTOR_TEST: Final = 5
"""'t' allowed: ``setpoints`` for ``MOTOR_TEST_HOLD_MS``."""
REQ_RESET: Final = 6
"""'R' allowed: watchdog reset."""
REQ_VISION: Final = 7
"""'b': adopt ``vision``, then answer with :meth:`MkSerial.answer_status`."""
REQ_ADAPT: Final = 8
"""'f' with adapt 0 or 1: the serial adaptation switch (``Request.adapt``)."""
REQ_NAV: Final = 9
"""'n' accepted: adopt ``Request.nav`` (transit speeds), then answer with
:meth:`MkSerial.answer_nav`."""
REQ_BLCTRL_READ: Final = 10
"""'u' while the motors are off: the parameter read round for ``motor`` (answered with ``W``)."""
ADAPT_UNCHANGED: Final = 255
"""'f' adapt value that leaves the switch as it is."""

BLCTRL_OK: Final[int] = BlCtrlResult["ok"]
BLCTRL_ABSENT: Final[int] = BlCtrlResult["absent"]
BLCTRL_NACK: Final[int] = BlCtrlResult["nack"]
BLCTRL_REFUSED_RUNNING: Final[int] = BlCtrlResult["refused_running"]
BLCTRL_INVALID: Final[int] = BlCtrlResult["invalid"]
BLCTRL_MISMATCH: Final[int] = BlCtrlResult["mismatch"]
BLCTRL_CHECKSUM: Final[int] = BlCtrlResult["checksum"]
"""``W`` result codes."""


class VisionPose:
    """The fields of a vision estimate ('b') the FlightCtrl uses."""

    def __init__(
        self,
        flags: int,
        position_mm: list[int],
        target_mm: list[int],
        velocity_mm_s: list[int] | None = None,
    ) -> None:
        self.flags: int = flags
        """Bit 0 position valid, bit 1 velocity valid, bit 3 target valid, bit 4 take off,
        bit 5 land (``protocol.messages.VisionEstimate``)."""
        self.position_mm: list[int] = position_mm
        """North, east, down, mm (int32 each)."""
        self.target_mm: list[int] = target_mm
        """Position target north, east, down, mm (int32 each)."""
        self.velocity_mm_s: list[int] = velocity_mm_s if velocity_mm_s is not None else [0, 0, 0]
        """Velocity north, east, down, mm/s (int16 each; meaningful with flags bit 1)."""


class Request:
    """A decoded command that the main loop acts on (a tagged record, as a C struct would be).

    Only the fields of ``kind`` carry meaning; the others keep their defaults.
    """

    def __init__(self, kind: int) -> None:
        self.kind: int = kind
        """One of the ``REQ_*`` constants."""
        self.motor: int = 0
        """``REQ_BLCTRL_PARAMS`` / ``REQ_BLCTRL_READ``: motor 0..5."""
        self.params: bytes = b""
        """``REQ_BLCTRL_PARAMS``: the 5-byte 'w' payload (motor, current A, temperature
        deg C, max setpoint, bitconfig), echoed in the ``W`` answer."""
        self.setpoints: list[int] = []
        """``REQ_MOTOR_TEST``: six BL-Ctrl setpoints 0..255."""
        self.settings: eeprom.Settings | None = None
        """``REQ_SETTINGS_WRITE``: the validated block."""
        self.vision: VisionPose | None = None
        """``REQ_VISION``: the estimate."""
        self.adapt: int = 0
        """``REQ_ADAPT``: 0 adaptation off, 1 on."""
        self.nav: list[int] = []
        """``REQ_NAV``: transit speeds horizontal, vertical, mm/s (0 = the law's default)."""


class MkSerial:
    """Frame decoding, command dispatch, answer queue and debug subscription."""

    def __init__(
        self, uart: Uart, timing: Timing, modes: Modes, log: Callable[[str], None]
    ) -> None:
        self.uart = uart
        """The byte level: transmit slot free (step 8) and receive error counters."""
        self.timing = timing
        self.modes = modes
        """Read only: which commands the current mode allows, and the ``E`` status."""
        self.log = log
        self.answers: list[tuple[str, bytes]] = []
        self.answers_dropped: int = 0
        self.frames_ok: int = 0
        """Frames acted on, uint16_t."""
        self.checksum_errors: int = 0
        """Complete frames dropped for a wrong checksum, uint16_t."""
        self.malformed: int = 0
        """Complete frames of an invalid shape (length, address, command or payload
        character), uint16_t."""
        self.invalid: int = 0
        """Frames that decoded but were refused: unknown command, bad size or value, not allowed now."""
        self.not_for_us: int = 0
        """Frames addressed to another device (ignored, not an error)."""
        self.debug_interval_ms: int = 0
        self.debug_deadline: int = 0
        self.debug_last_request: int = 0
        self.debug_pending: bool = False
        self.debug_sent: int = 0
        self.ftc_interval_ms: int = 0
        self.ftc_deadline: int = 0
        self.ftc_last_request: int = 0
        self.ftc_pending: bool = False
        self.ftc_sent: int = 0
        self.settings_pending_reply: bool = False
        self.status_sequence: int = 0
        self.imu_interval: int = 0
        """'i' interval, main-loop frames; 0 = not subscribed."""
        self.imu_last_request: int = 0
        self.imu_sums: list[int] = [0, 0, 0, 0, 0, 0]
        """Gyro p, q, r (rad/s Q12) and acc x, y, z (g Q12) summed since the last 'I', int32."""
        self.imu_n: int = 0
        self.imu_frame: int = 0
        """Frame counter of the newest sample in the sums."""
        self.imu_sent: int = 0
        self.imu_restarts: int = 0
        """Times the sums restarted because no 'I' went out for IMU_MAX_COUNT frames, uint16_t."""

    # --- step 1 ----------------------------------------------------------------
    def decode_errors(self) -> int:
        """Frames the decoder dropped (checksum, shape), uint16_t."""
        return wrapu16(self.checksum_errors + self.malformed)

    def receive(self, raw: bytes) -> tuple[int, Request | None]:
        """Main-loop step 1, one frame: decode it, handle it; ``(cycles, request or None)``.

        ``raw`` is one whole frame as the receive handler delimited it
        (``'#'`` .. ``'\\r'``). The cycles are this frame's share of step 1
        (decoding, and the dispatch when it decoded).
        """
        cost = costs.COST_STEP1_PER_BYTE * len(raw)
        frame = self._decode(raw)
        if frame is None:
            return cost, None
        return cost + costs.COST_STEP1_COMMAND, self._act(frame)

    def _decode(self, raw: bytes) -> Frame | None:
        """Check and decode one delimited frame; count and drop it if bad."""
        n = len(raw) - 1  # without the '\r'
        if n < HEADER_BYTES + CHECKSUM_CHARS or (n - HEADER_BYTES - CHECKSUM_CHARS) & 3:
            self.malformed = wrapu16(self.malformed + 1)
            return None
        end = n - CHECKSUM_CHARS
        s = 0
        for i in range(end):
            s += raw[i]
        s &= 0xFFF
        if raw[end] != OFFSET + (s >> 6) or raw[end + 1] != OFFSET + (s & 0x3F):
            self.checksum_errors = wrapu16(self.checksum_errors + 1)
            return None
        addr = raw[1] - ADDR_BASE
        cmd = raw[2]
        if not 0 <= addr <= ADDR_MAX or not (65 <= cmd <= 90 or 97 <= cmd <= 122):
            self.malformed = wrapu16(self.malformed + 1)
            return None
        payload = bytearray(((end - HEADER_BYTES) >> 2) * 3)
        k = 0
        for i in range(HEADER_BYTES, end, 4):
            group = 0
            for j in range(4):
                v = raw[i + j] - OFFSET
                if not 0 <= v <= 63:
                    self.malformed = wrapu16(self.malformed + 1)
                    return None
                group = (group << 6) | v
            payload[k] = group >> 16
            payload[k + 1] = (group >> 8) & 0xFF
            payload[k + 2] = group & 0xFF
            k += 3
        return Frame(addr, chr(cmd), bytes(payload))

    def lapse(self) -> None:
        """End of step 1: the debug subscription lapses without a 'd' for ``DEBUG_LAPSE_MS``."""
        if (
            self.debug_interval_ms
            and self.timing.stopwatch_ms(self.debug_last_request) >= DEBUG_LAPSE_MS
        ):
            self.debug_interval_ms = 0
            self.debug_pending = False
            self.log("debug subscription lapsed (no 'd' for 4 s)")
        if self.imu_interval and self.timing.stopwatch_ms(self.imu_last_request) >= DEBUG_LAPSE_MS:
            self.imu_interval = 0
            self.imu_n = 0
            self.imu_sums = [0, 0, 0, 0, 0, 0]
            self.log("IMU subscription lapsed (no 'i' for 4 s)")
        if (
            self.ftc_interval_ms
            and self.timing.stopwatch_ms(self.ftc_last_request) >= DEBUG_LAPSE_MS
        ):
            self.ftc_interval_ms = 0
            self.ftc_pending = False
            self.log("FTC subscription lapsed (no 'f' for 4 s)")

    def refuse(self) -> None:
        """Count a command that decoded but is not acted on."""
        self.invalid = wrapu16(self.invalid + 1)

    def _answer(self, command: str, payload: bytes) -> None:
        if len(self.answers) >= ANSWER_QUEUE_LEN:
            self.answers_dropped = wrapu16(self.answers_dropped + 1)
            return
        self.answers.append((command, payload))

    def _act(self, frame: Frame) -> Request | None:
        if frame.address not in (ADDR_FC, ADDR_ANY):
            self.not_for_us = wrapu16(self.not_for_us + 1)
            return None
        try:
            msg = parse_frame(frame, "to_fc")
        except MessageError:
            self.refuse()
            return None
        cmd = msg.command
        f = msg.fields
        if frame.address == ADDR_ANY and cmd not in ("v",):
            self.not_for_us = wrapu16(self.not_for_us + 1)
            return None
        self.frames_ok = wrapu16(self.frames_ok + 1)
        m = self.modes
        if cmd == "v":
            return Request(REQ_VERSION)
        if cmd == "a":
            if f.index >= len(debug.LABELS):
                self.refuse()
                return None
            self._answer("A", build_payload("A", index=f.index, label=debug.LABELS[f.index]))
            return None
        if cmd == "d":
            t = self.timing
            self.debug_last_request = t.stopwatch_start()
            self.debug_interval_ms = f.interval * DEBUG_INTERVAL_UNIT_MS
            if f.interval:
                self.debug_deadline = t.set_delay(0)
            else:
                self.debug_pending = False
            return None
        if cmd == "i":
            if f.interval > IMU_MAX_INTERVAL:
                self.refuse()
                return None
            self.imu_last_request = self.timing.stopwatch_start()
            if f.interval != self.imu_interval:
                self.imu_interval = f.interval
                self.imu_sums = [0, 0, 0, 0, 0, 0]
                self.imu_n = 0
            return None
        if cmd == "f":
            return self._ftc_request(f)
        if cmd == "q":
            if f.index != 0:
                self.refuse()
                return None
            return Request(REQ_SETTINGS_READ)
        if cmd == "s":
            return self._settings_write(f)
        if cmd == "w":
            return self._blctrl_params(f)
        if cmd == "u":
            return self._blctrl_read(f)
        if cmd == "t":
            if not m.motor_test_allowed:
                self.refuse()
                return None
            req = Request(REQ_MOTOR_TEST)
            req.setpoints = [int(v) for v in f.setpoint]
            return req
        if cmd == "R":
            if not m.motors_off:
                self.refuse()
                return None
            return Request(REQ_RESET)
        if cmd == "b":
            req = Request(REQ_VISION)
            req.vision = VisionPose(
                int(f.flags),
                [int(v) for v in f.position_mm],
                [int(v) for v in f.target_mm],
                [int(v) for v in f.velocity_mm_s],
            )
            return req
        if cmd == "n":
            req = Request(REQ_NAV)
            speeds = [int(f.transit_xy_mm_s), int(f.transit_z_mm_s)]
            for v in speeds:
                if v != 0 and not NAV_SPEED_MIN_MM_S <= v <= NAV_SPEED_MAX_MM_S:
                    self.refuse()
                    speeds = []  # refused: answered with the speeds in effect
                    break
            req.nav = speeds
            return req
        # a letter the FlightCtrl does not take (layouts exist for it)
        self.refuse()
        return None

    def _ftc_request(self, fields: Any) -> Request | None:
        """'f': the FtcStatus subscription, and the serial adaptation switch."""
        if fields.adapt not in (0, 1, ADAPT_UNCHANGED):
            self.refuse()
            return None
        t = self.timing
        self.ftc_last_request = t.stopwatch_start()
        self.ftc_interval_ms = fields.interval * DEBUG_INTERVAL_UNIT_MS
        if fields.interval:
            self.ftc_deadline = t.set_delay(0)
        else:
            self.ftc_pending = False
        if fields.adapt == ADAPT_UNCHANGED:
            return None
        req = Request(REQ_ADAPT)
        req.adapt = int(fields.adapt)
        return req

    def _settings_write(self, fields: Any) -> Request | None:
        values = {name: int(fields[name]) for name in eeprom.SETTINGS_FIELDS}
        if not self.modes.motors_off:
            field, reason = eeprom.FIELD_NONE, "motors running"
        else:
            field, reason = eeprom.validate(values)
        if field != eeprom.FIELD_NONE or reason:
            self.refuse()
            name = eeprom.SETTINGS_FIELDS[field] if field != eeprom.FIELD_NONE else "-"
            self.log(f"settings write refused: {name}: {reason}")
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
            return None
        self.settings_pending_reply = True
        req = Request(REQ_SETTINGS_WRITE)
        req.settings = eeprom.Settings(values)
        return req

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

    def _blctrl_params(self, fields: Any) -> Request | None:
        payload = build_payload("w", fields)
        if fields.motor >= 6:
            self.answer_blctrl(BLCTRL_INVALID, payload)
            return None
        if not self.modes.motors_off:
            self.answer_blctrl(BLCTRL_REFUSED_RUNNING, payload)
            return None
        req = Request(REQ_BLCTRL_PARAMS)
        req.motor = int(fields.motor)
        req.params = payload
        return req

    def _blctrl_read(self, fields: Any) -> Request | None:
        motor = int(fields.motor)
        payload = bytes([motor & 0xFF, 0, 0, 0, 0])  # echoed when nothing is read back
        if motor >= 6:
            self.answer_blctrl(BLCTRL_INVALID, payload)
            return None
        if not self.modes.motors_off:
            self.answer_blctrl(BLCTRL_REFUSED_RUNNING, payload)
            return None
        req = Request(REQ_BLCTRL_READ)
        req.motor = motor
        req.params = payload
        return req

    # --- answers with values from the main loop ----------------------------------
    def answer_version(self, hardware_error: list[int]) -> None:
        """``V`` with the five hardware-error bytes (``protocol.messages.VersionInfo``)."""
        self._answer(
            "V",
            build_payload(
                "V",
                sw_major=SW_MAJOR,
                sw_minor=SW_MINOR,
                proto_major=PROTO_MAJOR,
                proto_minor=PROTO_MINOR,
                sw_patch=SW_PATCH,
                hardware_error=hardware_error,
            ),
        )

    def answer_settings(self, block: bytes) -> None:
        """``Q`` with the active settings block (``firmware.eeprom.Settings.to_bytes``)."""
        self._answer("Q", block)

    def answer_blctrl(self, result: int, params: bytes) -> None:
        """``W``: a ``BLCTRL_*`` result and the 'w' payload it answers."""
        self._answer("W", bytes([result]) + params)

    def answer_status(self, position_hold: bool, vision_stale: bool, altitude_mm: int) -> None:
        """``E``, the status for the vision computer (altitude setpoint in mm)."""
        m = self.modes
        req = (
            (1 if position_hold else 0)
            | (2 if vision_stale else 0)
            | (4 if m.in_air else 0)
            | (8 if m.rc_lost else 0)
            | (16 if m.vision_air else 0)
            | (32 if m.vision_fallback else 0)
            | (64 if m.vision_landed else 0)
            | (128 if m.battery_limit else 0)
        )
        self.status_sequence = wrapu16(self.status_sequence + 1)
        self._answer(
            "E",
            build_payload(
                "E",
                mode=m.mode,
                requests=req,
                altitude_setpoint_mm=altitude_mm,
                sequence=self.status_sequence,
            ),
        )

    def answer_nav(self, transit_xy_mm_s: int, transit_z_mm_s: int) -> None:
        """``N``: the transit speeds in effect, mm/s."""
        self._answer(
            "N", build_payload("N", transit_xy_mm_s=transit_xy_mm_s, transit_z_mm_s=transit_z_mm_s)
        )

    def queue_position_hold(self, hold: bool) -> None:
        """The pilot's position-hold switch changed: unsolicited 'H'."""
        self._answer(
            "H", build_payload("H", hold=1 if hold else 0, sequence=self.status_sequence & 0xFF)
        )

    # --- step 3 (IMU subscription) -----------------------------------------------------
    def imu_sample(self, frame: int, values: list[int]) -> int:
        """Add one main-loop frame's ``values`` (gyro p, q, r rad/s Q12; acc x, y, z g Q12)
        while 'I' is subscribed (``frame``: the 128 Hz counter). An 'I' is due once
        ``imu_interval`` frames are in; until the line takes it the sums go on, so a late
        'I' averages more frames (its ``count``) and no sample is lost. Returns the cycles."""
        if not self.imu_interval:
            return 0
        sums = self.imu_sums
        for k in range(6):
            sums[k] += values[k]
        self.imu_frame = frame
        self.imu_n += 1
        if self.imu_n > IMU_MAX_COUNT:  # the line has not taken one for 2 s: start afresh
            self.imu_sums = [0, 0, 0, 0, 0, 0]
            self.imu_n = 0
            self.imu_restarts = wrapu16(self.imu_restarts + 1)
        return COST_IMU_SAMPLE

    def _imu_payload(self) -> bytes:
        """The due 'I': means of the sums (C integer division), then the sums restart."""
        n = self.imu_n
        sums = self.imu_sums
        payload = build_payload(
            "I",
            frame=self.imu_frame & 0xFFFF,
            count=n,
            gyro_q12=[sat16(div(sums[k], n)) for k in range(3)],
            acc_q12=[sat16(div(sums[k], n)) for k in range(3, 6)],
        )
        self.imu_sums = [0, 0, 0, 0, 0, 0]
        self.imu_n = 0
        return payload

    # --- step 8 ----------------------------------------------------------------
    def output(
        self,
        debug_payload: Callable[[], bytes],
        ftc_payload: Callable[[], bytes] | None = None,
    ) -> tuple[int, bytes | None]:
        """Main-loop step 8, first part: ``(cycles, frame)``, the next frame to send or None.

        ``debug_payload`` / ``ftc_payload`` build the DebugOut / FtcStatus payloads;
        each is called only when its frame goes out. The caller yields the cycles
        and then hands the frame to the transmitter.
        """
        t = self.timing
        if self.debug_interval_ms and t.check_delay(self.debug_deadline):
            self.debug_pending = True
            # keep the cadence; if far behind (line busy), restart from now
            nxt = wrapu16(self.debug_deadline + self.debug_interval_ms)
            self.debug_deadline = (
                nxt if not t.check_delay(nxt) else t.set_delay(self.debug_interval_ms)
            )
        if self.ftc_interval_ms and t.check_delay(self.ftc_deadline):
            self.ftc_pending = True
            nxt = wrapu16(self.ftc_deadline + self.ftc_interval_ms)
            self.ftc_deadline = nxt if not t.check_delay(nxt) else t.set_delay(self.ftc_interval_ms)
        if not self.uart.can_queue():
            return costs.COST_STEP8_IDLE, None
        if self.answers:
            cmd, payload = self.answers.pop(0)
        elif self.imu_interval and self.imu_n >= self.imu_interval:
            cmd, payload = "I", self._imu_payload()
            self.imu_sent = wrapu16(self.imu_sent + 1)
            cost = costs.COST_STEP8_FRAME_BASE + COST_IMU_MEAN
            frame = encode_frame(ADDR_FC, cmd, payload)
            return cost + costs.COST_STEP8_PER_PAYLOAD_BYTE * len(payload), frame
        elif self.debug_pending:
            self.debug_pending = False
            cmd, payload = "D", debug_payload()
            self.debug_sent = wrapu16(self.debug_sent + 1)
        elif self.ftc_pending and ftc_payload is not None:
            self.ftc_pending = False
            cmd, payload = "F", ftc_payload()
            self.ftc_sent = wrapu16(self.ftc_sent + 1)
        else:
            return costs.COST_STEP8_IDLE, None
        frame = encode_frame(ADDR_FC, cmd, payload)
        return costs.COST_STEP8_FRAME_BASE + costs.COST_STEP8_PER_PAYLOAD_BYTE * len(payload), frame

    def errors(self) -> int:
        """Every dropped serial input: byte level, frame level, refused commands, and
        requests left unanswered because the answer queue was full."""
        return wrapu16(
            self.uart.rx_errors() + self.decode_errors() + self.invalid + self.answers_dropped
        )
