"""Re-emit recorded serial bytes on a new virtual serial port, with the recorded timing.

Information
-----------
``fcgs replay CAPTURE --to-pty`` lets any serial tool consume a recorded flight
as if it were live. The emitter opens a pty pair, publishes the slave path
(optionally through a stable symlink), waits until a client has the slave open
(the master reports hang-up while no one does), lets it settle for
:data:`SETTLE_S` (opening a port flushes its input), then writes every RX record
of the capture at its recorded time, scaled by the speed factor, relative to
the first record. To hit each instant closely it sleeps until
:data:`SPIN_S` before the deadline and then polls the clock. A pty has no baud
rate: bytes arrive as soon as they are written, so the recorded timing is the
whole story. If the client closes the port, emission stops and says so.

Answers (``respond``): a replay that only talks one way cannot serve a tool
that first asks the board who it is (``fcgs log`` fetches the 32 debug
labels with 'a' before it logs). :class:`CaptureAnswers` holds the capture's
own answer frames ('A' per label index, the last 'V') and answers the
matching requests ('a' with that index, 'v') with them, byte for byte as
recorded. While emitting and lingering the emitter reads what the client
sends and writes the answers between frames of the replayed stream, never
inside one. A request the capture holds no answer for goes unanswered (a
tool then times out as with a board that does not answer), counted in
:attr:`CaptureAnswers.unanswered`.
"""

from __future__ import annotations

import contextlib
import os
import select
import time
import tty
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from protocol.framing import END, START, Frame, FrameDecoder, encode_frame

#: How long before a record's deadline the emitter stops sleeping and spins (s).
SPIN_S = 0.002
#: Pause between a client opening the port and the first byte (s). Opening a
#: serial port configures it and flushes its input (pyserial does both), so
#: bytes written in that instant would be lost.
SETTLE_S = 0.25


class CaptureAnswers:
    """The answers a capture holds for the label ('a') and version ('v') requests.

    ``frames``: the capture's received (FlightCtrl -> host) frames in order; the
    last 'A' frame of each label index and the last 'V' frame are kept, encoded
    again exactly as received (address, command and padded payload).
    """

    def __init__(self, frames: Iterable[Frame]) -> None:
        self.labels: dict[int, bytes] = {}
        """Label index -> the recorded 'A' frame's bytes."""
        self.version: bytes | None = None
        """The recorded 'V' frame's bytes, if the capture has one."""
        for f in frames:
            if f.command == "A" and f.payload:
                self.labels[f.payload[0]] = encode_frame(f.address, "A", f.payload)
            elif f.command == "V":
                self.version = encode_frame(f.address, "V", f.payload)
        self._dec = FrameDecoder()
        self.answered = 0
        self.unanswered = 0

    def __bool__(self) -> bool:
        return bool(self.labels) or self.version is not None

    def __call__(self, data: bytes) -> bytes:
        """Bytes the client sent -> the answers to its complete requests (maybe none)."""
        out = bytearray()
        for f in self._dec.feed(data):
            answer: bytes | None = None
            if f.command == "a":
                answer = self.labels.get(f.payload[0]) if f.payload else None
            elif f.command == "v":
                answer = self.version
            else:
                continue  # 'd' and the rest: the replay's stream is what it is
            if answer is None:
                self.unanswered += 1
            else:
                self.answered += 1
                out += answer
        return bytes(out)


Responder = Callable[[bytes], bytes]
"""``respond(client_bytes) -> answer_bytes``: what a replay says back (see above)."""


class ReemitError(Exception):
    """The virtual port cannot be created or published."""


@dataclass(slots=True)
class EmitReport:
    """What an emission did: records and bytes written, and how late each write was.

    ``late_ns[i]``: nanoseconds between record ``i``'s due instant and the end
    of its write (when its bytes were available to the client).
    """

    records: int = 0
    bytes: int = 0
    late_ns: list[int] = field(default_factory=list)
    #: the emitter's clock at the end of each write (ns)
    written_ns: list[int] = field(default_factory=list)
    client_closed: bool = False

    @property
    def max_late_ns(self) -> int:
        return max(self.late_ns, default=0)


class PtyEmitter:
    """A pty whose slave side (``path``) a client opens; bytes are written to the master."""

    def __init__(self, link: str | os.PathLike[str] | None = None) -> None:
        self._master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)  # the master now reports hang-up until a client opens the slave
        self._poll = select.poll()
        self._poll.register(self._master, select.POLLHUP)
        self._readable = select.poll()
        self._readable.register(self._master, select.POLLIN)
        self._mid_frame = False
        """The replayed stream so far ends inside a frame (answers must wait)."""
        self._answers = bytearray()
        self.link: Path | None = None
        if link is not None:
            self._publish(Path(link))

    def _publish(self, link: Path) -> None:
        if link.is_symlink():
            link.unlink()
        elif link.exists():
            self.close()
            raise ReemitError(f"--link {link} exists and is not a symlink; not replacing it")
        try:
            link.symlink_to(self.path)
        except OSError as exc:
            self.close()
            raise ReemitError(f"cannot create --link {link}: {exc.strerror or exc}") from exc
        self.link = link

    def client_present(self) -> bool:
        """True while some process has the slave side open."""
        return not any(ev & select.POLLHUP for _fd, ev in self._poll.poll(0))

    def wait_for_client(self, timeout_s: float | None = None, settle_s: float = SETTLE_S) -> bool:
        """Block until a client opens the port (or ``timeout_s`` passes).

        Returns ``settle_s`` after the client appeared, once it has had time to
        configure the port and flush its input.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self.client_present():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        time.sleep(settle_s)
        return True

    def _serve(self, respond: Responder | None, wait_s: float = 0.0) -> None:
        """Answer what the client sent (waiting up to ``wait_s`` for it); the answers go
        out at once unless the replayed stream is inside a frame."""
        if respond is None:
            if wait_s > 0:
                time.sleep(wait_s)
            return
        deadline = time.monotonic() + wait_s
        while True:
            left = deadline - time.monotonic()
            if not self._readable.poll(max(0, int(left * 1000))):
                if left <= 0:
                    break
                continue
            try:
                data = os.read(self._master, 4096)
            except OSError:  # EIO: no client has the slave open
                break
            if not data:
                break
            self._answers += respond(data)
            if time.monotonic() >= deadline:
                break
        if self._answers and not self._mid_frame:
            data, self._answers = bytes(self._answers), bytearray()
            with contextlib.suppress(OSError):
                self._write_all(data)

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._master, view)
            view = view[n:]

    def _track_frames(self, data: bytes) -> None:
        start, end = data.rfind(bytes([START])), data.rfind(bytes([END]))
        if start >= 0 or end >= 0:
            self._mid_frame = start > end

    def emit(
        self,
        chunks: Iterable[tuple[int, bytes]],
        speed: float = 1.0,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
        respond: Responder | None = None,
    ) -> EmitReport:
        """Write each ``(t_ns, data)`` at ``(t_ns - t_first) / speed`` after the first.

        ``clock`` (monotonic ns) and ``sleep`` (s) are the time sources; the
        emitter sleeps until :data:`SPIN_S` before each due instant, then polls
        ``clock`` until the instant arrives. With ``respond``, the sleeps are
        spent reading the client's requests and writing ``respond``'s answers.
        """
        if not speed > 0:
            raise ValueError(f"speed {speed} must be positive")
        report = EmitReport()
        start = None
        first_t = 0
        spin_ns = int(SPIN_S * 1e9)
        for t_ns, data in chunks:
            now = clock()
            if start is None:
                start, first_t = now, t_ns
            due = start + int((t_ns - first_t) / speed)
            if due - now > spin_ns:
                if respond is None:
                    sleep((due - now - spin_ns) / 1e9)
                else:
                    self._serve(respond, (due - now - spin_ns) / 1e9)
            elif respond is not None:
                self._serve(respond)
            while clock() < due:
                pass
            if not self.client_present():
                report.client_closed = True
                break
            try:
                self._write_all(data)
                self._track_frames(data)
            except OSError:
                report.client_closed = True
                break
            done = clock()
            report.written_ns.append(done)
            report.late_ns.append(done - due)
            report.records += 1
            report.bytes += len(data)
        return report

    def linger(self, timeout_s: float = 2.0, respond: Responder | None = None) -> None:
        """Keep the port open until the client closes it or ``timeout_s`` passes
        (answering it meanwhile, with ``respond``).

        Closing the master hangs the slave up, and a client may not have read
        the last bytes yet; a pty offers no way to ask how much is unread.
        """
        self._mid_frame = False  # the stream is over: a cut-off frame stays cut off
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.client_present():
            self._serve(respond, 0.02)

    def close(self) -> None:
        if self.link is not None:
            with contextlib.suppress(OSError):
                if self.link.is_symlink():
                    self.link.unlink()
            self.link = None
        if self._master >= 0:
            with contextlib.suppress(OSError):
                os.close(self._master)
            self._master = -1

    def __enter__(self) -> PtyEmitter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
