"""EEPROM unit: the settings block, CRC-protected, with validation and a non-blocking writer.

Information: the settings (layout ``protocol.messages.Settings``, version 3, the
same block the serial ``q`` / ``s`` commands carry) live at EEPROM address 0 as

====== ======================================================
offset content
====== ======================================================
0      magic ``0x48`` ('H')
1..n   the settings block, ``protocol.messages.Settings`` bytes
n+1    CRC-16/CCITT-FALSE of bytes 0..n, high byte
n+2    CRC low byte
====== ======================================================

Initialisation step 4 reads the image byte by byte through ``EEAR`` /
``EECR.EERE`` / ``EEDR``. A wrong magic, a wrong CRC, a block that does not
parse or a field outside ``SETTINGS_LIMITS`` all mean the image is not
trusted: the factory defaults are used (and written back) and a warning is
raised (log line, red LED, a hardware-error bit, three beeps).

Versions: byte 2 of the image is the block's ``version``. A version-2 block
(``protocol.messages.SettingsV2``, 36 bytes, written before the gains were settings)
with a good CRC and valid fields is migrated: its fields are kept, every gain
percentage takes 100 (the law's designed gains, what a version-2 firmware flew), a log
line says so (``settings v2 migrated to v3 ...``) and the version-3 image is written
back. A version-1 block (``protocol.messages.SettingsV1``, 23 bytes, written before
the adaptive-law settings existed) is migrated the same way: its fields are kept, the
adaptive fields and ``law`` take the build's factory values, the gains 100
(``settings v1 migrated to v3 ...``). Any other version is refused with its number in
the warning (factory defaults).

Gains: the 27 ``gain_<axis>_<term>_pct`` fields are percentages of the designed gains
of the law flying; ``firmware.main`` turns them into the law's gain table
(``firmware.law.step.gains_for``) whenever settings are applied.

The adaptive law's gamma, eps, clamps and abandonment threshold are live: the unit
reads them from a RAM table converted from the block when settings are applied
(``firmware.law.adaptive.adaptive_table``); their factory values are
:data:`ADAPTIVE_FACTORY`, and :func:`validate` adds the cross-field rules that keep the
law meaningful. The LQG law's stick scaling is compiled into
``firmware/law_constants.py``; a block is accepted only with exactly those values
(:data:`LAW_COMPILED`), so no setting claims a behaviour the firmware does not have
(docs/control.md, "Settings").

A byte write takes 3.4 ms of EEPROM time. Writing a whole block at once
would stall the 128 Hz loop for ~90 ms, so writes are queued and the main
loop starts one byte per frame when ``EEPE`` is clear (about 0.2 s per block).
Only bytes that differ are written (the EEPROM has a limited write endurance).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import crcmod.predefined

from firmware import adaptive_constants as A
from firmware import costs
from firmware import law_constants as LC
from firmware.iom1284p import EEMPE, EEPE, EERE, bv
from protocol.messages import (
    GAIN_FIELDS,
    GAIN_PCT_DEFAULT,
    SETTINGS_DEFAULTS,
    SETTINGS_LIMITS,
    MessageError,
    SettingsV1,
    SettingsV2,
    spec_for,
)

EEPROM_MAGIC = 0x48
SETTINGS_VERSION = 3
SETTINGS_LAYOUT = spec_for("s").layout
SETTINGS_SIZE = SETTINGS_LAYOUT.sizeof()
IMAGE_SIZE = 1 + SETTINGS_SIZE + 2
SETTINGS_FIELDS: tuple[str, ...] = tuple(
    sc.name for sc in SETTINGS_LAYOUT.subcons if sc.name is not None
)
V1_SIZE = SettingsV1.sizeof()
V1_IMAGE_SIZE = 1 + V1_SIZE + 2
V1_FIELDS: tuple[str, ...] = tuple(sc.name for sc in SettingsV1.subcons if sc.name is not None)
V2_SIZE = SettingsV2.sizeof()
V2_IMAGE_SIZE = 1 + V2_SIZE + 2
V2_FIELDS: tuple[str, ...] = tuple(sc.name for sc in SettingsV2.subcons if sc.name is not None)
ADAPTIVE_FIELDS: tuple[str, ...] = tuple(n for n in V2_FIELDS if n not in V1_FIELDS and n != "law")
CH_NONE = 255
"""``ch_adaptive``: no adaptation switch on the receiver."""
ADAPTIVE_FACTORY: dict[str, int] = {
    # gamma = TG / 2**TG_SHIFT / 4 (Q14 -> Q16) x FRAME_HZ / ADAPT_PERIOD (3.41 runs once
    # per ADAPT_PERIOD frames, so TG is T gamma of that period), in 1/s Q8
    "ada_gamma_q8": (A.TG * LC.FRAME_HZ * 256) // (A.ADAPT_PERIOD << (A.TG_SHIFT + 2)),
    "ada_eps_ru": A.EPS_RU,
    "ada_lambda_min_q14": A.LAMBDA_MIN_Q16 >> 2,
    "ada_lambda_max_q14": A.LAMBDA_MAX_Q16 >> 2,
    "ada_abandon_q14": A.ABANDON_Q14,
}
"""The factory adaptive settings: the design's constants (``AdaptiveParams``, generated into
``firmware/adaptive_constants.py``) in the settings' units; ``SETTINGS_DEFAULTS`` carries
them, and ``firmware.law.adaptive.adaptive_table`` turns them back into exactly those
constants (tests/test_ftc_wiring.py)."""


def _full_stick_cdeg(factor_q12: int, shift: int) -> int:
    """The law's command at full stick (Q12 rad or rad/s, ``mulsr`` as the law computes
    it) in 0.01 deg (or deg/s), rounded; pi as 355/113 (integer only, 3e-7 relative)."""
    q12 = (LC.STICK_FULL * factor_q12 + (1 << (shift - 1))) >> shift
    return (q12 * 18000 * 113 + 4096 * 355 // 2) // (4096 * 355)


LAW_COMPILED: dict[str, int] = {
    "stick_angle_cdeg": _full_stick_cdeg(LC.STICK_TO_ANGLE_Q12, LC.STICK_TO_ANGLE_Q12_SHIFT),
    "stick_yaw_rate_cdeg_s": _full_stick_cdeg(
        LC.STICK_TO_YAW_RATE_Q12, LC.STICK_TO_YAW_RATE_Q12_SHIFT
    ),
}
"""The stick scaling the law is compiled with (``firmware/law_constants.py``: full stick
commands ``ANGLE_CMD_MAX_RAD`` and ``YAW_RATE_CMD_MAX_RAD_S`` of ``firmware/design/gains.py``);
the only values a block may carry. (Before, the block
carried 25 deg and 90 deg/s that the law never read: it flew 22.91 deg and 85.94 deg/s.)"""
CONTROLLER_BASELINE = 0
CONTROLLER_ADAPTIVE = 1
CONTROLLER_ADAPTIVE_FROZEN = 2
"""Build option ``BuildOptions.adaptive_factory``: the factory adaptive settings
(baseline: ada_controller 0; adaptive: 1 with ada_enable 1; adaptive-frozen: 1 with 0)."""
LAW_HEXAMAC = 0
LAW_THESIS = 1
LAW_THESIS_PRINTED = 2
"""Settings field ``law`` and build option ``BuildOptions.law_factory``: which control law
flies (``firmware.law.laws``: 0 hexamac, 1 thesis, 2 thesis-printed)."""
FIELD_NONE = 255
"""``field`` value of an 'S' answer that names no field."""
CHANNEL_FIELDS = ("ch_roll", "ch_pitch", "ch_yaw", "ch_throttle")

_crc16 = crcmod.predefined.mkPredefinedCrcFun("crc-ccitt-false")


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF), 0..65535."""
    return _crc16(bytes(data))


class Settings:
    """The active settings: one attribute per field of ``protocol.messages.Settings``."""

    def __init__(self, values: dict[str, int]) -> None:
        for name in SETTINGS_FIELDS:
            setattr(self, name, int(values[name]))

    if TYPE_CHECKING:  # for the type checker (and mypyc): every field is an int

        def __getattr__(self, name: str) -> int: ...

    def as_dict(self) -> dict[str, int]:
        return {name: getattr(self, name) for name in SETTINGS_FIELDS}

    def to_bytes(self) -> bytes:
        return bytes(SETTINGS_LAYOUT.build(self.as_dict()))


def defaults(factory: int = CONTROLLER_BASELINE, law: int = LAW_HEXAMAC) -> Settings:
    """The factory settings (``protocol.messages.SETTINGS_DEFAULTS``), with the adaptive
    controller of the build option ``factory`` (``CONTROLLER_*``) and the control law of
    the build option ``law`` (``LAW_*``)."""
    values = dict(SETTINGS_DEFAULTS)
    values["ada_controller"] = 0 if factory == CONTROLLER_BASELINE else 1
    values["ada_enable"] = 0 if factory == CONTROLLER_ADAPTIVE_FROZEN else 1
    values["law"] = law
    return Settings(values)


def validate(values: dict[str, int]) -> tuple[int, str]:
    """Check a settings block: ``(FIELD_NONE, "")`` if acceptable, else ``(field index, reason)``.

    The reason is short ASCII (it travels in the 24-character 'S' answer).
    """
    for k, name in enumerate(SETTINGS_FIELDS):
        lo, hi = SETTINGS_LIMITS[name]
        v = values[name]
        if not lo <= v <= hi:
            return k, f"out of range {lo}..{hi}"
    used = [values[n] for n in CHANNEL_FIELDS]
    for name in CHANNEL_FIELDS:
        if used.count(values[name]) > 1:
            return SETTINGS_FIELDS.index(name), "channel used twice"
    if values["motor_idle_setpoint"] >= values["motor_max_setpoint"]:
        return SETTINGS_FIELDS.index("motor_idle_setpoint"), "idle not below max"
    ch = values["ch_adaptive"]
    if ch != CH_NONE and ch > 15:
        return SETTINGS_FIELDS.index("ch_adaptive"), "channel 0..15 or 255"
    if ch != CH_NONE and ch in used:
        return SETTINGS_FIELDS.index("ch_adaptive"), "channel used twice"
    rule = _adaptive_rule(values)
    if rule is not None:
        return SETTINGS_FIELDS.index(rule[0]), rule[1]
    for name, v in LAW_COMPILED.items():
        if values[name] != v:
            return SETTINGS_FIELDS.index(name), f"fixed by build: {v}"
    return FIELD_NONE, ""


def _adaptive_rule(values: dict[str, int]) -> tuple[str, str] | None:
    """The adaptive settings' cross-field rules (each field is within its limits already):
    ``(field, reason)`` of the first one broken, else None.

    * ``ada_lambda_min_q14 < ada_lambda_max_q14``: equal clamps (both 1, the only equal
      pair the limits leave) would hold every estimate at 1, adaptation in name only;
    * ``ada_abandon_q14 > ada_lambda_min_q14``: an estimate never goes below the lower
      clamp, so with the threshold at or below it no rotor could ever be abandoned and a
      lost rotor would keep its column of 3.42, scaled by 1 / lambda_min;
    * ``ada_abandon_q14 < ada_lambda_max_q14``: at or above the upper clamp every rotor
      would always be abandoned (singular mixer). (The limits already keep the reset
      value 1 inside the clamps.)
    """
    lo, hi, ab = (
        values["ada_lambda_min_q14"],
        values["ada_lambda_max_q14"],
        values["ada_abandon_q14"],
    )
    if lo >= hi:
        return "ada_lambda_min_q14", "lambda min not below max"
    if ab <= lo:
        return "ada_abandon_q14", "abandon not above min"
    if ab >= hi:
        return "ada_abandon_q14", "abandon not below max"
    return None


def parse_block(data: bytes) -> dict[str, int]:
    """Fields of a settings block image; ``MessageError`` if it does not parse."""
    if len(data) < SETTINGS_SIZE:
        raise MessageError(f"settings block needs {SETTINGS_SIZE} bytes, got {len(data)}")
    try:
        c = SETTINGS_LAYOUT.parse(bytes(data[:SETTINGS_SIZE]))
    except Exception as exc:  # construct raises several kinds
        raise MessageError(f"settings block does not parse: {exc}") from exc
    return {name: int(c[name]) for name in SETTINGS_FIELDS}


def make_image(settings: Settings) -> bytes:
    """The EEPROM image of ``settings``: magic, block, CRC (big endian)."""
    body = bytes([EEPROM_MAGIC]) + settings.to_bytes()
    c = crc16(body)
    return body + bytes([c >> 8, c & 0xFF])


class Eeprom:
    """Reads the image at boot; queues and performs non-blocking writes."""

    def __init__(self, mcu: Any) -> None:
        self.mcu = mcu
        self.queue: list[tuple[int, int]] = []
        """Pending (address, byte) writes."""
        self.writes: int = 0
        """Bytes written since boot."""
        self.write_done_pending: bool = False

    def read_byte(self, addr: int) -> int:
        """One EEPROM byte (blocks while a write is in progress, as on the chip)."""
        m = self.mcu
        m.EEAR = addr
        m.EECR = bv(EERE)
        return m.EEDR

    def busy(self) -> bool:
        return (self.mcu.EECR & bv(EEPE)) != 0

    def load(
        self, factory: int = CONTROLLER_BASELINE, law: int = LAW_HEXAMAC
    ) -> tuple[Settings, str, str, int]:
        """Initialisation step 4: ``(settings, problem, migrated, cycles)``.

        ``problem`` is "" when the image is good (factory defaults of ``factory`` and
        ``law`` and the reason otherwise); ``migrated`` is "" or the log line of a version-1
        or version-2 block
        migrated to version 3 (the caller logs it and writes the new image back).
        """
        raw = bytes(self.read_byte(a) for a in range(IMAGE_SIZE))
        cycles = IMAGE_SIZE * (costs.COST_EEPROM_READ_BYTE + costs.COST_CRC_BYTE)
        if raw[0] != EEPROM_MAGIC:
            return defaults(factory, law), "no settings (blank or foreign EEPROM)", "", cycles
        version = raw[2]
        if version == 1:
            return self._migrate_v1(raw[:V1_IMAGE_SIZE], factory, law, cycles)
        if version == 2:
            return self._migrate_v2(raw[:V2_IMAGE_SIZE], factory, law, cycles)
        if version != SETTINGS_VERSION:
            return defaults(factory, law), f"settings version {version} unknown", "", cycles
        stored = (raw[-2] << 8) | raw[-1]
        if crc16(raw[:-2]) != stored:
            return defaults(factory, law), "settings CRC mismatch", "", cycles
        try:
            values = parse_block(raw[1:-2])
        except MessageError:
            return defaults(factory, law), "settings do not parse", "", cycles
        field, reason = validate(values)
        if field != FIELD_NONE:
            return defaults(factory, law), f"settings invalid: {reason}", "", cycles
        return Settings(values), "", "", cycles

    def _migrate_v1(
        self, raw: bytes, factory: int, law: int, cycles: int
    ) -> tuple[Settings, str, str, int]:
        """A version-1 image: its fields plus the factory adaptive fields and law (version
        1's ``reserved`` byte is not kept), or refused."""
        stored = (raw[-2] << 8) | raw[-1]
        if crc16(raw[:-2]) != stored:
            return defaults(factory, law), "settings (version 1) CRC mismatch", "", cycles
        try:
            c = SettingsV1.parse(bytes(raw[1:-2]))
        except Exception:  # construct raises several kinds
            return defaults(factory, law), "settings (version 1) do not parse", "", cycles
        values = defaults(factory, law).as_dict()
        for name in V1_FIELDS:
            # version 1 carried the stick scaling without the law reading it: the
            # migrated block gets the law's values (LAW_COMPILED), not the unread ones;
            # its "reserved" byte is not kept (the law setting takes the factory value)
            if name not in ("version", "reserved") and name not in LAW_COMPILED:
                values[name] = int(c[name])
        field, reason = validate(values)
        if field != FIELD_NONE:
            return defaults(factory, law), f"settings (version 1) invalid: {reason}", "", cycles
        s = Settings(values)
        line = (
            "settings v1 migrated to v3 (adaptive fields and stick scaling: the build's values, "
            f"controller {s.ada_controller} enable {s.ada_enable}; gains 100 %); writing EEPROM"
        )
        return s, "", line, cycles

    def _migrate_v2(
        self, raw: bytes, factory: int, law: int, cycles: int
    ) -> tuple[Settings, str, str, int]:
        """A version-2 image: its fields, every gain percentage 100 (the designed gains a
        version-2 firmware flew), or refused."""
        stored = (raw[-2] << 8) | raw[-1]
        if crc16(raw[:-2]) != stored:
            return defaults(factory, law), "settings (version 2) CRC mismatch", "", cycles
        try:
            c = SettingsV2.parse(bytes(raw[1:-2]))
        except Exception:  # construct raises several kinds
            return defaults(factory, law), "settings (version 2) do not parse", "", cycles
        values = {name: int(c[name]) for name in V2_FIELDS}
        values["version"] = SETTINGS_VERSION
        for name in GAIN_FIELDS:
            values[name] = GAIN_PCT_DEFAULT
        field, reason = validate(values)
        if field != FIELD_NONE:
            return defaults(factory, law), f"settings (version 2) invalid: {reason}", "", cycles
        line = "settings v2 migrated to v3 (every gain 100 % of the law's design); writing EEPROM"
        return Settings(values), "", line, cycles

    def store(self, settings: Settings) -> None:
        """Queue the image of ``settings`` (replacing any queued image).

        Bytes equal to what the EEPROM holds are skipped when their turn comes
        (the EEPROM cannot be read while a write is in progress).
        """
        self.queue = list(enumerate(make_image(settings)))
        self.write_done_pending = True

    def service(self) -> tuple[int, bool]:
        """Main loop: start the next queued byte write if the EEPROM is idle.

        Returns ``(cycles, finished)``; ``finished`` is True once, when the last
        queued byte has been written.
        """
        if not self.write_done_pending:
            return 0, False
        if self.busy():
            return costs.COST_CHECK, False
        cycles = costs.COST_CHECK
        while self.queue and self.read_byte(self.queue[0][0]) == self.queue[0][1]:
            self.queue.pop(0)
            cycles += costs.COST_EEPROM_READ_BYTE
        if not self.queue:
            self.write_done_pending = False
            return cycles, True
        addr, byte = self.queue.pop(0)
        m = self.mcu
        m.EEAR = addr
        m.EEDR = byte
        m.EECR = bv(EEMPE)
        m.EECR = bv(EEPE)  # within 4 cycles of EEMPE (see docs/emulator.md)
        self.writes += 1
        return cycles + costs.COST_EEPROM_WRITE_BYTE, False
