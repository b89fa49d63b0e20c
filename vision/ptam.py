"""PTAM behavioural error model: what the tracker would report for each camera frame.

Information: real PTAM (thesis 4.2) is out of scope; this model reproduces its
behaviour as the thesis describes it, with the parameters of :mod:`vision.params`:

* the map frame differs from the earth frame by the marker alignment (4.3.2): a scale
  error and a yaw error, drawn once per run; the marker is at the earth origin;
* white noise on position (per axis; depth larger) and attitude, every frame;
* drift proportional to the distance from the map origin (4.3.1, 4.4 footnote): a
  slowly turning random direction (Ornstein-Uhlenbeck, unit variance per axis) times
  ``DRIFT_PER_M`` x distance;
* tracking quality (4.2.3): "poor" when the image moves fast (angular rate or flow),
  with larger noise and a high chance of loss; "lost" frames give no pose; recovery
  after a random time once conditions are not poor.

Every random draw comes from its own stream of one ``numpy`` seed (marker, noise,
drift, tracking), so a run is deterministic per seed and changing one part does not
reshuffle the others. Units: s, m, rad; quaternions (w, x, y, z) body -> frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vision import params as P
from vision.quat import qexp, qmul

GOOD, POOR, LOST = "good", "poor", "lost"


@dataclass(frozen=True)
class PtamPose:
    """One frame's tracker output: capture time (s), state, and the pose (None when lost).

    ``position_m``: the camera's optical centre in the map frame (NED after the marker
    alignment), m; ``quaternion_wxyz``: camera (= body) attitude in the map frame.
    """

    sequence: int
    t_s: float
    state: str
    position_m: tuple[float, float, float] | None
    quaternion_wxyz: tuple[float, float, float, float] | None


class PtamModel:
    """The error model, fed one true camera pose per frame (:meth:`track`)."""

    def __init__(
        self,
        seed: int = 0,
        noise_scale: float = 1.0,
        outages: tuple[tuple[float, float], ...] = (),
        rate_hz: int = 60,
    ) -> None:
        """``noise_scale`` multiplies the white noise (0: none), on top of the camera mode's
        :data:`vision.params.RESOLUTION_NOISE_SCALE` for ``rate_hz``; ``outages``: capture-time
        intervals ``[t0, t1)`` (s) in which the camera sees nothing usable (an occlusion,
        a covered lens): tracking is lost there and recovers afterwards as after any loss."""
        self.outages = tuple(outages)
        ss = np.random.SeedSequence(seed)
        marker, noise, drift, tracking = (np.random.default_rng(s) for s in ss.spawn(4))
        self.scale = 1.0 + P.SCALE_ERROR_SIGMA * float(marker.standard_normal())
        """Map scale / true scale (the marker's scale error)."""
        self.yaw_error_rad = P.MARKER_YAW_SIGMA_RAD * float(marker.standard_normal())
        """Rotation of the map frame about down, rad."""
        self._noise = noise
        self._drift_rng = drift
        self._track_rng = tracking
        self._noise_scale = noise_scale * P.RESOLUTION_NOISE_SCALE.get(rate_hz, 1.0)
        self._drift = drift.standard_normal(3)
        self._last: tuple[float, np.ndarray, np.ndarray] | None = None
        self.state = GOOD
        self.frames = {GOOD: 0, POOR: 0, LOST: 0}
        c, s = math.cos(self.yaw_error_rad), math.sin(self.yaw_error_rad)
        self._rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self._qz = np.array(
            [math.cos(self.yaw_error_rad / 2), 0.0, 0.0, math.sin(self.yaw_error_rad / 2)]
        )

    def _conditions_poor(self, t: float, pos: np.ndarray, q: np.ndarray) -> bool:
        """Fast image motion since the last frame (angular rate or flow over height)."""
        if self._last is None:
            return False
        t0, p0, q0 = self._last
        dt = t - t0
        if dt <= 0:
            return False
        dot = abs(float(np.dot(q, q0)))
        rate = 2.0 * math.acos(min(1.0, dot)) / dt
        height = max(0.1, -float(pos[2]))
        flow = float(np.hypot(*(pos[:2] - p0[:2]))) / dt / height
        return rate > P.POOR_RATE_RAD_S or flow > P.POOR_FLOW_PER_S

    def track(
        self,
        sequence: int,
        t_s: float,
        position_ned_m: tuple[float, float, float],
        quaternion_wxyz: tuple[float, float, float, float],
    ) -> PtamPose:
        """The tracker's output for the camera frame captured at ``t_s`` with this true pose."""
        pos = np.asarray(position_ned_m, float)
        q = np.asarray(quaternion_wxyz, float)
        dt = 0.0 if self._last is None else max(0.0, t_s - self._last[0])
        poor = self._conditions_poor(t_s, pos, q)
        self._last = (t_s, pos, q)
        # drift direction: Ornstein-Uhlenbeck with unit variance per axis (exact update)
        a = math.exp(-dt / P.DRIFT_TAU_S)
        self._drift = a * self._drift + math.sqrt(1.0 - a * a) * self._drift_rng.standard_normal(3)
        # tracking state machine
        u = float(self._track_rng.random())
        if any(a <= t_s < b for a, b in self.outages):
            self.state = LOST
        elif self.state == LOST:
            if not poor and u < 1.0 - math.exp(-dt / P.RECOVERY_S):
                self.state = POOR if poor else GOOD
        else:
            rate = P.LOST_RATE_POOR_PER_S if poor else P.LOST_RATE_GOOD_PER_S
            self.state = LOST if u < 1.0 - math.exp(-rate * dt) else POOR if poor else GOOD
        n = self._noise.standard_normal(6)  # drawn every frame, so streams stay aligned
        self.frames[self.state] += 1
        if self.state == LOST:
            return PtamPose(sequence, t_s, LOST, None, None)
        k = self._noise_scale * (P.POOR_NOISE_FACTOR if self.state == POOR else 1.0)
        sig = np.array([P.NOISE_XY_M, P.NOISE_XY_M, P.NOISE_XY_M * P.NOISE_Z_RATIO]) * k
        dist = float(np.linalg.norm(pos))
        meas = self.scale * (self._rz @ pos) + sig * n[:3] + P.DRIFT_PER_M * dist * self._drift
        dq = qexp(P.ATTITUDE_NOISE_RAD * k * n[3:])
        qm = qmul(qmul(self._qz, q), dq)
        qm /= np.linalg.norm(qm)
        if qm[0] < 0:
            qm = -qm
        return PtamPose(
            sequence,
            t_s,
            self.state,
            (float(meas[0]), float(meas[1]), float(meas[2])),
            (float(qm[0]), float(qm[1]), float(qm[2]), float(qm[3])),
        )
