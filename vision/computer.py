"""The vision computer: camera frames and FlightCtrl bytes in, 'b' frames out (one code path).

Information: the same object runs inside ``fcgs vision`` (camera frames from the camera
port over TCP, the FlightCtrl on a serial link, the clock from the camera's emulated
time stamps) and inside ``fcemu fly`` (frames and bytes handed over in memory on the
emulator's cycle clock). It knows nothing of the plant or the firmware. Per camera frame:

1. :meth:`VisionComputer.on_camera`: the PTAM model (:mod:`vision.ptam`) gives the
   tracker's pose for the frame; it becomes available ``latency_s`` after capture
   (:meth:`next_release_s`).
2. :meth:`VisionComputer.poll` at or after that time: the EKF (:mod:`vision.ekf`) is
   brought to the capture time with the IMU samples received ('I', mapped from the
   FlightCtrl's frame counter to this clock), fused with the pose (camera offset
   removed: the cg's pose), then a copy is propagated through the newer IMU samples;
   the result goes out as a 'b' with ``age_ms`` = how old that state is at sending.
   At 120 Hz every second frame's estimate is sent (``docs/protocol.md``, budget).
3. The IMU subscription ('i', :data:`vision.params.IMU_INTERVAL_FRAMES`) is renewed
   every :data:`RENEW_S`.

What the estimate flies to comes from a :class:`Targets` object: the scripted flight's
plan (:class:`PlanTargets`), "hold where you are once in the air" (:class:`InAirHold`,
``fcgs vision``: the pilot's position-hold switch, reported in 'E') or a mission
(``vision.mission.MissionTargets``, ``fcgs mission``: its ``nav_flags`` add the take-off
and land bits to the 'b', its ``on_status`` follows each 'E', its ``transit_m_s`` go out
as 'n'). Before it engages, and whenever the pose is stale, the 'b' carries no
valid field (flags 0), so the FlightCtrl flies on its own sensors.

Clock: ``t_s`` arguments are seconds on one caller clock (emulated time in both uses).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from protocol.framing import ADDR_FC, FrameDecoder
from protocol.messages import FROM_FC, Message, MessageError, build_frame, parse_frame
from vision import params as P
from vision.camera import CameraFrame, quaternion_to_euler
from vision.ekf import Ekf, G, qrot
from vision.nav import NavSpeeds
from vision.ptam import POOR, PtamModel, PtamPose

FLAG_POSITION = 0x01
FLAG_VELOCITY = 0x02
FLAG_ATTITUDE = 0x04
FLAG_TARGET = 0x08
FC_FRAME_S = 1.0 / 128.0
"""Nominal period of the FlightCtrl's main-loop frame counter ('I' frame), s."""
RENEW_S = 2.0
"""'i' renewal period, s (the FlightCtrl drops the subscription after 4 s)."""
CLOCK_WINDOW_S = 5.0
"""Window of the minimum-delay clock map from FlightCtrl frames to this clock, s."""
MAX_B_RATE_HZ = 60
"""Most 'b' per second the line budget allows beside 'E' and 'I' (docs/protocol.md)."""
IMU_KEEP = 512
"""IMU samples kept waiting for a pose (8 s at 64 Hz); older ones are dropped."""
INT16_MAX, INT16_MIN = 0x7FFF, -0x8000


def _mm(x: float) -> int:
    return max(INT16_MIN, min(INT16_MAX, round(x * 1000.0)))


def _cdeg(a: float) -> int:
    w = math.remainder(a, 2 * math.pi)
    return max(INT16_MIN, min(INT16_MAX, round(w * 18000.0 / math.pi)))


class Targets(Protocol):
    """Where the estimate should fly to: ``(engaged, target NED m or None)`` at ``t_s``."""

    send_velocity: bool
    send_attitude: bool

    def update(
        self, t_s: float, estimate_m: tuple[float, float, float], in_air: bool
    ) -> tuple[bool, tuple[float, float, float] | None]: ...


@dataclass
class InAirHold:
    """``fcgs vision``: position hold as the pilot asks for it. Engaged while the FlightCtrl
    reports "in air" and "position hold requested" ('E' bits 2 and 0, the pilot's switch);
    the target is the position estimated when it engaged; released with the switch."""

    send_velocity: bool = True
    send_attitude: bool = True
    hold_m: tuple[float, float, float] | None = None
    hold_requested: bool = False

    def update(
        self, t_s: float, estimate_m: tuple[float, float, float], in_air: bool
    ) -> tuple[bool, tuple[float, float, float] | None]:
        if not (in_air and self.hold_requested):
            self.hold_m = None
        elif self.hold_m is None:
            self.hold_m = estimate_m
        return self.hold_m is not None, self.hold_m


@dataclass
class PlanTargets:
    """A scripted flight's plan: from ``hold_s`` (s after ``trial_start_s``) hold the point
    estimated then; each waypoint ``(t_s, offset NED m)`` moves the target from it."""

    trial_start_s: float
    hold_s: float
    waypoints: Sequence[tuple[float, tuple[float, float, float]]] = ()
    send_velocity: bool = True
    send_attitude: bool = False
    hold_m: tuple[float, float, float] | None = None
    transit_m_s: tuple[float | None, float | None] = (None, None)
    """Transit speeds horizontal, vertical, m/s (None = the law's default), sent as 'n'."""

    def target_at(self, t_s: float) -> tuple[float, float, float] | None:
        if self.hold_m is None:
            return None
        rel = t_s - self.trial_start_s
        off = (0.0, 0.0, 0.0)
        for t, o in self.waypoints:
            if rel >= t:
                off = o
        h = self.hold_m
        return (h[0] + off[0], h[1] + off[1], h[2] + off[2])

    def update(
        self, t_s: float, estimate_m: tuple[float, float, float], in_air: bool
    ) -> tuple[bool, tuple[float, float, float] | None]:
        if self.hold_m is None and t_s - self.trial_start_s >= self.hold_s:
            self.hold_m = estimate_m
        return self.hold_m is not None, self.target_at(t_s)


@dataclass(frozen=True)
class ImuSample:
    """One 'I': ``t_s`` = end of the averaged interval on the caller's clock; SI units."""

    t_s: float
    gyro: np.ndarray
    acc: np.ndarray


@dataclass
class _ClockMap:
    """FlightCtrl frame counter -> caller clock: the smallest arrival delay in a window."""

    last_frame: int | None = None
    wraps: int = 0
    window: deque[tuple[float, float]] = field(default_factory=deque)

    def map(self, frame_u16: int, arrival_s: float) -> float:
        if self.last_frame is not None and frame_u16 < self.last_frame - 0x8000:
            self.wraps += 1
        self.last_frame = frame_u16
        fc_s = (self.wraps * 0x10000 + frame_u16) * FC_FRAME_S
        cand = arrival_s - fc_s
        w = self.window
        while w and w[-1][1] >= cand:
            w.pop()
        w.append((arrival_s, cand))
        while w[0][0] < arrival_s - CLOCK_WINDOW_S:
            w.popleft()
        return fc_s + w[0][1]


@dataclass
class Estimate:
    """One estimate sent: valid at ``t_s`` (sent at ``sent_s``), cg pose, flags."""

    sent_s: float
    t_s: float
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    flags: int
    state: str


class VisionComputer:
    """See the module docstring. ``rate_hz`` camera rate; ``latency_s`` capture to pose
    (None: :func:`vision.params.default_latency_s`); ``seed`` of the PTAM model;
    ``offset_body_m`` camera offset (the camera port's header); ``use_imu`` subscribes
    to 'I' and fuses it; ``log`` keeps every :class:`Estimate`; ``outages`` are forced
    tracking losses (capture-time intervals, s; :class:`vision.ptam.PtamModel`)."""

    def __init__(
        self,
        rate_hz: int,
        targets: Targets,
        latency_s: float | None = None,
        seed: int = 0,
        offset_body_m: Sequence[float] = P.CAMERA_OFFSET_BODY_M,
        use_imu: bool = True,
        log: bool = False,
        outages: tuple[tuple[float, float], ...] = (),
    ) -> None:
        if latency_s is not None and not (0.0 <= latency_s <= 1.0):
            raise ValueError(f"latency must be 0..1000 ms, got {latency_s * 1000:g} ms")
        self.rate_hz = rate_hz
        self.latency_s = P.default_latency_s(rate_hz) if latency_s is None else latency_s
        self.targets = targets
        self.model = PtamModel(seed, outages=outages, rate_hz=rate_hz)
        self.ekf = Ekf()
        self.offset = np.asarray(offset_body_m, float)
        self.use_imu = use_imu
        self.send_every = max(1, math.ceil(rate_hz / MAX_B_RATE_HZ))
        self._pending: deque[tuple[float, int, float, PtamPose]] = deque()
        self._imu: deque[ImuSample] = deque(maxlen=IMU_KEEP)
        self._clock = _ClockMap()
        self._dec = FrameDecoder()
        self._next_renew_s: float | None = None
        self._last_pose_s: float | None = None
        self.nav = NavSpeeds()
        """Transit speeds ('n'), from the targets' ``transit_m_s`` once engaged."""
        self._engaged = False
        self.sequence = 0
        self.in_air = False
        self.fc_mode = 0
        """The FlightCtrl's mode as its last 'E' reported it (2 = motors running)."""
        self.fc_stale = True
        self.log_enabled = log
        self.estimates: list[Estimate] = []
        self.raw_poses: list[tuple[float, tuple[float, float, float]]] = []
        """With ``log``: (capture s, cg position NED m) of every tracker pose, before the EKF."""
        self.counters = {
            "camera_frames": 0,
            "poses": 0,
            "poor": 0,
            "lost": 0,
            "b_sent": 0,
            "imu_received": 0,
            "status_received": 0,
            "late_poses": 0,
            "reinitialised": 0,
            "fc_frame_errors": 0,
        }

    # --- inputs ---------------------------------------------------------------------
    def on_camera(self, frame: CameraFrame) -> None:
        """A camera frame (true pose at its capture time): run the tracker model on it."""
        pose = self.model.track(
            frame.sequence, frame.t_s, frame.position_ned_m, frame.quaternion_wxyz
        )
        self.counters["camera_frames"] += 1
        self._pending.append((frame.t_s + self.latency_s, frame.sequence, frame.t_s, pose))

    def on_fc_bytes(self, data: bytes, t_s: float) -> None:
        """Bytes received from the FlightCtrl at ``t_s``: 'I' feeds the EKF, 'E' the status."""
        for fr in self._dec.feed(data):
            try:
                msg = parse_frame(fr, FROM_FC)
            except MessageError:
                self.counters["fc_frame_errors"] += 1
                continue
            self.on_fc_message(msg, t_s)

    def on_fc_message(self, msg: Message, t_s: float) -> None:
        """One decoded frame from the FlightCtrl, received at ``t_s`` (others are ignored)."""
        if msg.command == "I":
            f = msg.fields
            t_end = self._clock.map(int(f.frame), t_s)
            gyro = np.array([int(v) for v in f.gyro_q12], float) / 4096.0
            a = [int(v) / 4096.0 for v in f.acc_q12]
            acc = np.array([a[0] * G, a[1] * G, (a[2] - 1.0) * G])
            self._imu.append(ImuSample(t_end, gyro, acc))
            self.counters["imu_received"] += 1
        elif msg.command == "N":
            self.nav.on_status(int(msg.fields.transit_xy_mm_s), int(msg.fields.transit_z_mm_s))
        elif msg.command == "E":
            req = int(msg.fields.requests)
            self.in_air = bool(req & 4)
            self.fc_stale = bool(req & 2)
            self.fc_mode = int(msg.fields.mode)
            if isinstance(self.targets, InAirHold):
                self.targets.hold_requested = bool(req & 1)
            on_status = getattr(self.targets, "on_status", None)
            if on_status is not None:  # a mission follows the mode and the in-air bit
                on_status(self.fc_mode, req, t_s)
            self.counters["status_received"] += 1

    # --- outputs --------------------------------------------------------------------
    def next_release_s(self) -> float | None:
        """When the next tracker pose becomes available (None: none waiting)."""
        return self._pending[0][0] if self._pending else None

    def poll(self, t_s: float) -> bytes:
        """Everything due at ``t_s``: 'i' renewals and one 'b' per released pose."""
        out = bytearray()
        if self.use_imu and (self._next_renew_s is None or t_s >= self._next_renew_s):
            out += build_frame("i", address=ADDR_FC, interval=P.IMU_INTERVAL_FRAMES)
            self._next_renew_s = t_s + RENEW_S
        while self._pending and self._pending[0][0] <= t_s:
            _, seq, t_cap, pose = self._pending.popleft()
            frame = self._process(t_s, seq, t_cap, pose)
            if frame:
                out += frame
        if self._engaged:  # the transit speeds, behind the 'b'
            speeds = getattr(self.targets, "transit_m_s", None)
            if speeds is not None:
                self.nav.want_m_s(speeds[0], speeds[1])
            out += self.nav.due(t_s)
        return bytes(out)

    def _process(self, t_send: float, seq: int, t_cap: float, pose: PtamPose) -> bytes:
        ekf = self.ekf
        state = pose.state
        have = pose.position_m is not None and pose.quaternion_wxyz is not None
        if state == POOR:
            self.counters["poor"] += 1
        if not have:
            self.counters["lost"] += 1
        if pose.position_m is not None and pose.quaternion_wxyz is not None:
            self.counters["poses"] += 1
            qm = np.array(pose.quaternion_wxyz, dtype=np.float64)
            p_cg = np.array(pose.position_m, dtype=np.float64) - qrot(qm) @ self.offset
            if self.log_enabled:
                self.raw_poses.append((t_cap, (float(p_cg[0]), float(p_cg[1]), float(p_cg[2]))))
            gap = None if self._last_pose_s is None else t_cap - self._last_pose_s
            if not ekf.initialised or (gap is not None and gap > P.EKF_STALE_S):
                if ekf.initialised:
                    self.counters["reinitialised"] += 1
                ekf.initialise(t_cap, p_cg, qm)
                self._drop_imu_before(t_cap)
            elif t_cap < ekf.t_s:
                self.counters["late_poses"] += 1
            else:
                self._propagate(ekf, t_cap, consume=True)
                k = P.RESOLUTION_NOISE_SCALE.get(self.rate_hz, 1.0) * (
                    P.POOR_NOISE_FACTOR if state == POOR else 1.0
                )
                sig = np.array([P.NOISE_XY_M, P.NOISE_XY_M, P.NOISE_XY_M * P.NOISE_Z_RATIO]) * k
                ekf.update_pose(p_cg, qm, sig, P.ATTITUDE_NOISE_RAD * k)
            self._last_pose_s = t_cap
        if seq % self.send_every:
            return b""
        return self._estimate_frame(t_send, state)

    def _drop_imu_before(self, t_s: float) -> None:
        while self._imu and self._imu[0].t_s <= t_s:
            self._imu.popleft()

    def _propagate(self, ekf: Ekf, t_to: float | None, consume: bool) -> None:
        """Bring ``ekf`` to ``t_to`` (None: the newest IMU sample) with the IMU samples."""
        imu = self._imu
        i = 0
        while i < len(imu) and imu[i].t_s <= ekf.t_s:
            i += 1
        while i < len(imu) and (t_to is None or imu[i].t_s <= t_to):
            ekf.predict_imu(imu[i].t_s, imu[i].gyro, imu[i].acc)
            i += 1
        if t_to is not None and ekf.t_s < t_to:
            if i < len(imu):
                ekf.predict_imu(t_to, imu[i].gyro, imu[i].acc)
            else:
                ekf.predict_cv(t_to)
        if consume:
            self._drop_imu_before(ekf.t_s)

    def _estimate_frame(self, t_send: float, state: str) -> bytes:
        ekf = self.ekf
        flags = 0
        pos: tuple[int, ...] = (0, 0, 0)
        vel: tuple[int, ...] = (0, 0, 0)
        att: tuple[int, ...] = (0, 0, 0)
        tgt: tuple[int, ...] = (0, 0, 0)
        age_ms = 0
        est: Ekf | None = None
        fresh = self._last_pose_s is not None and t_send - self._last_pose_s <= (
            self.latency_s + P.EKF_STALE_S
        )
        if ekf.initialised and fresh:
            est = ekf.copy()
            self._propagate(est, None, consume=False)
            if not self._imu or est.t_s <= ekf.t_s:
                est.predict_cv(t_send)  # no IMU: extrapolate to now
            age_ms = max(0, min(255, round((t_send - est.t_s) * 1000.0)))
            p3 = (float(est.p[0]), float(est.p[1]), float(est.p[2]))
            engaged, target = self.targets.update(t_send, p3, self.in_air)
            if engaged:
                self._engaged = True
                # take-off / land requests of a mission (vision.mission), bits 4 and 5
                flags = FLAG_POSITION | (getattr(self.targets, "nav_flags", 0) & 0x30)
                pos = tuple(_mm(x) for x in p3)
                if self.targets.send_velocity:
                    flags |= FLAG_VELOCITY
                    vel = tuple(_mm(x) for x in est.v)
                if self.targets.send_attitude:
                    flags |= FLAG_ATTITUDE
                    att = tuple(_cdeg(a) for a in quaternion_to_euler(est.q.tolist()))
                if target is not None:
                    flags |= FLAG_TARGET
                    tgt = tuple(_mm(x) for x in target)
        data = build_frame(
            "b",
            address=ADDR_FC,
            sequence=self.sequence,
            flags=flags,
            position_mm=list(pos),
            velocity_mm_s=list(vel),
            attitude_cdeg=list(att),
            target_mm=list(tgt),
            age_ms=age_ms,
        )
        self.sequence = (self.sequence + 1) & 0xFF
        self.counters["b_sent"] += 1
        if self.log_enabled and est is not None:
            self.estimates.append(
                Estimate(
                    t_send,
                    est.t_s,
                    (float(est.p[0]), float(est.p[1]), float(est.p[2])),
                    (float(est.v[0]), float(est.v[1]), float(est.v[2])),
                    quaternion_to_euler(est.q.tolist()),
                    flags,
                    state,
                )
            )
        return data
