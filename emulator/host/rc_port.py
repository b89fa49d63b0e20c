"""The R/C input port: S.Bus frames from outside drive the board's receiver model.

Information
-----------
``fcemu run --rc pty`` (or ``--rc tcp:PORT``) opens this port beside the serial one.
What a client writes there is a stream of S.Bus frames, the bytes a receiver puts on
the FlightCtrl's USART1 (``protocol/sbus.py``: 25 bytes, 0x0F, 16 x 11-bit channels,
flags, 0x00). A pty and a socket have no baud rate, so only the bytes count; the
client sends a frame whenever the sticks change or, like a receiver, every 14 ms.

The port stands where the radio link stands: it is the board's receiver model's stick
source (``emulator/devices/rc.py``, ``StickSource``), not a second way into USART1.
The receiver model keeps sending its own frames at 100,000 baud 8E2 every 14 ms with
the latest channels the port received, and when no good frame has arrived for
:data:`LINK_TIMEOUT_S` (or the client's frame says "frame lost" or "failsafe", or
no client has sent any yet) the port reports the link lost: the receiver then flags
its frames lost, and after its own failsafe time (1.0 s) failsafe, exactly as it
does for a scripted loss. The firmware sees the stale frames, its R/C signal times out
after the settings' ``failsafe_timeout_ms`` (500 ms by default) and it enters the
failsafe. With ``--receiver ppm`` the same port drives the PPM receiver model: its
first 8 channels become the pulse train on ICP1 (TIMER1 capture), and a lost link
leaves the line idle.

Resolution: the receiver model carries pulse widths in whole microseconds, so a count
is passed on as ``round(880 + 0.625 * count)`` us and sent on as the count nearest
that; counts of the stick positions ``fcgs rc`` sends (992 + 0.8 x stick units, in
steps of 5 us) come through exactly, any other count at most one count (0.625 us)
off. The digital channels 17/18 (flag bits 0/1) are not carried (the firmware does
not read them).

Timing: frames enter at the pacing loop's polls (every 1 ms emulated), stamped with
the emulated cycle of the poll; the link timeout runs on emulated time.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import tty
from typing import Final

from emulator.chip import iom1284p as io
from protocol import sbus

LINK_TIMEOUT_S: Final = 0.1
"""Emulated time without a good frame after which the port reports the radio link lost,
s. A model choice: about 7 frame periods of 14 ms, long enough for a client paced by
wall time on a loaded machine (the scheduler can hold it for tens of ms), short
against the firmware's 500 ms R/C timeout, so the loss reaches the firmware within
0.1 s + 0.5 s of the last frame."""
READ_BYTES: Final = 4096


class RcPortError(Exception):
    """The R/C port could not be set up (one-line message for the user)."""


class RcPort:
    """A pty or one-client TCP endpoint whose S.Bus frames are the receiver's sticks.

    ``kind``: ``"pty"`` or ``"tcp"`` (then ``host``/``port``; port 0 picks a free one).
    ``now``: the emulated cycle counter (``lambda: mcu.cycles``).
    """

    def __init__(
        self,
        now: object,
        kind: str = "pty",
        host: str = "127.0.0.1",
        port: int = 0,
        link_timeout_s: float = LINK_TIMEOUT_S,
    ) -> None:
        self._now = now
        self._timeout = round(link_timeout_s * io.F_CPU)
        self._sync = sbus.FrameSync()
        self._us = [round(sbus.count_to_us(sbus.COUNT_CENTRE))] * sbus.CHANNELS
        self._last_good: int | None = None
        self._client_lost = False
        self.frames_lost_flag = 0
        """Frames the client itself flagged lost or failsafe."""
        self._master: int | None = None
        self._slave: int | None = None
        self._server: socket.socket | None = None
        self._client: socket.socket | None = None
        if kind == "pty":
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            os.set_blocking(self._master, False)
            self.name = os.ttyname(self._slave)
        elif kind == "tcp":
            try:
                self._server = socket.create_server((host, port))
            except OSError as exc:
                raise RcPortError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
            self._server.setblocking(False)
            h, p = self._server.getsockname()[:2]
            self.name = f"socket://{h}:{p}"
        else:
            raise RcPortError(f"R/C port kind must be 'pty' or 'tcp', not {kind!r}")

    # --- StickSource (emulator/devices/rc.py) ------------------------------------------
    def channels_us(self, cycle: int) -> list[int]:
        """The last good frame's 16 channels as pulse widths, us."""
        return self._us

    def signal_lost(self, cycle: int) -> bool:
        """True while no good frame is fresh (none yet, too old, or flagged lost)."""
        last = self._last_good
        return last is None or self._client_lost or cycle - last >= self._timeout

    # --- the bridge side (run_paced polls it) ------------------------------------------
    def _take(self, data: bytes) -> None:
        for f in self._sync.feed(data):
            self._last_good = self._now()  # type: ignore[operator]
            if f.lost:
                self.frames_lost_flag += 1
                self._client_lost = True
                continue
            self._client_lost = False
            self._us = [round(sbus.count_to_us(c)) for c in f.channels]

    def _read(self, fd: int) -> bool:
        """Read what is waiting; False when the other end went away."""
        while True:
            try:
                data = os.read(fd, READ_BYTES)
            except BlockingIOError:
                return True
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.ECONNRESET):
                    return False
                raise
            if not data:
                return False
            self._take(data)
            if len(data) < READ_BYTES:
                return True

    def poll(self) -> None:
        """Take in the frames the client has sent."""
        if self._master is not None:
            self._read(self._master)
            return
        if self._client is None and self._server is not None:
            try:
                conn, _addr = self._server.accept()
            except BlockingIOError:
                return
            conn.setblocking(False)
            self._client = conn
        if self._client is not None and not self._read(self._client.fileno()):
            with contextlib.suppress(OSError):
                self._client.close()
            self._client = None

    def counters(self) -> dict[str, int]:
        """Frames taken, bytes skipped while looking for a header, bad footers, and
        frames the client flagged lost."""
        s = self._sync
        return {
            "frames": s.frames,
            "garbage_bytes": s.garbage,
            "resyncs": s.resyncs,
            "frames_flagged_lost": self.frames_lost_flag,
        }

    def close(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        for sock in (self._client, self._server):
            if sock is not None:
                with contextlib.suppress(OSError):
                    sock.close()
        self._client = self._server = None
