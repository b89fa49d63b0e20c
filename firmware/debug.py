"""The DebugOut stream: 32 labelled int16 values and two status bytes.

Information: MikroKopter tools show DebugOut channels by label (``a`` /
``A``), so each label carries its unit. Values saturate to int16.
``status[0]`` is the mode (``firmware.modes``: 0 inhibited, 1 starting,
2 running, 3 stopping, 4 calibrating); ``status[1]`` holds the flags below.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from firmware.cint import sat16

if TYPE_CHECKING:
    from firmware.modes import Modes

LABELS: tuple[str, ...] = (
    "Roll cdeg",  # 0  attitude estimate (law), 0.01 deg
    "Pitch cdeg",  # 1
    "Yaw cdeg",  # 2
    "RollRate ddeg/s",  # 3  rate estimate (law), 0.1 deg/s
    "PitchRate ddeg/s",  # 4
    "YawRate ddeg/s",  # 5
    "GyroRoll adc12",  # 6  ring sum minus neutral, ADC counts x 12
    "GyroPitch adc12",  # 7
    "GyroYaw adc12",  # 8
    "AccX adc12",  # 9
    "AccY adc12",  # 10
    "AccZ adc12",  # 11
    "Altitude mm",  # 12 altitude estimate (law), mm up
    "Pressure adc12",  # 13 pressure ring sum, ADC counts x 12
    "StickRoll",  # 14 -1000..1000
    "StickPitch",  # 15
    "StickYaw",  # 16
    "Throttle",  # 17 0..1000 (after failsafe)
    "Motor1",  # 18 BL-Ctrl setpoints 0..255
    "Motor2",  # 19
    "Motor3",  # 20
    "Motor4",  # 21
    "Motor5",  # 22
    "Motor6",  # 23
    "Battery mV",  # 24
    "Current dA",  # 25 sum of the six BL-Ctrl currents, 0.1 A
    "Loop us",  # 26 last main loop, tick to end, microseconds
    "LoopMax us",  # 27 worst main loop since boot, microseconds
    "Overruns",  # 28 main loops that missed their 128 Hz tick
    "IsrLoad permil",  # 29 handler cycles in the last frame, per mille of the frame
    "SerialErrors",  # 30 USART0 frames/bytes dropped, answers dropped (all reasons)
    "TwiErrors",  # 31 BL-Ctrl no-answers plus TWI bus errors
)
assert len(LABELS) == 32 and all(len(s) <= 16 for s in LABELS)

FLAG_IN_AIR = 0x01
FLAG_FAILSAFE = 0x02
FLAG_RC_LOST = 0x04
FLAG_LOW_BATTERY = 0x08
FLAG_MOTOR_MISSING = 0x10
FLAG_EEPROM_DEFAULTS = 0x20
FLAG_LAW_LINKED = 0x40
FLAG_PRESSURE_RANGE = 0x80
"""Pressure range not found at initialisation."""


def saturate_all(values: list[int]) -> list[int]:
    """Each value as int16 (saturated)."""
    return [sat16(v) for v in values]


def label(index: int) -> str:
    """Label of channel ``index`` (0..31)."""
    return LABELS[index]


def status_bytes(
    modes: Modes, motor_missing: int, eeprom_defaults: bool, law_linked: bool, pressure_ok: bool
) -> list[int]:
    """``[mode, flags]``: the mode and the ``FLAG_*`` bits.

    ``motor_missing``: bit i set = BL-Ctrl i+1 did not answer in the last round.
    """
    m = modes
    flags = 0
    if m.in_air:
        flags |= FLAG_IN_AIR
    if m.failsafe:
        flags |= FLAG_FAILSAFE
    if m.rc_lost:
        flags |= FLAG_RC_LOST
    if m.low_battery:
        flags |= FLAG_LOW_BATTERY
    if motor_missing:
        flags |= FLAG_MOTOR_MISSING
    if eeprom_defaults:
        flags |= FLAG_EEPROM_DEFAULTS
    if law_linked:
        flags |= FLAG_LAW_LINKED
    if not pressure_ok:
        flags |= FLAG_PRESSURE_RANGE
    return [m.mode, flags]
