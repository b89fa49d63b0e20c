"""The scripted pilot: an R/C stick timeline that arms, takes off, holds, manoeuvres, lands.

Information: the FlightCtrl is flown the way a MikroKopter pilot flies it, with
stick commands held for a second (``docs/firmware.md``, ``firmware/modes.py``):

* arm ("start motors"): throttle at the bottom, yaw full left, held;
* disarm ("stop motors"): throttle at the bottom, yaw full right, held, on the
  ground only (the firmware's in-air heuristic must have declared it landed);
* the altitude-hold and position-hold switches are two more channels.

A :class:`PilotTimeline` is a list of :class:`Keyframe` s, each giving the
sticks from its time on; a keyframe with ``ramp=True`` is reached by a linear
ramp from the previous keyframe instead of a step. Stick units are those the
firmware's R/C unit produces (``firmware/rc.py``): roll, pitch and yaw
-1000..1000 (positive = roll right, nose up, yaw right), throttle 0..1000,
switches off / on. Times are seconds of emulated time since reset.

:meth:`PilotTimeline.channels_at` turns the sticks into the 16 receiver channel
values (stick units, -1000..1000, throttle 0..1000 sent as -1000..1000) on the
channels the settings assign; the rig's receiver model carries them to the
firmware. The emulator may not import the firmware, so the stick-command
thresholds used here (:data:`ARM_HOLD_S`) are checked against
``firmware/modes.py`` by ``tests/test_fly_pilot.py``.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import TypedDict, Unpack

from protocol.messages import SETTINGS_DEFAULTS

STICK_FULL = 1000
"""Full deflection, stick units (the firmware's ``rc.STICK_MAX``)."""
THROTTLE_FULL = 1000
"""Full throttle, throttle units 0..1000."""
SWITCH_ON = STICK_FULL
"""Channel value of a switch that is on."""
SWITCH_OFF = -STICK_FULL
"""Channel value of a switch that is off."""
N_CHANNELS = 16
"""Receiver channels (S.Bus carries 16)."""
ARM_HOLD_S = 1.5
"""How long the pilot holds a stick command, s: the firmware needs 1.0 s
(``modes.STICK_HOLD_MS``); the margin covers the R/C frame period."""
SPIN_UP_S = 1.0
"""Wait after arming before raising the throttle, s (``modes.STARTING_MS`` is 0.5 s)."""


@dataclass(frozen=True)
class Sticks:
    """One set of pilot inputs (stick units; throttle 0..1000; switches as bools)."""

    roll: int = 0
    pitch: int = 0
    yaw: int = 0
    throttle: int = 0
    alt_hold: bool = False
    pos_hold: bool = False

    def __post_init__(self) -> None:
        for name in ("roll", "pitch", "yaw"):
            v = getattr(self, name)
            if not -STICK_FULL <= v <= STICK_FULL:
                raise ValueError(f"stick {name} = {v} outside -{STICK_FULL}..{STICK_FULL}")
        if not 0 <= self.throttle <= THROTTLE_FULL:
            raise ValueError(f"throttle {self.throttle} outside 0..{THROTTLE_FULL}")


@dataclass(frozen=True)
class Keyframe:
    """Sticks in force from ``t_s`` (s since reset); ``ramp``: reached linearly from the previous."""

    t_s: float
    sticks: Sticks
    ramp: bool = False
    label: str = ""


class PilotTimeline:
    """A piecewise constant / linear stick timeline (see the module docstring)."""

    def __init__(self, keyframes: Sequence[Keyframe]) -> None:
        if not keyframes:
            raise ValueError("a pilot timeline needs at least one keyframe")
        times = [k.t_s for k in keyframes]
        if any(b < a for a, b in zip(times, times[1:], strict=False)):
            raise ValueError("pilot keyframes must be in time order")
        self.keyframes: tuple[Keyframe, ...] = tuple(keyframes)
        self._times = times

    def sticks_at(self, t_s: float) -> Sticks:
        """The sticks at ``t_s`` seconds (before the first keyframe: its sticks)."""
        i = bisect.bisect_right(self._times, t_s) - 1
        if i < 0:
            return self.keyframes[0].sticks
        k = self.keyframes[i]
        if i + 1 < len(self.keyframes) and self.keyframes[i + 1].ramp:
            nxt = self.keyframes[i + 1]
            span = nxt.t_s - k.t_s
            frac = (t_s - k.t_s) / span if span > 0 else 1.0
            a, b = k.sticks, nxt.sticks
            return replace(
                a,
                roll=round(a.roll + (b.roll - a.roll) * frac),
                pitch=round(a.pitch + (b.pitch - a.pitch) * frac),
                yaw=round(a.yaw + (b.yaw - a.yaw) * frac),
                throttle=round(a.throttle + (b.throttle - a.throttle) * frac),
            )
        return k.sticks

    def channels_at(self, t_s: float, settings: Mapping[str, int] | None = None) -> list[int]:
        """16 channel values (stick units) at ``t_s``, on the channels of ``settings``."""
        s = settings or SETTINGS_DEFAULTS
        st = self.sticks_at(t_s)
        ch = [0] * N_CHANNELS
        ch[s["ch_roll"]] = st.roll
        ch[s["ch_pitch"]] = st.pitch
        ch[s["ch_yaw"]] = st.yaw
        ch[s["ch_throttle"]] = 2 * st.throttle - STICK_FULL
        ch[s["ch_alt_hold"]] = SWITCH_ON if st.alt_hold else SWITCH_OFF
        ch[s["ch_pos_hold"]] = SWITCH_ON if st.pos_hold else SWITCH_OFF
        return ch

    def label_times(self) -> dict[str, float]:
        """``{label: t_s}`` of every labelled keyframe (the first one of a repeated label)."""
        out: dict[str, float] = {}
        for k in self.keyframes:
            if k.label and k.label not in out:
                out[k.label] = k.t_s
        return out

    @property
    def end_s(self) -> float:
        """Time of the last keyframe, s."""
        return self._times[-1]


class StickChange(TypedDict, total=False):
    """The keywords of :meth:`PilotBuilder.set`: a keyframe label, a ramp time (s), stick fields."""

    label: str
    ramp_s: float
    roll: int
    pitch: int
    yaw: int
    throttle: int
    alt_hold: bool
    pos_hold: bool


class PilotBuilder:
    """Writes a timeline manoeuvre by manoeuvre, keeping the clock (s since reset)."""

    def __init__(self, start_s: float = 0.0, sticks: Sticks | None = None) -> None:
        self.t_s = start_s
        self.sticks = sticks or Sticks()
        self._keys: list[Keyframe] = [Keyframe(start_s, self.sticks, label="boot")]

    def set(self, **changes: Unpack[StickChange]) -> PilotBuilder:
        """Change sticks now (``ramp_s`` > 0: linearly over that time, s; the clock advances).

        Keywords only (:class:`StickChange`): ``label`` (default ''), ``ramp_s``
        (default 0: a step) and the :class:`Sticks` fields to change. ``label``
        and ``ramp_s`` are read from ``**changes`` rather than declared as
        parameters with defaults: mypyc cannot write the text signature of a
        function with defaults followed by ``**kwargs`` (its build fails).
        """
        label = changes.pop("label", "")
        ramp_s = changes.pop("ramp_s", 0.0)
        new = replace(self.sticks, **changes)  # type: ignore[misc]  # label, ramp_s popped
        if ramp_s > 0:
            if self._keys[-1].t_s < self.t_s:  # the ramp starts now, not at the last keyframe
                self._keys.append(Keyframe(self.t_s, self.sticks))
            self.t_s += ramp_s
            self._keys.append(Keyframe(self.t_s, new, ramp=True, label=label))
        else:
            self._keys.append(Keyframe(self.t_s, new, label=label))
        self.sticks = new
        return self

    def hold(self, seconds: float) -> PilotBuilder:
        """Keep the sticks for ``seconds``."""
        if seconds < 0:
            raise ValueError("hold time must be >= 0")
        self.t_s += seconds
        return self

    def mark(self, label: str) -> PilotBuilder:
        """Name the current instant (e.g. ``trial`` = the thesis's t = 0)."""
        self._keys.append(Keyframe(self.t_s, self.sticks, label=label))
        return self

    def arm(self) -> PilotBuilder:
        """Start motors: throttle bottom, yaw full left, held; then centre yaw and wait spin-up."""
        self.set(label="arm", throttle=0, yaw=-STICK_FULL).hold(ARM_HOLD_S)
        return self.set(label="armed", yaw=0).hold(SPIN_UP_S)

    def disarm(self) -> PilotBuilder:
        """Stop motors: throttle bottom, yaw full right, held; then centre yaw."""
        self.set(label="disarm", throttle=0, yaw=STICK_FULL).hold(ARM_HOLD_S)
        return self.set(label="disarmed", yaw=0)

    def build(self) -> PilotTimeline:
        """The timeline (a final keyframe at the current clock closes it)."""
        keys = list(self._keys)
        if keys[-1].t_s < self.t_s:
            keys.append(Keyframe(self.t_s, self.sticks, label="end"))
        return PilotTimeline(keys)


class PilotSticks:
    """A :class:`PilotTimeline` bound to the cycle clock and a channel assignment.

    What the runner hands the rig's receiver side: ``channels_at_cycle(cycle)``
    gives the 16 channels (stick units) the pilot holds at that CPU cycle, on
    the channels of ``settings`` (the factory settings by default).
    """

    def __init__(
        self,
        timeline: PilotTimeline,
        f_cpu_hz: int,
        settings: Mapping[str, int] | None = None,
    ) -> None:
        self.timeline = timeline
        self.f_cpu_hz = f_cpu_hz
        self.settings = dict(settings or SETTINGS_DEFAULTS)

    def channels_at_cycle(self, cycle: int) -> list[int]:
        """The 16 channel values (stick units) at CPU ``cycle``."""
        return self.timeline.channels_at(cycle / self.f_cpu_hz, self.settings)
