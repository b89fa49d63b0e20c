"""Stick positions as a pilot sets them, stick scripts, and their S.Bus frames.

Information
-----------
A :class:`Sticks` is what the pilot's hands hold: roll, pitch, yaw in percent of full
deflection (-100..100; positive = roll right, nose up, yaw right), throttle in percent
(0..100), the two switches (altitude hold, position hold) and whether the radio link
is on. :func:`frame` turns it into the S.Bus frame a receiver would put on the
FlightCtrl's USART1 (``protocol/sbus.py``), on the channels of the factory settings
(:data:`CHANNELS`: roll 0, pitch 1, throttle 2, yaw 3, altitude hold 4, position hold
5); the other ten channels sit at the bottom (1000 us), like a switch that is off.
Stick units are the firmware's (-1000..1000): 1 % = 10 units = 8 counts = 5 us.

Arming is a stick command on this FlightCtrl (``firmware/modes.py``): throttle at the
bottom and yaw full left held for 1 s starts the motors, yaw full right stops them on
the ground. A stick script writes the gesture out (see ``docs/ground_station.md``,
"fcgs rc"); the keyboard UI has a key for each.

A stick script (:func:`load_script`) is a list of points in time order, each setting
only the fields it names; between points the sticks hold (or, with ``ramp``, move
linearly to the next point). Two forms:

TOML (``.toml``)::

    ramp = false            # optional
    [[point]]
    t = 0.0                 # seconds from the start of the script
    throttle = 0
    [[point]]
    t = 2.0
    yaw = -100              # arm: throttle bottom, yaw full left ...
    [[point]]
    t = 3.5
    yaw = 0                 # ... for 1.5 s
    alt_hold = true

CSV (``.csv``): a header naming ``t`` and any of the fields, one row per point; an
empty cell leaves that field as it was::

    t,throttle,yaw,alt_hold
    0,0,,
    2.0,,-100,
    3.5,,0,1

Fields: ``roll``, ``pitch``, ``yaw`` (-100..100), ``throttle`` (0..100), ``alt_hold``,
``pos_hold``, ``lost`` (true/false or 1/0; ``lost`` = the transmitter is off: no
frames are sent, so the emulated receiver loses the link and the FlightCtrl goes into
its failsafe). A bad file is refused with one line naming the file, the point (or CSV
line) and the problem.
"""

from __future__ import annotations

import csv
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Final

from protocol import sbus
from protocol.messages import SETTINGS_DEFAULTS

CHANNELS: Final[dict[str, int]] = {
    "roll": SETTINGS_DEFAULTS["ch_roll"],
    "pitch": SETTINGS_DEFAULTS["ch_pitch"],
    "throttle": SETTINGS_DEFAULTS["ch_throttle"],
    "yaw": SETTINGS_DEFAULTS["ch_yaw"],
    "alt_hold": SETTINGS_DEFAULTS["ch_alt_hold"],
    "pos_hold": SETTINGS_DEFAULTS["ch_pos_hold"],
}
"""Receiver channel (0-based) of each function: the FlightCtrl's factory settings."""
STICK_FIELDS: Final = ("roll", "pitch", "yaw")
SWITCH_FIELDS: Final = ("alt_hold", "pos_hold", "lost")
FIELDS: Final = ("throttle", *STICK_FIELDS, *SWITCH_FIELDS)
MAX_SCRIPT_S: Final = 24 * 3600.0
"""Longest script accepted, s (a day: anything longer is a typo)."""


class ScriptError(ValueError):
    """A stick script that cannot be used (one-line message)."""


@dataclass(frozen=True)
class Sticks:
    """The pilot's inputs: percent of deflection, switches, link."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.0
    alt_hold: bool = False
    pos_hold: bool = False
    lost: bool = False

    def clipped(self) -> Sticks:
        """The same inputs held to their travel (sticks -100..100, throttle 0..100)."""

        def c(x: float, lo: float) -> float:
            return max(lo, min(100.0, x))

        return replace(
            self,
            roll=c(self.roll, -100),
            pitch=c(self.pitch, -100),
            yaw=c(self.yaw, -100),
            throttle=c(self.throttle, 0),
        )

    def stick_units(self) -> dict[str, int]:
        """Each function's channel value in the firmware's stick units (-1000..1000)."""
        s = self.clipped()
        return {
            "roll": round(s.roll * 10),
            "pitch": round(s.pitch * 10),
            "yaw": round(s.yaw * 10),
            "throttle": round(s.throttle * 20) - 1000,
            "alt_hold": 1000 if s.alt_hold else -1000,
            "pos_hold": 1000 if s.pos_hold else -1000,
        }


def frame(sticks: Sticks) -> bytes:
    """The S.Bus frame (25 bytes) of these sticks; the link flag is not in it (a lost
    link sends no frames)."""
    counts = [sbus.COUNT_MIN_STICK] * sbus.CHANNELS
    for name, value in sticks.stick_units().items():
        counts[CHANNELS[name]] = sbus.stick_to_count(value)
    return sbus.encode(counts)


@dataclass(frozen=True)
class StickScript:
    """Points ``(t_s, Sticks)`` in time order (each the full state from then on)."""

    points: tuple[tuple[float, Sticks], ...]
    ramp: bool = False

    @property
    def duration_s(self) -> float:
        return self.points[-1][0] if self.points else 0.0

    def at(self, t_s: float) -> Sticks:
        """The sticks at ``t_s`` seconds (before the first point: the rest position)."""
        pts = self.points
        if not pts or t_s < pts[0][0]:
            return Sticks()
        k = 0
        while k + 1 < len(pts) and pts[k + 1][0] <= t_s:
            k += 1
        t0, a = pts[k]
        if not self.ramp or k + 1 == len(pts):
            return a
        t1, b = pts[k + 1]
        f = (t_s - t0) / (t1 - t0) if t1 > t0 else 1.0

        def mix(x: float, y: float) -> float:
            return x + (y - x) * f

        return replace(
            a,
            roll=mix(a.roll, b.roll),
            pitch=mix(a.pitch, b.pitch),
            yaw=mix(a.yaw, b.yaw),
            throttle=mix(a.throttle, b.throttle),
        )


def _number(where: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScriptError(f"{where}: {name} must be a number, not {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ScriptError(f"{where}: {name} must be finite, not {value!r}")
    return x


def _switch(where: str, name: str, value: Any) -> bool:
    if isinstance(value, bool):
        return value
    if value in (0, 1):
        return bool(value)
    raise ScriptError(f"{where}: {name} must be true/false (or 1/0), not {value!r}")


def _apply(where: str, state: Sticks, values: Mapping[str, Any]) -> Sticks:
    changes: dict[str, Any] = {}
    for name, value in values.items():
        if name == "t":
            continue
        if name not in FIELDS:
            raise ScriptError(f"{where}: unknown field {name!r} (fields: t, {', '.join(FIELDS)})")
        if name in SWITCH_FIELDS:
            changes[name] = _switch(where, name, value)
            continue
        x = _number(where, name, value)
        lo = 0.0 if name == "throttle" else -100.0
        if not lo <= x <= 100.0:
            raise ScriptError(f"{where}: {name} {value} outside {lo:g}..100")
        changes[name] = x
    return replace(state, **changes)


def build_script(
    rows: list[tuple[str, Mapping[str, Any]]], ramp: bool = False, name: str = "script"
) -> StickScript:
    """A script from ``(where, {field: value})`` rows (``where`` names a row in errors)."""
    if not rows:
        raise ScriptError(f"{name}: no points")
    state = Sticks()
    points: list[tuple[float, Sticks]] = []
    last = -math.inf
    for where, values in rows:
        if "t" not in values:
            raise ScriptError(f"{where}: no time t")
        t = _number(where, "t", values["t"])
        if not 0.0 <= t <= MAX_SCRIPT_S:
            raise ScriptError(f"{where}: t {values['t']} outside 0..{MAX_SCRIPT_S:g} s")
        if t < last:
            raise ScriptError(f"{where}: t {values['t']} is before the previous point's {last:g}")
        last = t
        state = _apply(where, state, values)
        points.append((t, state))
    return StickScript(tuple(points), ramp)


def load_script(path: str | Path, ramp: bool | None = None) -> StickScript:
    """Read a ``.toml`` or ``.csv`` stick script; :class:`ScriptError` (one line) if bad.

    ``ramp``: overrides the file's ``ramp`` (TOML) when given.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScriptError(f"cannot read {p}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ScriptError(f"{p}: not a text file (UTF-8)") from None
    suffix = p.suffix.lower()
    if suffix == ".toml":
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ScriptError(f"{p}: not valid TOML: {exc}") from None
        unknown = set(doc) - {"ramp", "point"}
        if unknown:
            raise ScriptError(f"{p}: unknown key {sorted(unknown)[0]!r} (keys: ramp, [[point]])")
        pts = doc.get("point", [])
        if not isinstance(pts, list) or not all(isinstance(x, dict) for x in pts):
            raise ScriptError(f"{p}: 'point' must be an array of tables ([[point]])")
        file_ramp = _switch(str(p), "ramp", doc.get("ramp", False))
        rows = [(f"{p}: point {k + 1}", x) for k, x in enumerate(pts)]
        return build_script(rows, file_ramp if ramp is None else ramp, str(p))
    if suffix == ".csv":
        lines = [ln for ln in text.splitlines()]
        reader = csv.reader(lines)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise ScriptError(f"{p}: empty") from None
        if "t" not in header:
            raise ScriptError(f"{p}:1: the header must name a column t (and any of {FIELDS})")
        for h in header:
            if h not in ("t", *FIELDS):
                raise ScriptError(f"{p}:1: unknown column {h!r} (columns: t, {', '.join(FIELDS)})")
        rows = []
        for lineno, cells in enumerate(reader, start=2):
            if not cells or all(not c.strip() for c in cells):
                continue
            if len(cells) != len(header):
                raise ScriptError(f"{p}:{lineno}: {len(cells)} cells, the header has {len(header)}")
            values: dict[str, Any] = {}
            for h, c in zip(header, cells, strict=True):
                c = c.strip()
                if not c:
                    continue
                if h in SWITCH_FIELDS and c.lower() in ("true", "false"):
                    values[h] = c.lower() == "true"
                    continue
                try:
                    values[h] = int(c) if c.lstrip("+-").isdigit() else float(c)
                except ValueError:
                    raise ScriptError(f"{p}:{lineno}: {h} {c!r} is not a number") from None
            rows.append((f"{p}:{lineno}", values))
        return build_script(rows, bool(ramp), str(p))
    raise ScriptError(f"{p}: a stick script is .toml or .csv, not {suffix or 'no extension'!r}")


def field_names() -> tuple[str, ...]:
    """The fields of :class:`Sticks` (for the docs and tests)."""
    return tuple(f.name for f in fields(Sticks))
