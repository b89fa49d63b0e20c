"""The camera of the emulated world: a TCP port streaming the true camera pose at frame times.

Information: on the Hexamac the PlayStation Eye looks down along body z (thesis 5.4,
table 5.5) and PTAM on the Mac turns its images into a pose. Here the camera is a
port of the emulated world: at every frame time (frame k at ``k / rate`` emulated s
after power-on, cycle-exact on the emulator's scheduler) :class:`CameraPort` takes
the plant's truth -- position and attitude only -- moves it to the camera's optical
centre (:data:`CAMERA_OFFSET_BODY_M`) and queues the frame record of
``vision.camera`` for the connected client. A vision process (``fcgs vision
--camera``) turns it into estimates with its own error model. Nothing else of the
truth leaves this module.

Back-pressure: frames wait in a queue of at most :data:`MAX_QUEUED_FRAMES`; when a
client reads too slowly the oldest frame is dropped and counted (``dropped``, also
carried in every frame record), so memory stays bounded and the client sees the
gap in the sequence numbers. Frames taken while no client is connected are not
kept (a camera streams live); each new client first gets the header.

Units: emulated time in ns since power-on; positions NED m; quaternion (w, x, y, z)
body -> NED.
"""

from __future__ import annotations

import contextlib
import socket
from collections import deque
from collections.abc import Callable

from vision.camera import RATES_HZ, CameraFrame, CameraHeader, euler_to_quaternion, rotate
from vision.params import CAMERA_OFFSET_BODY_M

MAX_QUEUED_FRAMES = 120
"""Frames kept for a slow client: 1 s at 120 Hz, 4 s at 30 Hz; older ones are dropped."""
MAX_PENDING_BYTES = 1 << 16
"""Bytes of frame records handed to the socket but not yet accepted by it (bounded)."""


class CameraPortError(Exception):
    """The camera port could not be opened (one-line message for the user)."""


class CameraPort:
    """A TCP server (one client at a time) streaming camera frames; ``poll()`` moves bytes.

    ``schedule(cycle, fn)``, ``cycles()`` and ``f_cpu``: the emulator's clock;
    ``truth()``: ``(position NED m, euler rad)`` of the plant now. ``rate_hz`` one of
    :data:`vision.camera.RATES_HZ`; ``port`` 0 picks a free one (see ``.port``).
    """

    def __init__(
        self,
        schedule: Callable[[int, Callable[[int], None]], object],
        cycles: Callable[[], int],
        f_cpu: int,
        truth: Callable[[], tuple[tuple[float, ...], tuple[float, ...]]],
        rate_hz: int = 60,
        host: str = "127.0.0.1",
        port: int = 0,
        max_queued: int = MAX_QUEUED_FRAMES,
    ) -> None:
        if rate_hz not in RATES_HZ:
            raise CameraPortError(f"camera rate must be one of {RATES_HZ} Hz, got {rate_hz}")
        self._schedule = schedule
        self._cycles = cycles
        self.f_cpu = f_cpu
        self._truth = truth
        self.rate_hz = rate_hz
        self.header = CameraHeader(rate_hz, CAMERA_OFFSET_BODY_M)
        try:
            self._server = socket.create_server((host, port))
        except OSError as exc:
            raise CameraPortError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self._client: socket.socket | None = None
        self._queue: deque[CameraFrame] = deque()
        self._max_queued = max_queued
        self._pending = bytearray()
        self.frames_taken = 0
        """Frames taken while a client was connected."""
        self.frames_sent = 0
        self.dropped = 0
        """Frames dropped because the client did not read (the oldest go first)."""
        self.clients = 0
        self._k = 0
        self._started = False

    @property
    def address(self) -> str:
        """``HOST:PORT`` to give ``fcgs vision --camera``."""
        return f"{self.host}:{self.port}"

    def start(self) -> None:
        """Schedule the next frame time at or after the emulator's current cycle."""
        if self._started:
            return
        self._started = True
        now = self._cycles()
        self._k = -(-now * self.rate_hz // self.f_cpu)
        self._schedule(self._cycle_of(self._k), self._frame)

    def _cycle_of(self, k: int) -> int:
        return (k * self.f_cpu + self.rate_hz // 2) // self.rate_hz

    def _frame(self, _seq: int) -> None:
        k = self._k
        self._k += 1
        self._schedule(self._cycle_of(self._k), self._frame)
        if self._client is None:
            return
        pos, euler = self._truth()
        q = euler_to_quaternion(euler[0], euler[1], euler[2])
        off = rotate(q, CAMERA_OFFSET_BODY_M)
        cam = (pos[0] + off[0], pos[1] + off[1], pos[2] + off[2])
        t_ns = self._cycle_of(k) * 1_000_000_000 // self.f_cpu
        if len(self._queue) >= self._max_queued:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append(CameraFrame(k, t_ns, cam, q, self.dropped))
        self.frames_taken += 1

    # --- the socket ------------------------------------------------------------------
    def poll(self) -> None:
        """Accept a client, hand queued frames to its socket without blocking."""
        if self._client is None:
            try:
                conn, _addr = self._server.accept()
            except BlockingIOError:
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._client = conn
            self.clients += 1
            self._queue.clear()
            self._pending = bytearray(self.header.pack())
        while self._queue and len(self._pending) < MAX_PENDING_BYTES // 2:
            f = self._queue.popleft()
            self._pending += f.pack()
            self.frames_sent += 1
        if self._pending:
            try:
                n = self._client.send(self._pending)
            except BlockingIOError:
                n = 0
            except OSError:
                self._disconnect()
                return
            del self._pending[:n]
        try:
            gone = self._client.recv(4096) == b""  # the client sends nothing; b"" = closed
        except BlockingIOError:
            gone = False
        except OSError:
            gone = True
        if gone:
            self._disconnect()

    def _disconnect(self) -> None:
        if self._client is not None:
            with contextlib.suppress(OSError):
                self._client.close()
        self._client = None
        self._queue.clear()
        self._pending.clear()

    def counters(self) -> dict[str, int]:
        return {
            "camera_frames_sent": self.frames_sent,
            "camera_frames_dropped": self.dropped,
            "camera_clients": self.clients,
        }

    def close(self) -> None:
        self._disconnect()
        with contextlib.suppress(OSError):
            self._server.close()
