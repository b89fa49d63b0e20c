"""Every message of the Hexamac serial protocol, declared once with construct.

Each message is a :class:`MessageSpec` in :data:`MESSAGES`, keyed by its
command letter and direction (:data:`TO_FC`: from the ground station or vision
computer to the FlightCtrl; :data:`FROM_FC`: from the FlightCtrl). Layouts are
little endian (the AVR's byte order). Units and scaling are in each layout's
docstring and in ``docs/protocol.md``.

The framing adds zero padding up to a multiple of 3 bytes; :func:`parse_frame`
accepts a payload of the layout's size plus at most 2 padding bytes and
rejects anything else with :class:`MessageError`.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

from construct import (
    Adapter,
    Array,
    Bytes,
    Construct,
    Container,
    Default,
    FormatField,
    Int8ul,
    Int16sl,
    Int16ul,
    ListContainer,
    Renamed,
    Struct,
)

from protocol.framing import ADDR_FC, Frame, encode_frame

__all__ = [
    "FROM_FC",
    "TO_FC",
    "GAIN_FIELDS",
    "GAIN_PCT_DEFAULT",
    "GAIN_PCT_MAX",
    "LAW_GAINS",
    "DEBUG_CHANNELS",
    "FAST_BUILD_COMMANDS",
    "LABEL_CHARS",
    "MESSAGES",
    "Message",
    "MessageError",
    "MessageSpec",
    "SETTINGS_LIMITS",
    "SETTINGS_DEFAULTS",
    "SettingsResult",
    "BlCtrlResult",
    "build_frame",
    "build_payload",
    "parse_frame",
    "spec_for",
    "fast_unpacker",
    "unpack_debug_out",
]

TO_FC = "to_fc"
FROM_FC = "from_fc"

DEBUG_CHANNELS = 32
LABEL_CHARS = 16
MOTORS = 6


class MessageError(ValueError):
    """A frame whose command is unknown or whose payload does not fit its layout."""


class SpacePadded(Adapter):
    """ASCII text in a fixed field, padded with spaces (MikroKopter's label style)."""

    def __init__(self, length: int):
        super().__init__(Bytes(length))
        self.length = length

    def _decode(self, obj: bytes, context: Any, path: Any) -> str:
        return obj.decode("ascii", "replace").rstrip(" \x00")

    def _encode(self, obj: str, context: Any, path: Any) -> bytes:
        raw = obj.encode("ascii", "replace")[: self.length]
        return raw.ljust(self.length, b" ")


# --- layouts ------------------------------------------------------------

VersionRequest = Struct()
VersionRequest.__doc__ = "'v': ask for the version ('V'); also answered when sent to address 0."

VersionInfo = Struct(
    "sw_major" / Int8ul,
    "sw_minor" / Int8ul,
    "proto_major" / Int8ul,
    "proto_minor" / Int8ul,
    "sw_patch" / Int8ul,
    "hardware_error" / Array(5, Int8ul),
)
VersionInfo.__doc__ = """'V': software and protocol version, 5 hardware-error bytes (MikroKopter layout).

hardware_error bits (Hexamac): [0] bit i = BL-Ctrl i+1 missing at boot; [1] bit0 EEPROM
defaults loaded, bit1 gyro calibration out of range, bit2 pressure range not found,
bit3 R/C signal lost, bit4 low battery, bit5 battery limit (descending to land, latched
until the motors stop); [2..4] reserved (0)."""

DebugLabelRequest = Struct("index" / Int8ul)
DebugLabelRequest.__doc__ = "'a': request the label of debug channel ``index`` (0..31)."

DebugLabel = Struct("index" / Int8ul, "label" / SpacePadded(LABEL_CHARS))
DebugLabel.__doc__ = "'A': the 16-character, space-padded label of debug channel ``index``."

DebugRequest = Struct("interval" / Int8ul)
DebugRequest.__doc__ = """'d': subscribe to DebugOut every ``interval`` x 10 ms (0 stops).

The subscription lapses 4,000 ms after the last 'd' unless renewed."""

DebugOut = Struct("status" / Array(2, Int8ul), "analog" / Array(DEBUG_CHANNELS, Int16sl))
DebugOut.__doc__ = """'D': u8 status[2] + int16 analog[32], 66 bytes. Channel meanings and units are
given by the labels ('A'); the firmware documents them in docs/firmware.md."""

VisionEstimate = Struct(
    "sequence" / Int8ul,
    "flags" / Int8ul,
    "position_mm" / Array(3, Int16sl),
    "velocity_mm_s" / Array(3, Int16sl),
    "attitude_cdeg" / Array(3, Int16sl),
    "target_mm" / Array(3, Int16sl),
    "age_ms" / Default(Int8ul, 0),
)
VisionEstimate.__doc__ = """'b': estimate from the vision computer (to the FlightCtrl).

flags: bit0 position valid, bit1 velocity valid, bit2 attitude valid, bit3 target valid,
bit4 take off (leave the ground and fly to the target without the throttle stick),
bit5 land (descend to the target, touchdown detected by the FlightCtrl, motors to
idle); bits 6-7 reserved (0). docs/vision.md, "Vision-commanded flight".
position_mm / target_mm: earth frame (north, east, down), millimetres, +-32.767 m.
velocity_mm_s: earth frame, mm/s. attitude_cdeg: roll, pitch, yaw in 0.01 deg.
age_ms: how old the estimate is when the frame's first byte is sent, ms (the time it
is valid for, before the send; 255 = 255 ms or more); 0 = current or not given. Added
in the frame's padding byte: a 26-byte 'b' of an older sender reads as age 0 and the
frame length (42 bytes) is unchanged; a builder that does not name it sends 0."""

VisionStatus = Struct(
    "mode" / Int8ul,
    "requests" / Int8ul,
    "altitude_setpoint_mm" / Int16sl,
    "sequence" / Int16ul,
)
VisionStatus.__doc__ = """'E': FlightCtrl status for the vision computer.

mode: 0 motors inhibited, 1 starting, 2 running, 3 stopping, 4 calibrating.
requests: bit0 position hold requested, bit1 vision estimate stale, bit2 in air,
bit3 R/C lost, bit4 vision flight (in the air by a 'b' take-off, not by the throttle),
bit5 fallback (vision flight without a valid estimate: attitude controller, altitude
held on the barometer), bit6 landed by vision (touchdown detected after a 'b' land:
motors idle, integrators held), bit7 battery limit (descending to land; no take-off
until the motors stop). altitude_setpoint_mm: pilot's altitude setpoint above take-off (up
positive). sequence: frames sent, wrapping."""

ImuRequest = Struct("interval" / Int8ul)
ImuRequest.__doc__ = """'i': subscribe to ImuData every ``interval`` main-loop frames (1/128 s; 0 stops).

The subscription lapses 4,000 ms after the last 'i' unless renewed (as 'd')."""

ImuData = Struct(
    "frame" / Int16ul,
    "count" / Int8ul,
    "gyro_q12" / Array(3, Int16sl),
    "acc_q12" / Array(3, Int16sl),
)
ImuData.__doc__ = """'I': the FlightCtrl's inertial sensors, for the vision computer's EKF.

frame: low 16 bits of the 128 Hz main-loop frame counter at the newest sample (the
FlightCtrl's clock, 7.8125 ms per count). count: frames averaged (the interval).
gyro_q12: mean body rates p, q, r, rad/s Q12 (4096 = 1 rad/s), bias as calibrated at
rest. acc_q12: mean specific force, g Q12 (4096 = 1 g), body x and y; z is the
deviation from the reading at rest (positive = accelerating down), so the specific
force along z is acc_q12[2] / 4096 g - 1 g."""

NavRequest = Struct("transit_xy_mm_s" / Int16ul, "transit_z_mm_s" / Int16ul)
NavRequest.__doc__ = """'n': transit speeds for the position controller (eq. 2.35), from the vision
computer or the mission runner.

transit_xy_mm_s: horizontal, transit_z_mm_s: vertical transit speed, mm/s; 0 = the
law's default. Each is 0 or 50..10,000 mm/s, else the request is refused (counted) and
the speeds stay. Kept until changed or reset; answered with 'N'. The targets are the
'b' field target_mm."""

NavStatus = Struct("transit_xy_mm_s" / Int16ul, "transit_z_mm_s" / Int16ul)
NavStatus.__doc__ = """'N': answer to 'n': the transit speeds now in effect, mm/s (0 = the law's
default); a refused 'n' is answered with the unchanged speeds."""

PositionHold = Struct("hold" / Int8ul, "sequence" / Int8ul)
PositionHold.__doc__ = "'H': the pilot's position-hold switch changed: hold 1 = hold, 0 = release."

BlCtrlParams = Struct(
    "motor" / Int8ul,
    "current_limit_a" / Int8ul,
    "temperature_limit_c" / Int8ul,
    "max_setpoint" / Int8ul,
    "bitconfig" / Int8ul,
)
BlCtrlParams.__doc__ = """'w': BL-Ctrl parameters for motor ``motor`` (0..5), forwarded over TWI.

current_limit_a: A; temperature_limit_c: deg C; max_setpoint: 0..255; bitconfig: reserved, 0."""

BlCtrlParamsRead = Struct("motor" / Int8ul)
BlCtrlParamsRead.__doc__ = """'u': read back the parameters BL-Ctrl ``motor`` (0..5) holds, over TWI (answered with 'W')."""

BlCtrlResult = {
    "ok": 0,
    "absent": 1,
    "nack": 2,
    "refused_running": 3,
    "invalid": 4,
    "mismatch": 5,
    "checksum": 6,
}

BlCtrlParamsReply = Struct("result" / Int8ul, "params" / BlCtrlParams)
BlCtrlParamsReply.__doc__ = f"""'W': answer to a 'w' or 'u' ({BlCtrlResult}).

params: the parameters read back from the BL-Ctrl after the write (or by the 'u'), so
they are what the controller now holds; with a result other than ok or mismatch (the
read back differs from what was written), the request's own values. checksum: the read
back arrived with a wrong checksum."""

SettingsRequest = Struct("index" / Int8ul)
SettingsRequest.__doc__ = "'q': read settings block ``index`` (0: the active block)."

_SETTINGS_V1_FIELDS = (
    "index" / Int8ul,
    "version" / Int8ul,
    "rc_receiver" / Int8ul,
    "ch_roll" / Int8ul,
    "ch_pitch" / Int8ul,
    "ch_yaw" / Int8ul,
    "ch_throttle" / Int8ul,
    "ch_alt_hold" / Int8ul,
    "ch_pos_hold" / Int8ul,
    "motor_idle_setpoint" / Int8ul,
    "motor_max_setpoint" / Int8ul,
    "failsafe_timeout_ms" / Int16ul,
    "failsafe_throttle" / Int16ul,
    "low_battery_mv_per_cell" / Int16ul,
    "stick_angle_cdeg" / Int16ul,
    "stick_yaw_rate_cdeg_s" / Int16ul,
    "debug_checksum" / Int8ul,
    "reserved" / Int8ul,
)
SettingsV1 = Struct(*_SETTINGS_V1_FIELDS)
SettingsV1.__doc__ = """The version-1 settings block (23 bytes; no longer a message): what an
EEPROM written before the adaptive settings holds. The FlightCtrl migrates it to version 3
at boot (``firmware.eeprom``)."""

_SETTINGS_V2_FIELDS = (
    *_SETTINGS_V1_FIELDS[:-1],
    "law" / Int8ul,  # version 1's "reserved" byte (always 0 there: hexamac)
    "ada_controller" / Int8ul,
    "ada_enable" / Int8ul,
    "ch_adaptive" / Int8ul,
    "ada_gamma_q8" / Int16ul,
    "ada_eps_ru" / Int16ul,
    "ada_lambda_min_q14" / Int16ul,
    "ada_lambda_max_q14" / Int16ul,
    "ada_abandon_q14" / Int16ul,
)
SettingsV2 = Struct(*_SETTINGS_V2_FIELDS)
SettingsV2.__doc__ = """The version-2 settings block (36 bytes; no longer a message): version 3
without the gain percentages. The FlightCtrl migrates it to version 3 at boot
(``firmware.eeprom``: every gain at 100 %)."""

LAW_GAINS: tuple[tuple[str, str], ...] = (
    *(
        (axis, term)
        for axis in ("roll", "pitch", "yaw")
        for term in ("acc", "rate", "angle", "int")
    ),
    *(
        (axis, term)
        for axis in ("east", "north")
        for term in ("acc", "rate", "angle", "vel", "pos", "int")
    ),
    ("alt", "vel"),
    ("alt", "pos"),
    ("alt", "int"),
)
"""The control law's 27 state-feedback gains as (axis, term), in the settings' order: the
law's constants ``K_<AXIS>_<TERM>`` (``firmware/law_constants*.py``). Axis roll / pitch / yaw
(attitude, table 6.1), east / north (position hold, table 6.2: the roll / pitch loops with
position), alt (altitude); term acc (angular acceleration), rate, angle, int (integral),
vel (speed), pos (position)."""
GAIN_FIELDS: tuple[str, ...] = tuple(f"gain_{axis}_{term}_pct" for axis, term in LAW_GAINS)
"""Settings field of each gain of :data:`LAW_GAINS`: ``gain_<axis>_<term>_pct``."""
GAIN_PCT_DEFAULT = 100
GAIN_PCT_MAX = 200
"""A gain setting is the percentage of the law's designed gain, 0..200 (100 = as designed)."""

Settings = Struct(
    *_SETTINGS_V2_FIELDS,
    *(name / Int8ul for name in GAIN_FIELDS),
)
Settings.__doc__ = """'Q' (from the FlightCtrl) and 's' (to it): one settings block (version 3), kept in EEPROM with a CRC.

rc_receiver 0 PPM, 1 S.Bus; ch_*: receiver channel (0-based) of each function;
motor_idle_setpoint / motor_max_setpoint: BL-Ctrl setpoint while running (0..255; checked
but not read by today's law, whose idle and top are rotor speeds, WSQ_IDLE_Q4 and
WSQ_MAX_Q4, and whose setpoints span SP_MIN_RUNNING..SP_MAX of firmware/law_constants.py);
failsafe_timeout_ms: R/C silence before the failsafe; failsafe_throttle: throttle
(0..1000) the failsafe descends with; low_battery_mv_per_cell: warning threshold;
stick_angle_cdeg: tilt at full roll/pitch stick (0.01 deg); stick_yaw_rate_cdeg_s:
yaw rate at full yaw stick (both compiled into the law: only its values are accepted);
debug_checksum 0 mk, 1 crc16 (reserved for later); law: the control law flown, 0 hexamac
(128 Hz LQR redesign, bias feed-forward, tilt compensation), 1 thesis (tables 6.1 / 6.2 with
k_rdot 0, the thesis's baseline), 2 thesis-printed (the tables exactly as printed; its yaw
loop limit-cycles on this plant); docs/control.md "Two laws".
Adaptive law (chapter 3, docs/control.md): ada_controller 0 baseline mixer, 1 the adaptive
law's mixer 3.42 flies; ada_enable 1 adaptation on at power-up, 0 frozen (estimates held);
ch_adaptive: receiver channel of the adaptation switch (255 none); ada_gamma_q8: gamma,
1/s Q8; ada_eps_ru: eps of 3.10 in units of 32 (rad/s)^2; ada_lambda_min_q14 /
ada_lambda_max_q14: clamps of lambda_hat, Q14; ada_abandon_q14: abandonment threshold, Q14.
The gains, eps, clamps and threshold are compiled into the adaptive unit today: the
FlightCtrl accepts only its compiled values (docs/control.md).
Gains (version 3): gain_<axis>_<term>_pct, one byte per gain of LAW_GAINS, 0..200: the
percentage of the designed gain K_<AXIS>_<TERM> of the law flying (firmware/law_constants*.py);
the FlightCtrl flies (K * pct) / 100 (C division), computed when the settings are applied.
A percentage, not a mantissa: the three laws' gains have different mantissas and shifts."""

#: Inclusive range of every settings field the FlightCtrl accepts ('s' outside -> refused).
SETTINGS_LIMITS: dict[str, tuple[int, int]] = {
    "index": (0, 0),
    "version": (3, 3),
    "rc_receiver": (0, 1),
    "ch_roll": (0, 15),
    "ch_pitch": (0, 15),
    "ch_yaw": (0, 15),
    "ch_throttle": (0, 15),
    "ch_alt_hold": (0, 15),
    "ch_pos_hold": (0, 15),
    "motor_idle_setpoint": (1, 60),
    "motor_max_setpoint": (100, 255),
    "failsafe_timeout_ms": (100, 5000),
    "failsafe_throttle": (0, 1000),
    "low_battery_mv_per_cell": (3000, 4000),
    "stick_angle_cdeg": (500, 4500),
    "stick_yaw_rate_cdeg_s": (1000, 36000),
    "debug_checksum": (0, 0),
    "law": (0, 2),
    "ada_controller": (0, 1),
    "ada_enable": (0, 1),
    "ch_adaptive": (0, 255),
    "ada_gamma_q8": (1, 4096),
    "ada_eps_ru": (1, 32767),
    "ada_lambda_min_q14": (0, 16384),
    "ada_lambda_max_q14": (16384, 32767),
    "ada_abandon_q14": (0, 16384),
    **{name: (0, GAIN_PCT_MAX) for name in GAIN_FIELDS},
}

#: Factory settings (what a blank or corrupt EEPROM falls back to).
SETTINGS_DEFAULTS: dict[str, int] = {
    "index": 0,
    "version": 3,
    "rc_receiver": 1,
    "ch_roll": 0,
    "ch_pitch": 1,
    "ch_yaw": 3,
    "ch_throttle": 2,
    "ch_alt_hold": 4,
    "ch_pos_hold": 5,
    "motor_idle_setpoint": 12,
    "motor_max_setpoint": 250,
    "failsafe_timeout_ms": 500,
    "failsafe_throttle": 350,
    "low_battery_mv_per_cell": 3400,
    "stick_angle_cdeg": 2291,  # the law's full-stick tilt, 0.3999 rad (firmware.eeprom)
    "stick_yaw_rate_cdeg_s": 8594,  # ... and yaw rate, 1.5 rad/s
    "debug_checksum": 0,
    "law": 0,
    "ada_controller": 0,
    "ada_enable": 1,
    "ch_adaptive": 255,
    "ada_gamma_q8": 512,
    "ada_eps_ru": 659,
    "ada_lambda_min_q14": 0,
    "ada_lambda_max_q14": 24576,
    "ada_abandon_q14": 1638,
    **{name: GAIN_PCT_DEFAULT for name in GAIN_FIELDS},
}

SettingsResult = {"accepted": 0, "refused": 1}

SettingsReply = Struct(
    "index" / Int8ul,
    "result" / Int8ul,
    "field" / Int8ul,
    "reason" / SpacePadded(24),
)
SettingsReply.__doc__ = """'S': answer to 's': result 0 accepted, 1 refused; field: index of the
offending field in the Settings layout (255 when none); reason: ASCII, space padded."""

FtcRequest = Struct("interval" / Int8ul, "adapt" / Int8ul)
FtcRequest.__doc__ = """'f': subscribe to FtcStatus ('F') every ``interval`` x 10 ms (0 stops), and
switch adaptation: ``adapt`` 0 off (estimates frozen), 1 on, 255 unchanged.

The subscription lapses 4,000 ms after the last 'f' unless renewed (as 'd')."""

FtcStatus = Struct(
    "lambda_q14" / Array(MOTORS, Int16sl),
    "rotor" / Int8ul,
    "flags" / Int8ul,
    "state" / Int8ul,
    "abandoned" / Int8ul,
    "e_uk" / Int16sl,
    "e_un" / Int16sl,
)
FtcStatus.__doc__ = """'F': the adaptive law (chapter 3) from the FlightCtrl, 20 bytes.

lambda_q14: effectiveness estimates lambda_hat of rotors 1..6, Q14 (16384 = 1); rotor: the
rotor h(e) chose this frame, 1..6 (0 when disarmed or the adaptive law is not flying);
flags: the adaptive law's AFLAG bits (1 adapted, 2 mixer published, 4 singular, 8 mixer
entry clipped, 16 estimate at a clamp); state: bit0 the adaptive law flies (ada_controller),
bit1 adaptation enabled (setting, serial and R/C switch together), bit2 the serial switch
('f' adapt), bit3 the R/C switch (1 when no channel is set), bit4 armed, bit5 in the air,
bit6 the mixer saturated (gate closed); abandoned: bit i-1 = rotor i abandoned; e_uk, e_un:
the chosen rotor's and the other five's error contributions, units of 32 (rad/s)^2."""

MotorTest = Struct("setpoint" / Array(MOTORS, Int8ul))
MotorTest.__doc__ = (
    "'t': BL-Ctrl setpoints 0..255 for motors 1..6; honoured only while disarmed on the ground."
)

Reset = Struct()
Reset.__doc__ = "'R': reset the FlightCtrl (watchdog); honoured only while the motors are off."


@dataclass(frozen=True)
class MessageSpec:
    """One message: its command letter, direction, name and construct layout."""

    command: str
    direction: str
    name: str
    layout: Construct

    @cached_property
    def size(self) -> int:
        """Payload bytes of the layout (before framing pads to a multiple of 3)."""
        return int(self.layout.sizeof())

    @property
    def doc(self) -> str:
        return (vars(self.layout).get("__doc__") or "").strip()


_SPECS = [
    MessageSpec("v", TO_FC, "VersionRequest", VersionRequest),
    MessageSpec("V", FROM_FC, "VersionInfo", VersionInfo),
    MessageSpec("a", TO_FC, "DebugLabelRequest", DebugLabelRequest),
    MessageSpec("A", FROM_FC, "DebugLabel", DebugLabel),
    MessageSpec("d", TO_FC, "DebugRequest", DebugRequest),
    MessageSpec("D", FROM_FC, "DebugOut", DebugOut),
    MessageSpec("b", TO_FC, "VisionEstimate", VisionEstimate),
    MessageSpec("E", FROM_FC, "VisionStatus", VisionStatus),
    MessageSpec("H", FROM_FC, "PositionHold", PositionHold),
    MessageSpec("n", TO_FC, "NavRequest", NavRequest),
    MessageSpec("N", FROM_FC, "NavStatus", NavStatus),
    MessageSpec("i", TO_FC, "ImuRequest", ImuRequest),
    MessageSpec("I", FROM_FC, "ImuData", ImuData),
    MessageSpec("w", TO_FC, "BlCtrlParams", BlCtrlParams),
    MessageSpec("u", TO_FC, "BlCtrlParamsRead", BlCtrlParamsRead),
    MessageSpec("W", FROM_FC, "BlCtrlParamsReply", BlCtrlParamsReply),
    MessageSpec("q", TO_FC, "SettingsRequest", SettingsRequest),
    MessageSpec("Q", FROM_FC, "Settings", Settings),
    MessageSpec("s", TO_FC, "SettingsWrite", Settings),
    MessageSpec("S", FROM_FC, "SettingsReply", SettingsReply),
    MessageSpec("t", TO_FC, "MotorTest", MotorTest),
    MessageSpec("f", TO_FC, "FtcRequest", FtcRequest),
    MessageSpec("F", FROM_FC, "FtcStatus", FtcStatus),
    MessageSpec("R", TO_FC, "Reset", Reset),
]

#: (command letter, direction) -> spec.
MESSAGES: dict[tuple[str, str], MessageSpec] = {(s.command, s.direction): s for s in _SPECS}
_BY_LETTER: dict[str, MessageSpec] = {s.command: s for s in _SPECS}
assert len(_BY_LETTER) == len(_SPECS), "command letters must be unique across directions"


def spec_for(command: str, direction: str | None = None) -> MessageSpec:
    """The spec of ``command`` (letters are unique, so the direction is optional)."""
    spec = _BY_LETTER.get(command)
    if spec is None or (direction is not None and spec.direction != direction):
        where = f" {direction}" if direction else ""
        raise MessageError(f"unknown command {command!r}{where}")
    return spec


@dataclass(frozen=True)
class Message:
    """A parsed frame: which message, from which address, and its fields."""

    name: str
    command: str
    address: int
    fields: Container

    def __getattr__(self, item: str) -> Any:  # convenience: msg.analog
        try:
            return self.fields[item]
        except KeyError:
            raise AttributeError(item) from None


def _plain(obj: Any) -> Any:
    """construct Containers/ListContainers -> dicts/lists (for building from user data)."""
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    return obj


def _build_with_construct(spec: MessageSpec, fields: Any, kw: dict[str, Any]) -> bytes:
    """The reference build: plain copies of ``fields``, overridden by ``kw``, through construct."""
    values = dict(_plain(fields or {}))
    values.update(kw)
    try:
        return spec.layout.build(values)
    except Exception as exc:  # construct raises many kinds; report one
        raise MessageError(f"cannot build {spec.name} ('{spec.command}'): {exc}") from exc


def build_payload(command: str, fields: Mapping[str, Any] | None = None, **kw: Any) -> bytes:
    """Payload bytes of ``command`` from its fields (a mapping and/or keywords; keywords win).

    Layouts of plain integers and integer arrays are packed by a precomputed
    :class:`struct.Struct` (see :data:`FAST_BUILD_COMMANDS`); any input that
    path does not take as ordinary (missing field, wrong array length or type,
    a value :mod:`struct` refuses, an unusual ``fields`` type) goes through
    construct, so results and :class:`MessageError` messages are construct's.
    """
    plan = _FAST_PLANS.get(command)
    if plan is not None:
        payload = _fast_pack(plan, fields, kw)
        if payload is not None:
            return payload
    return _build_with_construct(spec_for(command), fields, kw)


def build_frame(
    command: str,
    fields: Mapping[str, Any] | None = None,
    *,
    address: int = ADDR_FC,
    checksum: str = "mk",
    **kw: Any,
) -> bytes:
    """A complete frame of ``command`` with its fields."""
    return encode_frame(address, command, build_payload(command, fields, **kw), checksum)


def parse_frame(frame: Frame, direction: str | None = None) -> Message:
    """The typed record of a decoded frame; :class:`MessageError` if it does not fit."""
    spec = spec_for(frame.command, direction)
    size = spec.size
    n = len(frame.payload)
    if not size <= n < size + 3:
        raise MessageError(f"{spec.name} ('{spec.command}') needs {size} payload bytes, got {n}")
    data = frame.payload[:size]
    plan = _FAST_PLANS.get(spec.command)
    if plan is not None:
        return Message(spec.name, spec.command, frame.address, _fast_unpack(plan, data))
    try:
        fields = spec.layout.parse(data)
    except Exception as exc:
        raise MessageError(f"cannot parse {spec.name}: {exc}") from exc
    return Message(spec.name, spec.command, frame.address, fields)


def _format_of(con: Construct) -> str:
    """The :mod:`struct` format of a fixed layout made of integer fields and arrays."""
    if isinstance(con, FormatField):
        return con.fmtstr[1:]
    if isinstance(con, Array) and isinstance(con.count, int):
        return _format_of(con.subcon) * con.count
    if isinstance(con, Struct):
        return "".join(_format_of(sc) for sc in con.subcons)
    if hasattr(con, "subcon"):  # Renamed and other wrappers
        return _format_of(con.subcon)
    raise TypeError(f"no struct format for {con!r}")


def fast_unpacker(command: str) -> struct.Struct:
    """A :class:`struct.Struct` equivalent to the layout of ``command`` (flat field order).

    For hot paths (decoding hours of DebugOut); derived from the construct
    declaration so the two can never disagree.
    """
    return struct.Struct("<" + _format_of(spec_for(command).layout))


#: struct byte-order prefixes of construct FormatFields the fast build path takes (no native "@").
_FAST_BYTE_ORDERS = frozenset("<>=!")
#: struct codes of integer FormatFields (these refuse floats, just as construct's build does).
_FAST_INT_CODES = frozenset("bBhHiIlLqQ")
_MISSING: Any = object()
#: Types :func:`_plain` rewrites; a value from ``fields`` of these types goes through construct.
_PLAINED = (Mapping, list, tuple)


@dataclass(frozen=True)
class _FastPlan:
    """A layout of integer fields as one :class:`struct.Struct` and its fields in order.

    ``fields`` holds (name, None) for a scalar and (name, count) for a fixed-count array.
    """

    packer: struct.Struct
    fields: tuple[tuple[str, int | None], ...]


def _fast_plan(layout: Construct) -> _FastPlan | None:
    """The fast build plan of ``layout``, or None if it holds anything but named integers/arrays.

    Accepted: a :class:`Struct` whose subcons are all named (not ``_``-prefixed)
    integer :class:`FormatField` s (also inside a :class:`Default`) or :class:`Array` s
    of a fixed int count of them, all of one byte order. The format comes from :func:`_format_of`.
    """
    if type(layout) is not Struct:
        return None
    orders: set[str] = set()
    fields: list[tuple[str, int | None]] = []
    for sc in layout.subcons:
        name = sc.name if type(sc) is Renamed else None
        if type(name) is not str or not name or name.startswith("_"):
            return None
        inner, count = sc.subcon, None
        if type(inner) is Default:  # packed when given; when missing construct fills it in
            inner = inner.subcon
        if type(inner) is Array:
            if type(inner.count) is not int or inner.count < 0:
                return None
            inner, count = inner.subcon, inner.count
        if type(inner) is not FormatField:
            return None
        order, code = inner.fmtstr[:1], inner.fmtstr[1:]
        if order not in _FAST_BYTE_ORDERS or code not in _FAST_INT_CODES:
            return None
        orders.add(order)
        fields.append((name, count))
    if len(orders) > 1:
        return None
    order = orders.pop() if orders else "<"
    return _FastPlan(struct.Struct(order + _format_of(layout)), tuple(fields))


def _fast_pack(plan: _FastPlan, fields: Any, kw: dict[str, Any]) -> bytes | None:
    """``plan`` packed from ``kw`` over ``fields``; None when construct must decide.

    Mirrors :func:`_build_with_construct` exactly for what it accepts: ``fields``
    None, a dict or a construct Container (its ``_io`` and other ``_`` keys are
    never looked up); arrays a list, tuple or ListContainer of the right length.
    Values from ``fields`` that :func:`_plain` would rewrite (mappings, lists,
    tuples where an integer belongs) are left to construct.
    """
    if fields is not None and type(fields) is not dict and type(fields) is not Container:
        return None
    args: list[Any] = []
    for name, count in plan.fields:
        value = kw.get(name, _MISSING)
        from_fields = value is _MISSING
        if from_fields:
            if fields is None:
                return None
            value = fields.get(name, _MISSING)
            if value is _MISSING:
                return None
        if count is None:
            if from_fields and type(value) is not int and isinstance(value, _PLAINED):
                return None
            args.append(value)
            continue
        kind = type(value)
        if not (kind is list or kind is tuple or kind is ListContainer) or len(value) != count:
            return None
        if from_fields:
            for item in value:
                if type(item) is not int and isinstance(item, _PLAINED):
                    return None
        args.extend(value)
    try:
        return plan.packer.pack(*args)
    except Exception:  # struct.error, or whatever a value's __index__ raises
        return None


def _fast_unpack(plan: _FastPlan, data: bytes) -> Container:
    """What ``layout.parse(data)`` returns, for a layout with a fast plan and ``len(data)``
    equal to its size: a Container of the fields in order (arrays as ListContainers),
    whose ``_io`` is the consumed stream, as construct leaves it."""
    values = plan.packer.unpack(data)
    out = Container()
    stream = io.BytesIO(data)
    stream.seek(len(data))
    out._io = stream
    i = 0
    for name, count in plan.fields:
        if count is None:
            out[name] = values[i]
            i += 1
        else:
            out[name] = ListContainer(values[i : i + count])
            i += count
    return out


_FAST_PLANS: dict[str, _FastPlan] = {
    s.command: plan for s in _SPECS if (plan := _fast_plan(s.layout)) is not None
}
#: Commands whose payloads :func:`build_payload` packs with :mod:`struct` instead of construct.
FAST_BUILD_COMMANDS: frozenset[str] = frozenset(_FAST_PLANS)

_DEBUG_OUT = fast_unpacker("D")


def unpack_debug_out(payload: bytes) -> tuple[int, ...]:
    """(status0, status1, analog0..analog31) of a DebugOut payload (padding ignored)."""
    return _DEBUG_OUT.unpack_from(payload)
