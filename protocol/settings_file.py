"""The settings block as a text file (TOML), shared by ``fcgs params`` and ``fcemu --params``.

Information: the FlightCtrl's settings (``protocol.messages.Settings``, version 3, the
block the serial ``q`` / ``s`` commands carry and the EEPROM holds) written one field
per line, ``name = value``, integers only, in the layout's order, each with a comment
saying what it means (:data:`FIELD_MEANINGS`, from the layout's docstring)::

    # Hexamac FlightCtrl settings block, version 3 ...
    index = 0  # settings block (0: the active block)
    version = 3  # layout version of the block
    rc_receiver = 1  # R/C receiver: 0 PPM, 1 S.Bus
    ...

A file may give any subset of the fields: the others keep the values of the block it
is applied to (the FlightCtrl's current block for ``fcgs params load``, the factory
settings for ``fcemu run --params`` / ``fcemu fly --params``). Every problem is a
:class:`SettingsFileError` with a one-line message naming the file and the field.

This module knows the wire format only (``SETTINGS_LIMITS``, the fields' sizes); the
FlightCtrl's own checks (channels used twice, idle below max, the values fixed by its
build) are its business: ``fcgs`` learns them from the 'S' answer, the emulator from
``firmware.eeprom.validate``.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

from protocol.messages import GAIN_FIELDS, LAW_GAINS, SETTINGS_LIMITS, spec_for

__all__ = [
    "FIELDS",
    "FIELD_MEANINGS",
    "SettingsFileError",
    "check_limits",
    "check_names",
    "format_line",
    "format_settings_file",
    "parse_assignment",
    "read_settings_file",
    "wire_range",
]

_LAYOUT = spec_for("s").layout
FIELDS: tuple[str, ...] = tuple(sc.name for sc in _LAYOUT.subcons if sc.name is not None)
"""The fields of the settings block, in layout order."""

_WIRE: dict[str, tuple[str, int, int]] = {}
for _sc in _LAYOUT.subcons:
    _size = _sc.sizeof()
    _WIRE[_sc.name] = (f"u{8 * _size}", 0, (1 << (8 * _size)) - 1)  # every field is unsigned

_COMPILED = "fixed by the build: only its value is accepted"
_GAIN_AXES = {
    "roll": "roll",
    "pitch": "pitch",
    "yaw": "yaw",
    "east": "position-hold east (roll)",
    "north": "position-hold north (pitch)",
    "alt": "altitude",
}
_GAIN_TERMS = {
    "acc": "angular-acceleration",
    "rate": "rate",
    "angle": "angle",
    "int": "integral",
    "vel": "speed",
    "pos": "position",
}
FIELD_MEANINGS: dict[str, str] = {
    "index": "settings block (0: the active block)",
    "version": "layout version of the block",
    "rc_receiver": "R/C receiver: 0 PPM, 1 S.Bus",
    "ch_roll": "receiver channel (0-based) of roll",
    "ch_pitch": "receiver channel (0-based) of pitch",
    "ch_yaw": "receiver channel (0-based) of yaw",
    "ch_throttle": "receiver channel (0-based) of throttle",
    "ch_alt_hold": "receiver channel (0-based) of the altitude-hold switch",
    "ch_pos_hold": "receiver channel (0-based) of the position-hold switch",
    "motor_idle_setpoint": "BL-Ctrl setpoint while running, idle (0..255)",
    "motor_max_setpoint": "BL-Ctrl setpoint while running, maximum (0..255)",
    "failsafe_timeout_ms": "R/C silence before the failsafe, ms",
    "failsafe_throttle": "throttle (0..1000) the failsafe descends with",
    "low_battery_mv_per_cell": "low-battery warning threshold, mV per cell",
    "stick_angle_cdeg": f"tilt at full roll/pitch stick, 0.01 deg ({_COMPILED})",
    "stick_yaw_rate_cdeg_s": f"yaw rate at full yaw stick, 0.01 deg/s ({_COMPILED})",
    "debug_checksum": "debug frame checksum: 0 mk (1 crc16 reserved for later)",
    "law": "control law: 0 hexamac, 1 thesis (tables 6.1/6.2, k_rdot 0), 2 thesis-printed",
    "ada_controller": "0 baseline mixer, 1 the adaptive law's mixer (3.42) flies",
    "ada_enable": "adaptation at power-up: 1 on, 0 frozen (estimates held)",
    "ch_adaptive": "receiver channel of the adaptation switch (255 none)",
    "ada_gamma_q8": f"adaptation gain gamma, 1/s Q8 ({_COMPILED})",
    "ada_eps_ru": f"eps of 3.10, units of 32 (rad/s)^2 ({_COMPILED})",
    "ada_lambda_min_q14": f"lower clamp of lambda_hat, Q14 ({_COMPILED})",
    "ada_lambda_max_q14": f"upper clamp of lambda_hat, Q14 ({_COMPILED})",
    "ada_abandon_q14": f"abandonment threshold, Q14 ({_COMPILED})",
    **{
        name: f"{_GAIN_AXES[axis]} {_GAIN_TERMS[term]} gain, % of the law's designed K_{axis.upper()}_"
        f"{term.upper()} (0..200)"
        for name, (axis, term) in zip(GAIN_FIELDS, LAW_GAINS, strict=True)
    },
}
"""What each field means, with its unit (from ``protocol.messages.Settings``' docstring)."""

_INTEGER = re.compile(r"[+-]?[0-9]+\Z")


class SettingsFileError(ValueError):
    """A settings file, name or value that cannot be used: a one-line message."""


def wire_range(name: str) -> tuple[str, int, int]:
    """``(type, lo, hi)`` of a field as it travels: ``("u8", 0, 255)`` or ``("u16", 0, 65535)``."""
    return _WIRE[name]


def check_names(names: Iterable[str], where: str = "") -> None:
    """:class:`SettingsFileError` for the first name that is not a field, listing the valid ones."""
    for name in names:
        if name not in _WIRE:
            prefix = f"{where}: " if where else ""
            raise SettingsFileError(f"{prefix}unknown setting {name!r}; valid: {', '.join(FIELDS)}")


def parse_assignment(text: str) -> tuple[str, int]:
    """``"NAME=VALUE"`` (decimal integer) -> ``(name, value)``; the value must fit the field."""
    name, sep, value = text.partition("=")
    name, value = name.strip(), value.strip()
    if not sep or not name:
        raise SettingsFileError(f"expected NAME=VALUE, got {text!r}")
    check_names([name])
    if not _INTEGER.match(value):
        raise SettingsFileError(f"{name}: expected an integer, got {value!r}")
    return name, int(value)


def check_limits(values: Mapping[str, int], where: str = "") -> None:
    """:class:`SettingsFileError` for the first field outside ``SETTINGS_LIMITS``
    (the FlightCtrl's reason text: ``out of range LO..HI``)."""
    prefix = f"{where}: " if where else ""
    for name in FIELDS:
        if name in values:
            lo, hi = SETTINGS_LIMITS[name]
            if not lo <= values[name] <= hi:
                raise SettingsFileError(f"{prefix}{name} = {values[name]}: out of range {lo}..{hi}")


def read_settings_file(path: str | Path, *, limits: bool = True) -> dict[str, int]:
    """The fields a settings file gives (a subset of :data:`FIELDS`), in layout order.

    Refused (:class:`SettingsFileError`, one line naming ``path``): a file that cannot be
    read or is not TOML, a table or any value that is not an integer, an unknown name
    (the valid ones listed) and, with ``limits``, a value that does not fit its field on
    the wire or lies outside ``SETTINGS_LIMITS``. The emulator passes ``limits=False``
    and lets ``firmware.eeprom.validate`` refuse with the FlightCtrl's own reason.
    """
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except OSError as exc:
        raise SettingsFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SettingsFileError(f"{path}: not a settings file (TOML): {exc}") from None
    except UnicodeDecodeError:
        raise SettingsFileError(f"{path}: not a settings file (not UTF-8 text)") from None
    check_names(doc, str(path))
    values: dict[str, int] = {}
    for name in FIELDS:
        if name not in doc:
            continue
        v = doc[name]
        if type(v) is not int:  # bool is an int subclass: refused too
            raise SettingsFileError(f"{path}: {name}: expected an integer, got {v!r}")
        kind, lo, hi = wire_range(name)
        if limits and not lo <= v <= hi:
            limit = SETTINGS_LIMITS[name]
            raise SettingsFileError(
                f"{path}: {name} = {v}: out of range {limit[0]}..{limit[1]}"
                f" (does not fit the field, {kind})"
            )
        values[name] = v
    if not values:
        raise SettingsFileError(f"{path}: no settings in it (expected NAME = VALUE lines)")
    if limits:
        check_limits(values, str(path))
    return values


def format_line(name: str, value: int) -> str:
    """``name = value  # meaning`` (a line of the file, and of ``fcgs params get``)."""
    return f"{name} = {value}  # {FIELD_MEANINGS[name]}"


def format_settings_file(values: Mapping[str, int], header: Sequence[str] = ()) -> str:
    """The file text of ``values`` (the fields it holds, in layout order), after the
    ``header`` lines as comments."""
    lines = [f"# {h}" if h else "#" for h in header]
    lines += [format_line(name, values[name]) for name in FIELDS if name in values]
    return "\n".join(lines) + "\n"
