"""The calibration flight: a synthetic 40 s VSTL-like track (thesis 6.2.2) for the model.

Information: the thesis flew the helicopter in the VSTL room, "takes off, follows
waypoints, lands autonomously", and compared 40 s of PTAM with motion capture. The
track here is a smooth stand-in for that flight [P]: take-off to 1.2 m in 3 s, a
figure-eight of 3 m x 2 m around the marker (the map origin) with a slow yaw turn,
and a landing in the last 3 s. Attitude follows the horizontal acceleration as a
hovering vehicle's would (tilt = a / g). Camera poses at the camera rate, with
the camera offset of the emulated world (0.10 m below the cg, body z).
"""

from __future__ import annotations

import math

import numpy as np

from vision.camera import euler_to_quaternion, rotate
from vision.params import CAMERA_OFFSET_BODY_M

DURATION_S = 40.0
G = 9.80665


def _smooth(x: float) -> float:
    x = min(1.0, max(0.0, x))
    return x * x * (3 - 2 * x)


def cg_state(t: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(cg position NED m, euler rad) of the calibration flight at ``t`` s."""
    h = 1.2 * _smooth(t / 3.0) * (1.0 - _smooth((t - 37.0) / 3.0))
    w = 2 * math.pi / 34.0
    s = t - 3.0
    on = 3.0 <= t <= 37.0
    x = 1.5 * math.sin(w * s) if on else 0.0
    y = 1.0 * math.sin(2 * w * s) if on else 0.0
    ax = -1.5 * w * w * math.sin(w * s) if on else 0.0
    ay = -4.0 * w * w * math.sin(2 * w * s) if on else 0.0
    yaw = 0.6 * math.sin(2 * math.pi * t / 40.0)
    # tilt to accelerate: pitch forward (negative) for +north, roll right for +east (yaw small)
    c, sn = math.cos(yaw), math.sin(yaw)
    ab_x = c * ax + sn * ay
    ab_y = -sn * ax + c * ay
    return (x, y, -h - 0.2), (math.atan2(ab_y, G), -math.atan2(ab_x, G), yaw)


def camera_track(rate_hz: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t s (N,), camera position NED m (N, 3), quaternion wxyz (N, 4))`` at ``rate_hz``."""
    n = int(DURATION_S * rate_hz)
    ts = np.arange(n) / rate_hz
    pos = np.empty((n, 3))
    quat = np.empty((n, 4))
    for i, t in enumerate(ts):
        p, e = cg_state(float(t))
        q = euler_to_quaternion(*e)
        off = rotate(q, CAMERA_OFFSET_BODY_M)
        pos[i] = (p[0] + off[0], p[1] + off[1], p[2] + off[2])
        quat[i] = q
    return ts, pos, quat
