"""The camera port's wire format: the true camera pose at each frame time (docs/vision.md).

Information: the emulated world offers its camera on a TCP port (``fcemu run`` /
``fcemu fly --camera-port``). A client receives, little endian, first one header
record, then one frame record per camera frame, in emulated-time order:

* header, :data:`HEADER` (32 bytes): magic ``b"HXCH"``, version u16 (1), rate u16 (frames
  per emulated second: 30, 60 or 120, thesis table 5.5), camera offset in the body frame
  3 x float64 (m, from the centre of gravity to the optical centre; body x forward,
  y right, z down: the camera looks down along body z).
* frame, :data:`FRAME` (76 bytes): magic ``b"HXCF"``, sequence u32 (frame number, from
  0, one per frame period: a gap means dropped frames), capture time int64 (emulated ns
  since power-on), position 3 x float64 (camera optical centre, NED earth frame, m),
  attitude quaternion 4 x float64 (w, x, y, z; rotates body vectors into NED), dropped
  u32 (frames dropped for this client so far, because it did not read).

Nothing else of the plant's truth goes out (no velocity, rates or forces).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

HEADER = struct.Struct("<4sHH3d")
"""Header record: magic, version, rate Hz, camera offset body m (x, y, z)."""
FRAME = struct.Struct("<4sIq3d4dI")
"""Frame record: magic, sequence, capture ns, position NED m, quaternion wxyz, dropped."""
HEADER_MAGIC = b"HXCH"
FRAME_MAGIC = b"HXCF"
VERSION = 1
RATES_HZ = (30, 60, 120)
"""Camera frame rates of the PlayStation Eye (thesis table 5.5: 800x600 at 30 Hz,
640x480 at 60 Hz, 320x240 at 120 Hz)."""
NS_PER_S = 1_000_000_000


class CameraStreamError(ValueError):
    """The camera stream is not this format (wrong magic or version)."""


@dataclass(frozen=True)
class CameraHeader:
    """What the camera port says once: rate (Hz) and the camera offset in the body frame (m)."""

    rate_hz: int
    offset_body_m: tuple[float, float, float]

    def pack(self) -> bytes:
        return HEADER.pack(HEADER_MAGIC, VERSION, self.rate_hz, *self.offset_body_m)


@dataclass(frozen=True)
class CameraFrame:
    """One camera frame's true pose (see the module docstring for units)."""

    sequence: int
    t_ns: int
    position_ned_m: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]
    dropped: int = 0

    @property
    def t_s(self) -> float:
        """Capture time, emulated s since power-on."""
        return self.t_ns / NS_PER_S

    def pack(self) -> bytes:
        return FRAME.pack(
            FRAME_MAGIC,
            self.sequence & 0xFFFFFFFF,
            self.t_ns,
            *self.position_ned_m,
            *self.quaternion_wxyz,
            self.dropped & 0xFFFFFFFF,
        )


class CameraDecoder:
    """Cuts a camera byte stream into its header and frames (feed any chunks)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.header: CameraHeader | None = None

    def feed(self, data: bytes) -> list[CameraFrame]:
        """Frames completed by ``data``; :class:`CameraStreamError` on a foreign stream."""
        self._buf += data
        out: list[CameraFrame] = []
        if self.header is None:
            if len(self._buf) < HEADER.size:
                return out
            magic, version, rate, ox, oy, oz = HEADER.unpack_from(self._buf)
            if magic != HEADER_MAGIC or version != VERSION:
                raise CameraStreamError(
                    f"not a Hexamac camera stream (magic {bytes(magic)!r}, version {version})"
                )
            self.header = CameraHeader(int(rate), (ox, oy, oz))
            del self._buf[: HEADER.size]
        n = len(self._buf) // FRAME.size
        for i in range(n):
            rec = FRAME.unpack_from(self._buf, i * FRAME.size)
            if rec[0] != FRAME_MAGIC:
                raise CameraStreamError(f"camera frame with bad magic {bytes(rec[0])!r}")
            out.append(CameraFrame(rec[1], rec[2], rec[3:6], rec[6:10], rec[10]))
        del self._buf[: n * FRAME.size]
        return out


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (rad, thesis 2.5) -> unit quaternion (w, x, y, z), body -> NED."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """Unit quaternion (w, x, y, z) -> ZYX Euler angles roll, pitch, yaw (rad)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """``v`` rotated by the unit quaternion ``q`` (w, x, y, z): R(q) v."""
    w, x, y, z = q
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    a, b, c = v
    return (
        r00 * a + r01 * b + r02 * c,
        r10 * a + r11 * b + r12 * c,
        r20 * a + r21 * b + r22 * c,
    )


def camera_pose(
    position_ned_m: Sequence[float], euler_rad: Sequence[float], offset_body_m: Sequence[float]
) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """(optical centre NED m, quaternion wxyz) of a camera at ``offset_body_m`` on a body at
    ``position_ned_m`` with ZYX Euler angles ``euler_rad``."""
    q = euler_to_quaternion(euler_rad[0], euler_rad[1], euler_rad[2])
    off = rotate(q, offset_body_m)
    p = position_ned_m
    return (p[0] + off[0], p[1] + off[1], p[2] + off[2]), q
