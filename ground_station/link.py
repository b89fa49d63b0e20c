"""The serial link to a FlightCtrl: open by URL, decode, dispatch, keep alive, reconnect.

Information
-----------
The FlightCtrl speaks MikroKopter frames on USART0 at 57,600 baud, 8N1. On the
Mac side the port may be a USB serial adapter (``/dev/ttyUSB0``), the emulator's
virtual serial port (``/dev/pts/N`` or a stable symlink), a TCP bridge
(``socket://localhost:PORT``) or an in-memory loop (``loop://``): pyserial hides
them all behind :func:`serial.serial_for_url`, so the link takes any of them.

What the link adds on top of the port:

* decoding (:class:`protocol.framing.FrameDecoder`) and typed dispatch: every
  frame received is parsed with :func:`protocol.messages.parse_frame` and handed
  to the handlers registered for its command letter;
* timestamps: each chunk read is stamped with the link's clock (ns since the
  link was created) and, when a capture is attached, recorded with its
  direction (everything received and everything sent);
* the debug subscription: the FlightCtrl stops the DebugOut stream 4 s after
  the last 'd', so while subscribed the link renews it every
  :data:`RENEW_INTERVAL_S` (a quarter of the lapse);
* survival: a port that vanishes (adapter unplugged, emulator stopped) or a peer
  that restarts does not end the session. The link says so on its status
  callback, retries the port every :data:`RECONNECT_INTERVAL_S`, and when it is
  back renews the subscription at once.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import serial

from ground_station.capture import CaptureWriter, Direction
from ground_station.debugstream import TimedDecoder
from protocol.framing import ADDR_FC, BAUD_NOMINAL, Frame, encode_frame
from protocol.messages import FROM_FC, Message, MessageError, build_payload, parse_frame

#: 'f' adapt value that leaves the FlightCtrl's adaptation switch unchanged.
FTC_ADAPT_UNCHANGED = 255
#: The FlightCtrl drops a debug subscription this long after the last 'd' (s).
DEBUG_LAPSE_S = 4.0
#: How often the link renews an active debug subscription (s): well inside the lapse.
RENEW_INTERVAL_S = 1.0
#: Time between attempts to reopen a vanished port (s).
RECONNECT_INTERVAL_S = 0.5
#: Silence on an active subscription after which the link reports the peer as quiet (s).
SILENCE_REPORT_S = 2.0
#: Longest a single read blocks waiting for the first byte (s).
READ_TIMEOUT_S = 0.05


class LinkError(Exception):
    """The link cannot do what was asked (port cannot be opened, no answer, ...)."""


@dataclass(frozen=True, slots=True)
class Received:
    """A frame received from the FlightCtrl, at ``t_ns`` ns after the link started.

    ``message`` is the typed record, or ``None`` when the frame's command is
    unknown or its payload does not fit the layout (``error`` says why).
    """

    t_ns: int
    frame: Frame
    message: Message | None
    error: str | None = None


Handler = Callable[[Received], None]


def _stderr_status(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


class Link:
    """A MikroKopter serial link over any pyserial URL or device path."""

    def __init__(
        self,
        url: str,
        *,
        baud: int = BAUD_NOMINAL,
        checksum: str = "mk",
        capture: CaptureWriter | None = None,
        reconnect: bool = True,
        status: Callable[[str], None] = _stderr_status,
        clock: Callable[[], int] = time.monotonic_ns,
        address: int = ADDR_FC,
        read_timeout_s: float = READ_TIMEOUT_S,
    ) -> None:
        self.url = url
        self.read_timeout_s = read_timeout_s
        """Longest a poll waits for the first byte, s (``fcgs vision`` polls at 1 ms)."""
        self.baud = baud
        self.checksum = checksum
        self.capture = capture
        self.reconnect = reconnect
        self.status = status
        self.address = address
        self._clock = clock
        self._t0 = clock()
        self._port: serial.SerialBase | None = None
        self._rx = TimedDecoder(Direction.RX, checksum)
        self._handlers: dict[str, list[Handler]] = defaultdict(list)
        self._any_handlers: list[Handler] = []
        self._debug_interval: int | None = None  # 10 ms units while subscribed
        self._ftc_interval: int | None = None  # 'f' (FtcStatus), 10 ms units while subscribed
        self._last_ftc_renew_ns = 0
        self._last_renew_ns = 0
        self._last_rx_ns = 0
        self._quiet_reported = False
        self._lost_since_ns: int | None = None
        self._next_retry_ns = 0
        #: times the port vanished, and times it came back
        self.disconnects = 0
        self.reconnects = 0
        #: frames whose payload did not fit their message layout (or unknown command)
        self.message_errors = 0
        self.frames_sent = 0

    # -- time -------------------------------------------------------------

    def now_ns(self) -> int:
        """Nanoseconds since the link was created (the clock of every timestamp)."""
        return self._clock() - self._t0

    # -- port -------------------------------------------------------------

    def _open_port(self) -> serial.SerialBase:
        return serial.serial_for_url(self.url, baudrate=self.baud, timeout=self.read_timeout_s)

    def open(self) -> Link:
        """Open the port; :class:`LinkError` with the reason when it cannot be."""
        try:
            self._port = self._open_port()
        except (serial.SerialException, OSError, ValueError) as exc:
            raise LinkError(f"cannot open {self.url}: {_reason(exc)}") from exc
        self._last_rx_ns = self.now_ns()
        return self

    def close(self) -> None:
        port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                port.close()

    def __enter__(self) -> Link:
        return self.open() if self._port is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self._port is not None

    @property
    def counters(self) -> dict[str, int]:
        """Decoder counters plus the link's own (disconnects, reconnects, message errors)."""
        c = self._rx.counters.as_dict()
        c.update(
            disconnects=self.disconnects,
            reconnects=self.reconnects,
            message_errors=self.message_errors,
            frames_sent=self.frames_sent,
        )
        return c

    def _lost(self, exc: BaseException) -> None:
        self.close()
        if not self.reconnect:
            raise LinkError(f"{self.url}: port lost: {_reason(exc)}") from exc
        self.disconnects += 1
        now = self.now_ns()
        self._lost_since_ns = now
        self._next_retry_ns = now + int(RECONNECT_INTERVAL_S * 1e9)
        self._rx.decoder.reset()
        self.status(f"link: {self.url} lost ({_reason(exc)}); reconnecting")

    def _try_reconnect(self) -> bool:
        now = self.now_ns()
        if now < self._next_retry_ns:
            time.sleep(min(READ_TIMEOUT_S, (self._next_retry_ns - now) / 1e9))
            return False
        try:
            self._port = self._open_port()
        except (serial.SerialException, OSError, ValueError):
            self._next_retry_ns = now + int(RECONNECT_INTERVAL_S * 1e9)
            return False
        away = (now - (self._lost_since_ns or now)) / 1e9
        self._lost_since_ns = None
        self.reconnects += 1
        self._last_rx_ns = now
        self._quiet_reported = False
        self.status(f"link: {self.url} back after {away:.1f} s")
        if self._debug_interval is not None:
            self._renew()
        if self._ftc_interval is not None:
            self._renew_ftc()
        return True

    # -- sending ----------------------------------------------------------

    def send(self, command: str, payload: bytes = b"", address: int | None = None) -> bool:
        """Send one frame; False when the port is down (the frame is not queued)."""
        frame = encode_frame(
            self.address if address is None else address, command, payload, self.checksum
        )
        return self.send_raw(frame)

    def send_message(self, command: str, address: int | None = None, **fields: Any) -> bool:
        """Send ``command`` built from its fields (see :mod:`protocol.messages`)."""
        return self.send(command, build_payload(command, fields), address)

    def send_raw(self, data: bytes) -> bool:
        """Write bytes as they are (recorded as TX in the capture)."""
        if self._port is None:
            return False
        try:
            self._port.write(data)
            self._port.flush()
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return False
        if self.capture is not None:
            self.capture.write(Direction.TX, data, self.now_ns())
        self.frames_sent += 1
        return True

    # -- receiving ----------------------------------------------------------

    def on(self, command: str | None, handler: Handler) -> None:
        """Call ``handler`` for every frame of ``command`` (``None``: every frame)."""
        if command is None:
            self._any_handlers.append(handler)
        else:
            self._handlers[command].append(handler)

    def poll(self) -> list[Received]:
        """Read what the port has (waiting at most :data:`READ_TIMEOUT_S`), decode, dispatch.

        Also renews the debug subscription when due and handles reconnection;
        never raises for a vanished port when ``reconnect`` is on.
        """
        if self._port is None:
            if not self.reconnect:
                raise LinkError(f"{self.url} is not open")
            if not self._try_reconnect():
                return []
        self._keepalive()
        port = self._port
        if port is None:
            return []
        try:
            data = port.read(1)
            if data:
                waiting = port.in_waiting
                if waiting:
                    data += port.read(waiting)
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return []
        if not data:
            self._check_quiet()
            return []
        t_ns = self.now_ns()
        if self.capture is not None:
            self.capture.write(Direction.RX, data, t_ns)
        out: list[Received] = []
        for tf in self._rx.feed(t_ns, data):
            out.append(self._typed(tf.t_ns, tf.frame))
        if out:
            self._last_rx_ns = t_ns
            if self._quiet_reported:
                self._quiet_reported = False
                self.status(f"link: {self.url} receiving again")
        for rec in out:
            for h in self._handlers.get(rec.frame.command, ()):
                h(rec)
            for h in self._any_handlers:
                h(rec)
        return out

    def _typed(self, t_ns: int, frame: Frame) -> Received:
        try:
            return Received(t_ns, frame, parse_frame(frame, FROM_FC))
        except MessageError as exc:
            self.message_errors += 1
            return Received(t_ns, frame, None, str(exc))

    def _check_quiet(self) -> None:
        if self._debug_interval is None or self._quiet_reported:
            return
        quiet = (self.now_ns() - self._last_rx_ns) / 1e9
        if quiet >= SILENCE_REPORT_S:
            self._quiet_reported = True
            self.status(f"link: nothing received from {self.url} for {quiet:.1f} s; still trying")

    # -- requests and subscriptions -----------------------------------------

    def request(
        self,
        command: str,
        payload: bytes,
        answer: str,
        *,
        timeout_s: float = 1.0,
        attempts: int = 3,
        accept: Callable[[Received], bool] | None = None,
    ) -> Received:
        """Send ``command`` and wait for a frame of ``answer`` (retrying ``attempts`` times).

        ``accept`` narrows which answers count (e.g. the label of one index).
        Raises :class:`LinkError` when no answer arrives.
        """
        for _ in range(attempts):
            self.send(command, payload)
            deadline = self.now_ns() + int(timeout_s * 1e9)
            while self.now_ns() < deadline:
                for rec in self.poll():
                    if (
                        rec.frame.command == answer
                        and rec.message is not None
                        and (accept is None or accept(rec))
                    ):
                        return rec
        raise LinkError(
            f"no '{answer}' answer from {self.url} to '{command}'"
            f" ({attempts} attempts, {timeout_s:g} s each)"
        )

    def version(self, timeout_s: float = 1.0) -> Message:
        """The FlightCtrl's version answer ('v' -> 'V')."""
        rec = self.request("v", b"", "V", timeout_s=timeout_s)
        assert rec.message is not None
        return rec.message

    def fetch_labels(self, count: int = 32, timeout_s: float = 0.5) -> list[str]:
        """The labels of debug channels 0..count-1 ('a' -> 'A', one request each)."""
        labels: list[str] = []
        for i in range(count):
            rec = self.request(
                "a",
                build_payload("a", index=i),
                "A",
                timeout_s=timeout_s,
                accept=lambda r, i=i: r.message is not None and r.message.index == i,
            )
            assert rec.message is not None
            labels.append(rec.message.label)
        return labels

    def subscribe_debug(self, interval_10ms: int) -> None:
        """Subscribe to DebugOut every ``interval_10ms`` x 10 ms and keep it alive."""
        if not 1 <= interval_10ms <= 255:
            raise ValueError(f"debug interval {interval_10ms} outside 1..255 (x 10 ms)")
        self._debug_interval = interval_10ms
        self._renew()

    def unsubscribe_debug(self) -> None:
        """Stop renewing and ask the FlightCtrl to stop the stream ('d' with 0)."""
        self._debug_interval = None
        self.send("d", build_payload("d", interval=0))

    def subscribe_ftc(self, interval_10ms: int) -> None:
        """Subscribe to FtcStatus ('F') every ``interval_10ms`` x 10 ms and keep it alive
        (the 'f' it sends leaves the FlightCtrl's adaptation switch as it is)."""
        if not 1 <= interval_10ms <= 255:
            raise ValueError(f"FTC interval {interval_10ms} outside 1..255 (x 10 ms)")
        self._ftc_interval = interval_10ms
        self._renew_ftc()

    def unsubscribe_ftc(self) -> None:
        """Stop renewing and ask the FlightCtrl to stop the 'F' stream."""
        self._ftc_interval = None
        self.send("f", build_payload("f", interval=0, adapt=FTC_ADAPT_UNCHANGED))

    def _renew_ftc(self) -> None:
        assert self._ftc_interval is not None
        self._last_ftc_renew_ns = self.now_ns()
        self.send("f", build_payload("f", interval=self._ftc_interval, adapt=FTC_ADAPT_UNCHANGED))

    def _renew(self) -> None:
        assert self._debug_interval is not None
        self._last_renew_ns = self.now_ns()
        self.send("d", build_payload("d", interval=self._debug_interval))

    def _keepalive(self) -> None:
        period = int(RENEW_INTERVAL_S * 1e9)
        if self._ftc_interval is not None and self.now_ns() - self._last_ftc_renew_ns >= period:
            self._renew_ftc()
        if self._debug_interval is None:
            return
        if self.now_ns() - self._last_renew_ns >= period:
            self._renew()


#: pyserial's message when a read finds the port readable but gets no bytes:
#: for a pty or USB adapter that is the other end closing or unplugging.
_PYSERIAL_NO_DATA = "device reports readiness to read but returned no data"


def _reason(exc: BaseException) -> str:
    """The useful part of a pyserial / OS error message.

    pyserial's guess "(device disconnected or multiple access on port?)" is
    replaced by what it nearly always means here: the other end went away.
    """
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    text = str(exc) or type(exc).__name__
    if _PYSERIAL_NO_DATA in text:
        return "the device disconnected (readable, but no data)"
    return text.split(": ", 1)[-1] if text.startswith("[Errno") else text


def interval_for_rate(rate_hz: float) -> int:
    """The 'd' interval (10 ms units, 1..255) closest to ``rate_hz`` frames per second."""
    if not rate_hz > 0:
        raise ValueError(f"rate {rate_hz} Hz must be positive")
    return max(1, min(255, round(100.0 / rate_hz)))
