"""Serial bridges between an emulated USART (USART0: ground station / vision computer) and
the host: a pseudo-terminal, a TCP server, an in-memory pair; and the pacing loop.

Information
-----------
Bytes move at line rate both ways: bytes from the host are queued and enter the USART's
receiver one frame time apart (``Usart.host_write``, like a host UART draining its
buffer); transmitted bytes reach the host as they leave the shift register (the USART's
``tx_observers``): at once for the in-memory bridge, and for pty / TCP within one pacing chunk
(they are written out at each poll, or every 64 bytes).

``run_paced`` advances emulated time in chunks (default 1 ms emulated). Between chunks
it polls the bridges (host bytes enter RX at the chunk boundary's cycle) and, when a
``speed`` is given, sleeps so that emulated time follows wall time x speed. With
``speed=None`` it runs as fast as possible. Wall-clock time influences the simulation
only through this pacing and through *when* an external host sends; with the in-memory
bridge and no speed, runs are deterministic.

Bounds (pty / TCP): the host side of the link holds what the real one holds, no more.
The board's host link is an FTDI FT232R: what the host sends waits in the chip's 256-byte
USB-to-UART buffer (the FT232R datasheet's "TX buffer"; its 128-byte "RX buffer" is the
other direction) and, before it, in the host's USB-serial driver's write buffer (one page,
4,096 bytes, on Linux). So at most :data:`LINK_HOLD_BYTES` wait for the line (0.75 s at
58,140 baud); a host that writes faster is held back on a real link. A pty or socket
buffer is larger (20 KiB and more), so with ``overflow="drop"`` (the default) a bridge
reads what the host wrote, queues what fits and drops the rest, counted in
``bytes_dropped``: memory and latency stay bounded and every lost byte is counted. With
``overflow="block"`` it reads only what fits and leaves the rest in the pty / socket,
whose buffer then fills and blocks the writer (lossless, but the kernel's buffer adds its
own latency). Bytes the host does not read are kept up to :data:`MAX_PENDING_TO_HOST`;
older ones are dropped and counted in ``tx_dropped``.

Link ownership (``PtyBridge(link=...)``): the symlink is replaced atomically; one that
points to a live pty (another emulator) is taken over (``took_over`` says from which
pty) or, with ``take_over=False``, refused. On close the link is removed only if it
still points to this bridge's pty, so a newer emulator's link survives an older one's
exit.

Nothing here prints: user-facing messages are the caller's (the ``fcemu`` commands).
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import time
import tty
from collections.abc import Callable, Iterable
from pathlib import Path

from emulator.chip import iom1284p as io
from emulator.chip.usart import Usart

DEFAULT_CHUNK_CYCLES = io.F_CPU // 1000
"""Emulated time between bridge polls and pacing decisions: 1 ms (20,000 cycles)."""
READ_CHUNK_BYTES = 4096
MAX_READS_PER_POLL = 16
"""With ``overflow="drop"``: reads per poll (64 KiB per 1 ms chunk), beyond which the
host's bytes stay in the pty / socket until the next poll."""
FT232R_TX_BUFFER_BYTES = 256
"""The FT232R's USB-to-UART ("TX") buffer, bytes (FT232R datasheet, section 4)."""
HOST_DRIVER_BUFFER_BYTES = 4096
"""The host's USB-serial driver's write buffer (Linux usb-serial: one page), bytes."""
LINK_HOLD_BYTES = FT232R_TX_BUFFER_BYTES + HOST_DRIVER_BUFFER_BYTES
"""Host bytes a pty / TCP bridge keeps waiting for the line: 4,352 (0.75 s at 58,140 baud)."""
OVERFLOWS = ("drop", "block")
MAX_PENDING_TO_HOST = 1 << 16
"""Bytes kept for a host that does not read (pty/TCP); older ones are dropped (counted in
``tx_dropped``), as a real line loses what nobody receives."""


class BridgeError(Exception):
    """A bridge could not be set up (clear one-line message for the user)."""


class Bridge:
    """Base: connects a USART to a host endpoint. ``poll()`` moves host input in.

    ``host_baud``: the host's own line rate for the bytes it sends (8N1), e.g. 57600;
    None (default) sends them in the USART's configured format and bit time.
    """

    def __init__(self, usart: Usart, host_baud: float | None = None) -> None:
        if host_baud is not None and not host_baud > 0:
            raise BridgeError(f"host baud must be positive, not {host_baud}")
        self.usart = usart
        self.bytes_to_host = 0
        self.bytes_from_host = 0
        """Host bytes handed to the USART's line."""
        self.bytes_dropped = 0
        """Host bytes read and dropped because the link's buffer was full (pty / TCP)."""
        self.tx_dropped = 0
        """Transmitted bytes dropped because the host did not read them (pty / TCP)."""
        self._host_bit_cycles = None if host_baud is None else round(io.F_CPU / host_baud)
        usart.tx_observers.append(self._on_tx)

    def _to_usart(self, data: bytes) -> None:
        self.bytes_from_host += len(data)
        self.usart.host_write(data, self._host_bit_cycles)

    def _on_tx(self, byte: int) -> None:
        self.bytes_to_host += 1

    def poll(self) -> None:
        """Move bytes the host has sent into the USART's receive queue."""

    def counters(self) -> dict[str, int]:
        """Byte counts of the link, host side and chip side (for reports)."""
        return {
            "bytes_from_host": self.bytes_from_host,
            "bytes_to_host": self.bytes_to_host,
            "bytes_dropped": self.bytes_dropped,
            "tx_dropped": self.tx_dropped,
            "rx_overruns": self.usart.overruns,
        }

    def close(self) -> None:
        """Release resources and detach from the USART."""
        with contextlib.suppress(ValueError):
            self.usart.tx_observers.remove(self._on_tx)

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class MemoryEndpoint:
    """The host side of a ``MemoryBridge`` (for in-process clients)."""

    def __init__(self, bridge: MemoryBridge) -> None:
        self._bridge = bridge
        self._rx = bytearray()
        self.on_byte: Callable[[int, int], None] | None = None
        """Called as ``on_byte(byte, cycle)`` when a byte arrives from the emulator."""

    def write(self, data: bytes) -> None:
        """Send bytes to the emulator; they enter its receiver at the current cycle,
        one frame time apart."""
        self._bridge._to_usart(bytes(data))

    def read(self, n: int = -1) -> bytes:
        """Bytes received from the emulator so far (up to ``n``), removed from the buffer."""
        if n < 0 or n >= len(self._rx):
            out = bytes(self._rx)
            self._rx.clear()
        else:
            out = bytes(self._rx[:n])
            del self._rx[:n]
        return out

    def in_waiting(self) -> int:
        return len(self._rx)


class MemoryBridge(Bridge):
    """An in-memory pair: ``bridge.host`` is the client's end. Deterministic."""

    def __init__(self, usart: Usart, host_baud: float | None = None) -> None:
        super().__init__(usart, host_baud)
        self.host = MemoryEndpoint(self)
        self._core = usart.core

    def _on_tx(self, byte: int) -> None:
        self.bytes_to_host += 1
        self.host._rx.append(byte)
        if self.host.on_byte is not None:
            self.host.on_byte(byte, self._core.now)


class _FdBridge(Bridge):
    """Shared logic of bridges on a non-blocking file descriptor: host input bounded by
    ``capacity`` bytes waiting for the line, the excess dropped (``overflow="drop"``)
    or left unread (``"block"``)."""

    def __init__(
        self,
        usart: Usart,
        host_baud: float | None = None,
        overflow: str = "drop",
        capacity: int = LINK_HOLD_BYTES,
    ) -> None:
        if overflow not in OVERFLOWS:
            raise BridgeError(f"overflow must be one of {OVERFLOWS}, not {overflow!r}")
        if capacity < 1:
            raise BridgeError(f"link capacity must be at least 1 byte, not {capacity}")
        super().__init__(usart, host_baud)
        self.overflow = overflow
        self.capacity = capacity
        self._out = bytearray()

    def _fd(self) -> int | None:
        raise NotImplementedError

    def _on_tx(self, byte: int) -> None:
        self.bytes_to_host += 1
        self._out.append(byte)
        if len(self._out) >= 64:
            self._flush()
            excess = len(self._out) - MAX_PENDING_TO_HOST
            if excess > 0:
                del self._out[:excess]
                self.tx_dropped += excess

    def _flush(self) -> None:
        fd = self._fd()
        if fd is None:
            self._out.clear()  # nobody listening: the bytes are gone, as on a real line
            return
        while self._out:
            try:
                n = os.write(fd, self._out)
            except BlockingIOError:
                return
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.EPIPE, errno.ECONNRESET):
                    self._out.clear()
                    self._disconnected()
                    return
                raise
            del self._out[:n]

    def _disconnected(self) -> None:
        pass

    def room(self) -> int:
        """Host bytes the link can still hold (``capacity`` minus those waiting)."""
        return max(0, self.capacity - self.usart.host_queued())

    def _read_into_usart(self, fd: int) -> bool:
        """Read what the host sent, within the link's bound; False if the other end went
        away."""
        block = self.overflow == "block"
        for _ in range(1 if block else MAX_READS_PER_POLL):
            room = self.room()
            if block and not room:
                return True  # left in the pty / socket: the writer is held back
            try:
                data = os.read(fd, min(room, READ_CHUNK_BYTES) if block else READ_CHUNK_BYTES)
            except BlockingIOError:
                return True
            except OSError as exc:
                if exc.errno in (errno.EIO, errno.ECONNRESET):
                    return False  # pty: no process has the slave open
                raise
            n = len(data)
            if not n:
                return False
            if n > room:
                self.bytes_dropped += n - room  # the link's buffer is full: lost, counted
                data = data[:room]
            if data:
                self._to_usart(data)
            if n < READ_CHUNK_BYTES:
                return True  # a short read: nothing more waiting
        return True


class PtyBridge(_FdBridge):
    """A virtual serial port: a pty in raw mode; ``path`` is the device to open
    (e.g. with pyserial), optionally reachable through a stable symlink ``link``."""

    def __init__(
        self,
        usart: Usart,
        link: str | Path | None = None,
        host_baud: float | None = None,
        overflow: str = "drop",
        capacity: int = LINK_HOLD_BYTES,
        take_over: bool = True,
    ) -> None:
        super().__init__(usart, host_baud, overflow, capacity)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.link: Path | None = None
        self.took_over: str | None = None
        """The live pty ``link`` pointed to before this bridge took it over, if any."""
        if link is not None:
            try:
                self.took_over = self._claim(Path(link), take_over)
            except (BridgeError, OSError) as exc:
                Bridge.close(self)
                self._close_fds()
                if isinstance(exc, BridgeError):
                    raise
                raise BridgeError(f"cannot create symlink {link}: {exc.strerror}") from None
            self.link = Path(link)

    def _claim(self, link: Path, take_over: bool) -> str | None:
        """Point ``link`` at this pty (atomically); return the live pty it pointed to."""
        previous = None
        if link.is_symlink():
            target = os.readlink(link)
            if os.path.exists(target) and Path(target).is_char_device():
                previous = target
        elif link.exists():
            raise BridgeError(f"{link} exists and is not a symlink; refusing to replace it")
        if previous is not None and not take_over:
            raise BridgeError(f"{link} points to {previous}, a live pty (another emulator?)")
        tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        os.symlink(self.path, tmp)
        try:
            os.replace(tmp, link)
        except OSError:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
        return previous

    def owns_link(self) -> bool:
        """True if ``link`` still points to this bridge's pty."""
        if self.link is None:
            return False
        try:
            return os.readlink(self.link) == self.path
        except OSError:
            return False

    def _fd(self) -> int | None:
        return self._master

    def poll(self) -> None:
        self._flush()
        self._read_into_usart(self._master)

    def _close_fds(self) -> None:
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def close(self) -> None:
        super().close()
        if self.owns_link():  # a newer emulator's link is left alone
            with contextlib.suppress(OSError):
                self.link.unlink()  # type: ignore[union-attr]
        self._close_fds()


class TcpBridge(_FdBridge):
    """A TCP server (one client at a time), bound to 127.0.0.1 unless told otherwise.
    ``port=0`` picks a free port (see ``.port``); pyserial URL ``socket://host:port``."""

    def __init__(
        self,
        usart: Usart,
        host: str = "127.0.0.1",
        port: int = 0,
        host_baud: float | None = None,
        overflow: str = "drop",
        capacity: int = LINK_HOLD_BYTES,
    ) -> None:
        super().__init__(usart, host_baud, overflow, capacity)
        try:
            self._server = socket.create_server((host, port))
        except OSError as exc:
            raise BridgeError(f"cannot listen on {host}:{port}: {exc.strerror}") from None
        self._server.setblocking(False)
        self.host, self.port = self._server.getsockname()[:2]
        self._client: socket.socket | None = None

    @property
    def url(self) -> str:
        """pyserial URL of this bridge."""
        return f"socket://{self.host}:{self.port}"

    def _fd(self) -> int | None:
        return self._client.fileno() if self._client is not None else None

    def _disconnected(self) -> None:
        if self._client is not None:
            with contextlib.suppress(OSError):
                self._client.close()
        self._client = None

    def poll(self) -> None:
        if self._client is None:
            try:
                conn, _addr = self._server.accept()
            except BlockingIOError:
                conn = None
            if conn is not None:
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._client = conn
        self._flush()
        if self._client is not None and not self._read_into_usart(self._client.fileno()):
            self._disconnected()

    def close(self) -> None:
        super().close()
        self._disconnected()
        with contextlib.suppress(OSError):
            self._server.close()


def run_paced(
    mcu: object,
    seconds: float | None,
    bridges: Iterable[Bridge] = (),
    speed: float | None = 1.0,
    chunk_cycles: int = DEFAULT_CHUNK_CYCLES,
    should_stop: Callable[[], bool] | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Run ``mcu`` for ``seconds`` of emulated time (None: until ``should_stop()``).

    ``speed``: emulated seconds per wall second (1.0 = real time), or None for as fast as
    possible. Returns the number of cycles run. ``clock`` and ``sleep`` are injectable
    for tests.
    """
    if speed is not None and not speed > 0:
        raise ValueError(f"speed must be positive or None, not {speed}")
    if chunk_cycles <= 0:
        raise ValueError("chunk_cycles must be positive")
    bridges = list(bridges)
    start_cycle = mcu.cycles  # type: ignore[attr-defined]
    end = None if seconds is None else start_cycle + round(seconds * io.F_CPU)
    wall0 = clock()
    while True:
        now = mcu.cycles  # type: ignore[attr-defined]
        if end is not None and now >= end:
            break
        if should_stop is not None and should_stop():
            break
        for b in bridges:
            b.poll()
        target = now + chunk_cycles if end is None else min(now + chunk_cycles, end)
        mcu.run_until(target)  # type: ignore[attr-defined]
        if speed is not None:
            due = wall0 + (target - start_cycle) / (io.F_CPU * speed)
            lag = due - clock()
            if lag > 0:
                sleep(lag)
    for b in bridges:
        b.poll()
    return mcu.cycles - start_cycle  # type: ignore[attr-defined]
