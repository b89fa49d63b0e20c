"""Talk to the AVR harness (``firmware/avr/harness.c``) running on simavr.

The host runner ``hexamac_simavr`` executes the harness ELF on simavr's
ATmega1284p core at 20 MHz and joins the AVR's USART0 to its stdin/stdout;
this module frames requests and replies on that byte stream:

    request: 0xA5 kind len_lo len_hi payload[len] sum
    reply:   0x5A status len_lo len_hi payload[len] sum

``sum`` makes the 8-bit sum of everything after the sync byte zero. Requests
can be pipelined (:meth:`AvrHarness.call_many`): a writer thread keeps the
AVR's receive side busy while replies are read, so the AVR never waits for
the host between vectors.
"""

from __future__ import annotations

import contextlib
import struct
import subprocess
import tempfile
import threading
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from emulator.testbed.avr.build import build_runner

SYNC_REQUEST = 0xA5
SYNC_REPLY = 0x5A

#: reply status codes (harness.c HS_*)
STATUS_NAMES: dict[int, str] = {
    0: "ok",
    1: "bad checksum",
    2: "request too long",
    3: "unknown request",
    4: "bad length",
    5: "bad argument",
    6: "harness built without the law",
    7: "reply buffer full",
}


class HarnessError(RuntimeError):
    """The harness refused a request, or the simulation stopped."""


class HarnessRefused(HarnessError):
    """The harness answered a request with an error status."""

    def __init__(self, kind: str, status: int):
        self.kind = kind
        self.status = status
        super().__init__(
            f"harness refused request {kind!r}: {STATUS_NAMES.get(status, f'status {status}')}"
        )


def frame_request(kind: str, payload: bytes = b"") -> bytes:
    """The bytes of one request."""
    if len(kind) != 1:
        raise ValueError("request kind is one character")
    n = len(payload)
    if n > 0xFFFF:
        raise ValueError("request payload longer than 65535 bytes")
    body = bytes((ord(kind), n & 0xFF, n >> 8)) + payload
    return bytes((SYNC_REQUEST,)) + body + bytes(((-sum(body)) & 0xFF,))


@dataclass(frozen=True)
class HarnessInfo:
    """What the harness reports about itself (request 'I')."""

    version: int
    have_law: bool
    sizeof_inputs: int  # bytes
    sizeof_state: int  # bytes
    sizeof_outputs: int  # bytes
    timer_overhead_cycles: int  # start+stop of TIMER1, subtracted from every count
    overflow_cost_cycles: int  # one TIMER1_OVF interrupt, subtracted per overflow
    request_max: int  # bytes
    decoder_buffer_max: int  # bytes


class AvrHarness:
    """A harness ELF running on simavr, answering requests over its USART0.

    Use as a context manager. ``max_cycles`` (0 = none) stops a runaway AVR.
    """

    def __init__(self, elf: Path, *, runner: Path | None = None, max_cycles: int = 0):
        self.elf = Path(elf)
        exe = runner or build_runner()
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 (closed in close())
        cmd = [str(exe), str(self.elf)]
        if max_cycles:
            cmd.append(str(int(max_cycles)))
        self._proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, bufsize=0
        )
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._in = self._proc.stdin
        self._out = self._proc.stdout
        self._lock = threading.Lock()
        try:
            self.info = self._read_info()
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> AvrHarness:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """End the simulation (closing stdin lets the runner exit when the AVR is idle)."""
        if self._proc.poll() is None:
            with contextlib.suppress(BrokenPipeError):
                self._in.close()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._out.close()
        self._stderr.close()

    # -- wire -------------------------------------------------------------

    def _stderr_text(self) -> str:
        try:
            self._stderr.seek(0)
            return self._stderr.read().decode(errors="replace").strip()[-2000:]
        except ValueError:
            return ""

    def _read_exact(self, n: int) -> bytes:
        chunks: list[bytes] = []
        left = n
        while left:
            b = self._out.read(left)
            if not b:
                self._proc.wait(timeout=10)
                raise HarnessError(
                    f"simavr runner ended (exit {self._proc.returncode}) mid-reply: "
                    f"{self._stderr_text() or 'no message'}"
                )
            chunks.append(b)
            left -= len(b)
        return b"".join(chunks)

    def _read_reply(self, kind: str) -> bytes:
        head = self._read_exact(4)
        if head[0] != SYNC_REPLY:
            raise HarnessError(f"reply to {kind!r} starts with 0x{head[0]:02x}, not 0x5a")
        status = head[1]
        n = head[2] | head[3] << 8
        rest = self._read_exact(n + 1)
        if (sum(head[1:]) + sum(rest)) & 0xFF:
            raise HarnessError(f"reply to {kind!r} fails its checksum")
        if status:
            raise HarnessRefused(kind, status)
        return rest[:-1]

    def _write(self, data: bytes) -> None:
        try:
            self._in.write(data)
        except BrokenPipeError:
            self._proc.wait(timeout=10)
            raise HarnessError(
                f"simavr runner ended (exit {self._proc.returncode}): "
                f"{self._stderr_text() or 'no message'}"
            ) from None

    def call(self, kind: str, payload: bytes = b"") -> bytes:
        """Send one request and return its reply payload."""
        with self._lock:
            self._write(frame_request(kind, payload))
            return self._read_reply(kind)

    def call_many(self, requests: Iterable[tuple[str, bytes]]) -> list[bytes]:
        """Pipeline requests; return every reply payload, in order.

        A writer thread streams the requests while replies are read, so the
        pipes never fill up in both directions at once. Every reply is read
        before returning, so the stream stays in step even when one request
        is refused; the first refusal is then raised.
        """
        reqs = list(requests)
        blob = b"".join(frame_request(k, p) for k, p in reqs)
        failure: list[BaseException] = []

        def writer() -> None:
            try:
                step = 1 << 16
                for i in range(0, len(blob), step):
                    self._in.write(blob[i : i + step])
            except BaseException as exc:  # reported below
                failure.append(exc)

        out: list[bytes] = []
        refused: HarnessRefused | None = None
        with self._lock:
            t = threading.Thread(target=writer, daemon=True)
            t.start()
            try:
                for k, _ in reqs:
                    try:
                        out.append(self._read_reply(k))
                    except HarnessRefused as exc:
                        refused = refused or exc
                        out.append(b"")
            finally:
                t.join()
        if failure:
            raise HarnessError(f"writing requests failed: {failure[0]}")
        if refused is not None:
            raise refused
        return out

    def _read_info(self) -> HarnessInfo:
        raw = self.call("I")
        vals = struct.unpack("<BBHHHHHHH", raw)
        return HarnessInfo(vals[0], bool(vals[1]), *vals[2:])

    # -- requests ---------------------------------------------------------

    def delay_cycles(self, which: int) -> int:
        """Measured cycles of the harness's fixed delays (1000, 100000, 300000 cycles)."""
        return struct.unpack("<I", self.call("T", bytes((which,))))[0]

    # -- law gains ---------------------------------------------------------

    def set_gains(self, pcts: Iterable[int]) -> tuple[bytes, int]:
        """``law_set_gains`` on the AVR with the gain percentages ``pcts`` (each 0..255 on
        the wire; the law refuses over 200: :class:`HarnessRefused`): the ``law_gains_t``
        image it holds now and the call's cycles. The table stays for the next law steps."""
        raw = self.call("k", bytes(pcts))
        return raw[:-4], struct.unpack_from("<I", raw, len(raw) - 4)[0]

    # -- MK codec -----------------------------------------------------------

    def encode_request(
        self, address: int, command: str, payload: bytes, checksum: str = "mk"
    ) -> tuple[str, bytes]:
        """The request that makes the AVR encode one frame (see :meth:`encode`)."""
        if not 0 <= address <= 255 or len(command) != 1 or ord(command) > 255:
            raise ValueError("address and command must each fit one byte")
        return "E", bytes((address, ord(command), CHECKSUM_CODES[checksum])) + payload

    def encode(
        self, address: int, command: str, payload: bytes, checksum: str = "mk"
    ) -> tuple[bytes, int]:
        """The AVR's ``mk_encode`` frame and its cycle count.

        Raises :class:`HarnessRefused` (status "bad argument") when the C
        encoder rejects the arguments.
        """
        raw = self.call(*self.encode_request(address, command, payload, checksum))
        return raw[4:], struct.unpack_from("<I", raw)[0]

    def decoder_reset(self, checksum: str = "mk", max_frame_bytes: int = 512) -> None:
        """Start a fresh AVR decoder (counters zero) with this checksum and frame limit."""
        self.call("R", struct.pack("<BH", CHECKSUM_CODES[checksum], max_frame_bytes))

    def decoder_feed(self, data: bytes) -> DecodeResult:
        """Feed bytes to the AVR decoder one at a time; frames they completed, counters, cycles."""
        if len(data) > self.info.request_max:
            raise ValueError(f"feed at most {self.info.request_max} bytes per call")
        return parse_decode_reply(self.call("F", data))


#: checksum name (protocol.framing) -> harness code (enum mk_checksum)
CHECKSUM_CODES: dict[str, int] = {"mk": 0, "crc16": 1}

#: mk_counters_t members, in order (the names of protocol.framing.DecoderCounters)
COUNTER_NAMES: tuple[str, ...] = (
    "frames",
    "checksum_errors",
    "overlong",
    "malformed",
    "truncated",
    "garbage_bytes",
    "bytes",
)


@dataclass(frozen=True)
class DecodeResult:
    """What one 'F' request returned."""

    frames: list[tuple[int, str, bytes]]  # (address, command, payload incl. padding)
    counters: dict[str, int]
    cycles: int  # sum over the bytes of mk_decoder_feed's cycles


def parse_decode_reply(raw: bytes) -> DecodeResult:
    cycles, n = struct.unpack_from("<IH", raw)
    pos = 6
    frames: list[tuple[int, str, bytes]] = []
    for _ in range(n):
        addr, cmd, plen = struct.unpack_from("<BBH", raw, pos)
        pos += 4
        frames.append((addr, chr(cmd), raw[pos : pos + plen]))
        pos += plen
    vals = struct.unpack_from("<7I", raw, pos)
    if pos + 28 != len(raw):
        raise HarnessError("decoder reply has the wrong length")
    return DecodeResult(frames, dict(zip(COUNTER_NAMES, vals, strict=True)), cycles)
