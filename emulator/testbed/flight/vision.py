"""The in-process "vision computer": truth position sent as 'b' VisionEstimate frames.

Information: on the real testbed the Mac runs PTAM on the high-speed camera
and sends the FlightCtrl its pose estimate over USART0 (thesis 5.2, 6.3).
Here the plant's truth stands in for PTAM, but everything after the estimate
is the real path: the estimate is quantised to the message's integer units,
framed by ``protocol.messages.build_frame`` and written to USART0's receive
side as bytes, at the vision rate, so the firmware decodes it exactly as it
would a frame from the Mac (baud timing, checksum, buffer, step 1 of the main
loop).

A :class:`VisionPlan` gives the rate, whether the estimate carries velocity and
attitude, and the targets. Until ``hold_s`` (seconds since the trial start,
see ``emulator.testbed.flight.scenarios``) the frames flow but carry no valid field
(flags 0: tracking not engaged), so the firmware flies on its own sensors and
the pilot's sticks (take-off in altitude hold). From ``hold_s`` on the
position is valid and the target is the position captured at that instant
(the operator engaged position hold on the Mac); each :class:`Waypoint` later
moves the target by an offset from that hold point. The firmware's law flies
to the target whenever the position is valid (``firmware/law/step.py``,
mode 4), so engaging the vision is engaging position hold.
Transit speeds are the scenario's and go over the link as a ground station sends
them: an 'n' (``vision.nav.NavSpeeds``) right after the first engaged 'b', repeated
every 0.5 s until the FlightCtrl's 'N' confirms them (:meth:`VisionComputer.on_fc_bytes`);
a plan without transit speeds sends none (the law's defaults are the power-up values).

Units: positions NED metres in the plan, millimetres on the wire
(``position_mm``, ``target_mm``, +-32.767 m), velocity mm/s, attitude 0.01 deg.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from protocol.framing import ADDR_FC, FrameDecoder
from protocol.messages import FROM_FC, MessageError, build_frame, parse_frame
from vision.mission import Mission
from vision.nav import NavSpeeds

FLAG_POSITION = 0x01
FLAG_VELOCITY = 0x02
FLAG_ATTITUDE = 0x04
FLAG_TARGET = 0x08
INT16_MAX = 0x7FFF
INT16_MIN = -0x8000
MM_PER_M = 1000
CDEG_PER_RAD = 18000.0 / math.pi


@dataclass(frozen=True)
class Waypoint:
    """From ``t_s`` (s since the trial start) the target is the hold point + ``offset_ned_m``."""

    t_s: float
    offset_ned_m: tuple[float, float, float]


@dataclass(frozen=True)
class VisionPlan:
    """What the vision computer sends and when (see the module docstring).

    ``rate_hz``: estimates per second (PTAM on the Hexamac ran at camera rate,
    tens of Hz); ``hold_s``: when the target is captured, s since the trial
    start (negative = before it; the default -6 s is 2 s after the pilot centres the
    throttle, when the climb has stopped, with ``PilotProfile.settle_s`` = 8 s to the
    trial, so the position hold's capture transient, about 4 s, is over when the trial
    starts);
    ``transit_xy_m_s`` / ``transit_z_m_s``: the
    transit speeds of eq. 2.35 for this flight (None = the law's default).
    """

    rate_hz: float = 50.0
    hold_s: float = -6.0
    waypoints: tuple[Waypoint, ...] = ()
    send_velocity: bool = True
    send_attitude: bool = False
    transit_xy_m_s: float | None = None
    transit_z_m_s: float | None = None
    mission: Mission | None = None
    """A mission (``vision.mission``) flown by the vision computer instead of the hold
    point and waypoints: the flight uses ``--vision model`` (a mission needs the
    computer's state machine and the FlightCtrl's 'E')."""

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 200.0:
            raise ValueError(f"vision rate {self.rate_hz} Hz outside 1..200 Hz")


def _mm(value_m: float) -> int:
    """Metres -> int16 millimetres, rounded and saturated."""
    return max(INT16_MIN, min(INT16_MAX, round(value_m * MM_PER_M)))


def _cdeg(value_rad: float) -> int:
    """Radians -> int16 hundredths of a degree, wrapped into +-180 deg."""
    wrapped = math.remainder(value_rad, 2.0 * math.pi)
    return max(INT16_MIN, min(INT16_MAX, round(wrapped * CDEG_PER_RAD)))


@dataclass
class VisionComputer:
    """Builds the 'b' frames of a :class:`VisionPlan` from truth (one call per vision tick).

    ``trial_start_s``: emulated time of the trial start (s since reset), so the
    plan's relative times become absolute.
    """

    plan: VisionPlan
    trial_start_s: float
    sequence: int = 0
    frames_sent: int = 0
    hold_point_ned_m: tuple[float, float, float] | None = None
    sent_log: list[tuple[float, tuple[int, ...]]] = field(default_factory=list)
    log_frames: bool = False
    nav: NavSpeeds = field(default_factory=NavSpeeds)
    """The transit speeds of the plan, sent as 'n' once engaged (module docstring)."""
    _dec: FrameDecoder = field(default_factory=FrameDecoder)

    def __post_init__(self) -> None:
        self.nav.want_m_s(self.plan.transit_xy_m_s, self.plan.transit_z_m_s)

    @property
    def needs_fc_bytes(self) -> bool:
        """Whether :meth:`on_fc_bytes` has anything to listen for ('N' confirmations)."""
        return self.nav.wanted != self.nav.confirmed

    def on_fc_bytes(self, data: bytes) -> None:
        """Bytes from the FlightCtrl: an 'N' confirms the transit speeds."""
        for fr in self._dec.feed(data):
            if fr.command != "N":
                continue
            try:
                msg = parse_frame(fr, FROM_FC)
            except MessageError:
                continue
            self.nav.on_status(int(msg.fields.transit_xy_mm_s), int(msg.fields.transit_z_mm_s))

    @property
    def period_s(self) -> float:
        """Time between estimates, s."""
        return 1.0 / self.plan.rate_hz

    def target_at(self, t_s: float) -> tuple[float, float, float] | None:
        """Target (NED, m) in force at emulated ``t_s``, or None before the hold point is set."""
        if self.hold_point_ned_m is None:
            return None
        rel = t_s - self.trial_start_s
        off = (0.0, 0.0, 0.0)
        for wp in self.plan.waypoints:
            if rel >= wp.t_s:
                off = wp.offset_ned_m
        h = self.hold_point_ned_m
        return (h[0] + off[0], h[1] + off[1], h[2] + off[2])

    def frame(
        self,
        t_s: float,
        position_ned_m: Sequence[float],
        velocity_ned_m_s: Sequence[float],
        attitude_rad: Sequence[float],
    ) -> bytes:
        """The 'b' frame at emulated ``t_s`` from the truth state (NED m, m/s; roll, pitch, yaw rad)."""
        if self.hold_point_ned_m is None and t_s - self.trial_start_s >= self.plan.hold_s:
            self.hold_point_ned_m = (
                float(position_ned_m[0]),
                float(position_ned_m[1]),
                float(position_ned_m[2]),
            )
        engaged = self.hold_point_ned_m is not None
        flags = FLAG_POSITION if engaged else 0
        vel = [0, 0, 0]
        att = [0, 0, 0]
        tgt = [0, 0, 0]
        if engaged and self.plan.send_velocity:
            flags |= FLAG_VELOCITY
            vel = [_mm(v) for v in velocity_ned_m_s]
        if engaged and self.plan.send_attitude:
            flags |= FLAG_ATTITUDE
            att = [_cdeg(a) for a in attitude_rad]
        target = self.target_at(t_s)
        if target is not None:
            flags |= FLAG_TARGET
            tgt = [_mm(v) for v in target]
        pos = [_mm(v) for v in position_ned_m]
        data = build_frame(
            "b",
            address=ADDR_FC,
            sequence=self.sequence,
            flags=flags,
            position_mm=pos,
            velocity_mm_s=vel,
            attitude_cdeg=att,
            target_mm=tgt,
            age_ms=0,
        )
        if self.log_frames:
            self.sent_log.append((t_s, (self.sequence, flags, *pos, *vel, *att, *tgt)))
        self.sequence = (self.sequence + 1) & 0xFF
        self.frames_sent += 1
        if engaged:  # the transit speeds, behind the 'b' (so the 'b' keeps its timing)
            data += self.nav.due(t_s)
        return data
