"""A gamepad or joystick as the transmitter's sticks (``fcgs rc --joystick DEV``), via evdev.

Information
-----------
``python-evdev`` (PyPI ``evdev``, the ``joystick`` extra of this package) reads Linux
input devices (``/dev/input/eventN``; the user needs read access, e.g. the ``input``
group). Mapping, "mode 2" as on most R/C transmitters, for a gamepad:

=================  ===========================  ==========================
input              evdev code                   sticks
=================  ===========================  ==========================
left stick X       ``ABS_X``                    yaw (right = +)
left stick Y       ``ABS_Y``                    throttle (up = more; the
                                                stick's full travel is 0..100 %)
right stick X      ``ABS_RX`` (or ``ABS_Z``)    roll (right = +)
right stick Y      ``ABS_RY`` (or ``ABS_RZ``)   pitch (up = nose up, +)
A / south          ``BTN_SOUTH``                arm (the stick command)
B / east           ``BTN_EAST``                 disarm
Y / north          ``BTN_NORTH``                altitude hold on/off
X / west           ``BTN_WEST``                 position hold on/off
=================  ===========================  ==========================

Each axis is scaled by the device's own reported range (``absinfo`` min/max), with
its flat zone (``absinfo.flat``) around the centre read as centred. A self-centring
left stick puts the throttle at 50 % when released; the FlightCtrl's altitude hold
reads mid throttle as "hold altitude".

:func:`axis_percent` and :func:`Mapping.event` hold the arithmetic without evdev, so
they are tested without a device (this machine has no ``/dev/input``).
"""

from __future__ import annotations

import select
from dataclasses import dataclass, replace
from typing import Any, Final

from ground_station.sticks import Sticks

# evdev's event codes (linux/input-event-codes.h), so the mapping needs no evdev import
EV_KEY: Final = 0x01
EV_ABS: Final = 0x03
ABS_X: Final = 0x00
ABS_Y: Final = 0x01
ABS_Z: Final = 0x02
ABS_RX: Final = 0x03
ABS_RY: Final = 0x04
ABS_RZ: Final = 0x05
BTN_SOUTH: Final = 0x130
BTN_EAST: Final = 0x131
BTN_NORTH: Final = 0x133
BTN_WEST: Final = 0x134

AXES: Final[dict[int, str]] = {
    ABS_X: "yaw",
    ABS_Y: "throttle",
    ABS_RX: "roll",
    ABS_Z: "roll",
    ABS_RY: "pitch",
    ABS_RZ: "pitch",
}
INVERTED: Final = frozenset({"throttle", "pitch"})
"""Axes whose device value grows downwards (screen convention) but the stick's upwards."""


class JoystickError(Exception):
    """The device cannot be used (one-line message)."""


@dataclass(frozen=True)
class AxisRange:
    """An axis' reported range: ``minimum``, ``maximum``, ``flat`` (dead zone half-width)."""

    minimum: int
    maximum: int
    flat: int = 0


def axis_percent(value: int, rng: AxisRange, lo: float) -> float:
    """A raw axis value as lo..100 (lo = -100 for a stick, 0 for the throttle)."""
    span = rng.maximum - rng.minimum
    if span <= 0:
        return 0.0 if lo < 0 else 50.0
    centre = (rng.maximum + rng.minimum) / 2
    if abs(value - centre) <= rng.flat:
        value = round(centre)
    u = (value - rng.minimum) / span  # 0..1
    u = max(0.0, min(1.0, u))
    return lo + (100 - lo) * u


class Mapping:
    """Device events -> sticks and actions ("arm", "disarm")."""

    def __init__(self, ranges: dict[int, AxisRange]) -> None:
        self.ranges = ranges
        self.sticks = Sticks(throttle=50.0 if ABS_Y in ranges else 0.0)

    def event(self, ev_type: int, code: int, value: int) -> str | None:
        """Take one event; returns an action for a gesture button press."""
        if ev_type == EV_ABS and code in AXES and code in self.ranges:
            name = AXES[code]
            lo = 0.0 if name == "throttle" else -100.0
            x = axis_percent(value, self.ranges[code], lo)
            if name in INVERTED:
                x = lo + 100 - x
            self.sticks = replace(self.sticks, **{name: x})
            return None
        if ev_type == EV_KEY and value == 1:
            if code == BTN_SOUTH:
                return "arm"
            if code == BTN_EAST:
                return "disarm"
            if code == BTN_NORTH:
                self.sticks = replace(self.sticks, alt_hold=not self.sticks.alt_hold)
            elif code == BTN_WEST:
                self.sticks = replace(self.sticks, pos_hold=not self.sticks.pos_hold)
        return None


class Joystick:
    """An evdev device read without blocking; ``sticks`` is its current position."""

    def __init__(self, path: str) -> None:
        try:
            import evdev
        except ImportError:
            raise JoystickError(
                "--joystick needs python-evdev: pip install 'hexamac[joystick]' (or evdev)"
            ) from None
        try:
            self._dev: Any = evdev.InputDevice(path)
        except OSError as exc:
            raise JoystickError(f"cannot open {path}: {exc.strerror or exc}") from None
        caps = self._dev.capabilities(absinfo=True).get(EV_ABS, [])
        ranges = {
            code: AxisRange(info.min, info.max, info.flat) for code, info in caps if code in AXES
        }
        if not ranges:
            self._dev.close()
            raise JoystickError(f"{path} ({self._dev.name}) has no stick axes")
        self.name = f"{path} ({self._dev.name})"
        self.mapping = Mapping(ranges)

    @property
    def sticks(self) -> Sticks:
        return self.mapping.sticks

    def read(self) -> list[str]:
        """Take the events waiting; the gesture actions among them."""
        actions = []
        try:
            while True:
                ev = self._dev.read_one()
                if ev is None:
                    break
                a = self.mapping.event(ev.type, ev.code, ev.value)
                if a:
                    actions.append(a)
        except OSError as exc:
            raise JoystickError(f"{self.name}: {exc.strerror or exc}") from None
        return actions

    def wait(self, timeout_s: float) -> None:
        select.select([self._dev.fd], [], [], timeout_s)

    def close(self) -> None:
        self._dev.close()
