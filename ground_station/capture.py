"""Durable captures of a serial link: append-only, timestamped, CRC-protected records.

Information
-----------
A capture keeps every byte that crossed the link, in the order and at the time it
was seen, so that a flight can be decoded, plotted or re-emitted later exactly as
it happened. The byte-by-byte layout is documented in ``docs/capture.md``; in
short::

    file   = header record*
    header = magic(8) version:u16 header_len:u16 baud:u32 start_unix_ns:i64
             reserved:u32 crc32:u32                                (32 bytes)
    record = sync(2) direction:u8 flags:u8 t_ns:u64 length:u32 data[length]
             crc32:u32                                  (20 bytes + data)

All integers are little endian; CRC-32 is the ISO-HDLC CRC-32 (as zlib and
Ethernet), computed with :func:`zlib.crc32` over every preceding byte of the
header or record (crcmod's "crc-32" is the same function; a test checks). ``t_ns`` is nanoseconds since the capture started (monotonic clock);
``start_unix_ns`` is the wall-clock start (Unix epoch, nanoseconds).

Design: the writer flushes every record, so a capture cut off by power loss or
``kill -9`` loses at most the record being written. The reader never trusts a
length field it has not verified with the record's CRC: at any position where a
valid record does not start, it scans forward for the next sync marker that
begins a record whose CRC verifies, and reports the skipped byte range and why.
"""

from __future__ import annotations

import bisect
import contextlib
import enum
import gc
import io
import os
import stat
import struct
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import BinaryIO, NamedTuple

#: First 8 bytes of every capture file. The non-ASCII first byte and the CR LF
#: pair (as in PNG) make a capture unmistakable for raw serial text and expose
#: text-mode line-ending conversion.
CAPTURE_MAGIC = b"\x89HXCAP\r\n"
#: Format version written by this module (the reader accepts this version only).
CAPTURE_VERSION = 1
#: Nominal line rate recorded in the header (bit/s): the MikroKopter link.
NOMINAL_BAUD = 57_600
#: Bits on the line per byte at 8N1 (start + 8 data + stop).
BITS_PER_BYTE = 10
#: Two bytes that open every record (0xA5 0x5A).
RECORD_SYNC = b"\xa5\x5a"
#: Largest data length of one record (bytes). A length field above it cannot be
#: a valid record, so the reader rejects it without looking further.
MAX_RECORD_BYTES = 1 << 20

#: First 8 bytes of the emulator's own serial capture (``fcemu fly``: serial_tx.hxraw).
EMULATOR_TX_MAGIC = b"HXRAWTX1"
_EMU_HEAD = struct.Struct("<8sII")  # magic, F_CPU (Hz), byte count

#: Magic bytes that may differ before a file stops being recognised as a capture.
MAGIC_TOLERANCE_BYTES = 2

_HEADER = struct.Struct("<8sHHIqI")  # everything before the header CRC
_HEADER_CRC = struct.Struct("<I")
HEADER_BYTES = _HEADER.size + _HEADER_CRC.size  # 32
_RECORD_HEAD = struct.Struct("<2sBBQI")  # sync, direction, flags, t_ns, length
_RECORD_CRC = struct.Struct("<I")
RECORD_OVERHEAD_BYTES = _RECORD_HEAD.size + _RECORD_CRC.size  # 20

crc32: Callable[[bytes | memoryview], int] = zlib.crc32
"""CRC-32 (ISO-HDLC, reflected polynomial 0x04C11DB7, init and xorout 0xFFFFFFFF).

zlib's, which runs several times faster than crcmod's table loop (it checks
every record of every capture read)."""
#: CRC-32 of any message followed by its own CRC (little endian): checking a
#: record is one CRC over the record including its CRC field.
CRC32_RESIDUE = crc32(b"\0" + crc32(b"\0").to_bytes(4, "little"))  # 0x2144DF1C


class Direction(enum.IntEnum):
    """Which way the bytes of a record travelled."""

    #: received by the ground station (sent by the FlightCtrl)
    RX = 0
    #: sent by the ground station (to the FlightCtrl)
    TX = 1


class CaptureError(Exception):
    """A capture cannot be written or read at all (not for skipped records)."""


@dataclass(frozen=True, slots=True)
class CaptureHeader:
    """The decoded file header."""

    version: int
    baud: int
    start_unix_ns: int


class CaptureRecord(NamedTuple):
    """One intact record: ``data`` seen at ``t_ns`` nanoseconds after the start.

    (A named tuple: a capture holds hundreds of thousands of them.)
    """

    t_ns: int
    direction: Direction
    data: bytes
    offset: int = 0  # byte offset of the record in the file


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while bulk-building acyclic objects.

    Decoding an hour of stream creates about a million tuples; the collector
    would otherwise traverse them repeatedly (measured: a third of the time).
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


class SkippedRange(NamedTuple):
    """A byte range of a capture that held no intact record.

    (A named tuple, as :class:`CaptureRecord`: a damaged or forged file can hold
    one per record, and a frozen dataclass costs several times more to create.)
    """

    offset: int
    length: int
    reason: str

    def describe(self) -> str:
        return f"skipped {self.length} bytes at offset {self.offset}: {self.reason}"


@dataclass(slots=True)
class CaptureContents:
    """Everything a reader recovered from one file.

    ``raw`` is true when the file was not a capture but plain serial bytes (as
    from ``cat /dev/ttyUSB0 > file``); it is then one RX record whose data is
    the whole file, and times are derived from byte offsets at the nominal
    line rate (see :func:`raw_byte_time_ns`).
    """

    header: CaptureHeader | None
    records: list[CaptureRecord] = field(default_factory=list)
    skipped: list[SkippedRange] = field(default_factory=list)
    total_bytes: int = 0
    raw: bool = False
    #: what the times mean: receive times (a capture), nominal line times (raw
    #: bytes) or the emulated FlightCtrl's clock (the emulator's own capture)
    time_basis: str = "receive times"

    @property
    def skipped_bytes(self) -> int:
        return sum(s.length for s in self.skipped)


def raw_byte_time_ns(index: int, baud: int = NOMINAL_BAUD) -> int:
    """Nominal time of byte ``index`` of a back-to-back stream (ns since byte 0)."""
    return index * BITS_PER_BYTE * 1_000_000_000 // baud


def encode_header(start_unix_ns: int, baud: int = NOMINAL_BAUD) -> bytes:
    """The 32-byte file header."""
    head = _HEADER.pack(CAPTURE_MAGIC, CAPTURE_VERSION, HEADER_BYTES, baud, start_unix_ns, 0)
    return head + _HEADER_CRC.pack(crc32(head))


def encode_record(direction: Direction | int, t_ns: int, data: bytes) -> bytes:
    """One complete record (``t_ns`` nanoseconds since the capture started)."""
    if not 0 <= t_ns < 1 << 64:
        raise ValueError(f"record time {t_ns} ns is outside 0..2**64-1")
    if len(data) > MAX_RECORD_BYTES:
        raise ValueError(f"record of {len(data)} bytes exceeds {MAX_RECORD_BYTES}")
    body = _RECORD_HEAD.pack(RECORD_SYNC, int(Direction(direction)), 0, t_ns, len(data)) + data
    return body + _RECORD_CRC.pack(crc32(body))


class CaptureWriter:
    """Appends records to a capture file, flushing each one.

    ``clock`` returns monotonic nanoseconds; record times are measured from the
    moment the writer was created unless the caller passes ``t_ns`` itself.
    With ``fsync=True`` every record is also forced to the disk (survives power
    loss, at the cost of one system call per record).
    """

    def __init__(
        self,
        target: str | os.PathLike[str] | BinaryIO,
        *,
        baud: int = NOMINAL_BAUD,
        clock: Callable[[], int] = time.monotonic_ns,
        start_unix_ns: int | None = None,
        fsync: bool = False,
    ) -> None:
        self._clock = clock
        self._t0 = clock()
        self._fsync = fsync
        self.records_written = 0
        self.bytes_written = 0
        if isinstance(target, (str, os.PathLike)):
            self._name = os.fspath(target)
            try:
                # unbuffered: each record goes to the file in one write, nothing
                # lingers in a buffer that a failed flush would leave behind
                self._file: BinaryIO = open(target, "wb", buffering=0)  # noqa: SIM115 - closed in close()
            except OSError as exc:
                raise CaptureError(
                    f"cannot create capture {self._name}: {exc.strerror or exc}"
                ) from exc
            self._owns = True
        else:
            self._name = getattr(target, "name", "capture")
            self._file = target
            self._owns = False
        self._failed = False
        start = time.time_ns() if start_unix_ns is None else start_unix_ns
        self._emit(encode_header(start, baud))

    def now_ns(self) -> int:
        """Nanoseconds since this capture started (the writer's clock)."""
        return self._clock() - self._t0

    def write(self, direction: Direction | int, data: bytes, t_ns: int | None = None) -> int:
        """Append one record and flush it; returns its time (ns since start)."""
        if t_ns is None:
            t_ns = self.now_ns()
        self._emit(encode_record(direction, t_ns, bytes(data)))
        self.records_written += 1
        return t_ns

    def _emit(self, blob: bytes) -> None:
        """Write one header or record whole, or fail leaving the file as it was before it.

        On an error (a full disk: ``ENOSPC``) the file is cut back to the end of
        the last complete record, so a capture is valid up to its last record,
        and :class:`CaptureError` says why; the writer then refuses further records.
        """
        if self._failed:
            raise CaptureError(f"capture {self._name} stopped after an earlier write error")
        try:
            view = memoryview(blob)
            while view:
                n = self._file.write(view)
                if not n:  # None (non-blocking, nothing taken) or 0: no progress
                    raise OSError(f"write accepted no bytes ({n!r})")
                view = view[n:]
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        except OSError as exc:
            self._failed = True
            self._cut_back()
            raise CaptureError(f"cannot write capture {self._name}: {exc.strerror or exc}") from exc
        self.bytes_written += len(blob)

    def _cut_back(self) -> None:
        """After a failed write: truncate a regular file to its last complete record."""
        if not self._owns:
            return
        with contextlib.suppress(OSError, ValueError, io.UnsupportedOperation):
            fd = self._file.fileno()
            if stat.S_ISREG(os.fstat(fd).st_mode):
                os.ftruncate(fd, self.bytes_written)

    def close(self) -> None:
        """Close the file (if the writer opened it); :class:`CaptureError` if that fails."""
        if self._owns and not self._file.closed:
            try:
                self._file.close()
            except OSError as exc:
                raise CaptureError(
                    f"cannot close capture {self._name}: {exc.strerror or exc}"
                ) from exc

    def __enter__(self) -> CaptureWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def looks_like_capture(prefix: bytes) -> bool:
    """True when ``prefix`` (the first bytes of a file) starts like a capture.

    Up to :data:`MAGIC_TOLERANCE_BYTES` damaged magic bytes are tolerated, so that
    a bit flip in the magic does not turn a capture into "raw serial bytes"
    (the header CRC then reports the damage).
    """
    head = prefix[: len(CAPTURE_MAGIC)]
    if len(head) < len(CAPTURE_MAGIC):
        return head == CAPTURE_MAGIC[: len(head)] and len(head) > 0
    wrong = sum(a != b for a, b in zip(head, CAPTURE_MAGIC, strict=True))
    return wrong <= MAGIC_TOLERANCE_BYTES


def parse_capture(buf: bytes) -> CaptureContents:
    """Recover every intact record of a capture held in memory.

    A buffer that starts with :data:`EMULATOR_TX_MAGIC` is the emulator's own
    capture (:func:`parse_emulator_tx`); one that does not start with
    :data:`CAPTURE_MAGIC` is taken as plain serial bytes (``raw=True``). Damage never raises: each byte range that holds
    no intact record is listed in ``skipped`` with its reason.
    """
    total = len(buf)
    if buf[: len(EMULATOR_TX_MAGIC)] == EMULATOR_TX_MAGIC:
        return parse_emulator_tx(buf)
    if not looks_like_capture(buf):
        records = [CaptureRecord(0, Direction.RX, bytes(buf), 0)] if buf else []
        return CaptureContents(
            None, records, [], total, raw=True, time_basis="nominal line times (raw byte file)"
        )
    out = CaptureContents(None, total_bytes=total)
    pos = _parse_header(buf, out)
    with gc_paused():
        out.records, skipped = _scan_records(buf, pos)
    out.skipped.extend(skipped)
    return out


def parse_emulator_tx(buf: bytes) -> CaptureContents:
    """Read the emulator's serial capture (``serial_tx.hxraw`` of ``fcemu fly``).

    Its layout is the emulator's (``emulator/testbed/flight/recording.py``, read here
    without importing it): ``"HXRAWTX1"``, u32 F_CPU (Hz), u32 n, n data bytes,
    then n u64 CPU cycles, the cycle at which each byte started to leave USART0.
    The bytes become RX records split after every ``'\\r'``, each stamped with
    the emulated time of its last byte (``cycle * 1e9 // F_CPU`` ns), so that
    frames carry the FlightCtrl's own clock. A file cut short keeps every byte
    that still has its timestamp and reports the rest.
    """
    total = len(buf)
    out = CaptureContents(
        None, total_bytes=total, time_basis="emulated FlightCtrl times (emulator capture)"
    )
    if total < _EMU_HEAD.size:
        out.skipped.append(SkippedRange(0, total, "emulator capture header cut off"))
        return out
    _magic, f_cpu, n = _EMU_HEAD.unpack_from(buf, 0)
    if f_cpu == 0:
        out.skipped.append(SkippedRange(0, total, "emulator capture with F_CPU 0"))
        return out
    data_at = _EMU_HEAD.size
    cycles_at = data_at + n
    have = max(0, min(n, (total - cycles_at) // 8))
    out.header = CaptureHeader(0, NOMINAL_BAUD, 0)
    # Every byte of the file is either used (header, timed data bytes, their
    # timestamps) or reported: data bytes whose timestamp is missing, and
    # whatever follows the last whole timestamp.
    untimed_at = data_at + have
    untimed = min(total, cycles_at) - untimed_at
    if have < n and untimed > 0:
        out.skipped.append(
            SkippedRange(
                untimed_at, untimed, f"emulator capture cut off: timestamps for {have} of {n} bytes"
            )
        )
    tail_at = max(cycles_at + 8 * have, data_at + have)
    if tail_at < total:
        reason = (
            "emulator capture: bytes after the last timestamp"
            if have == n
            else "emulator capture cut off: partial timestamp"
        )
        out.skipped.append(SkippedRange(tail_at, total - tail_at, reason))
    data = bytes(buf[data_at : data_at + have])
    cycle_of = struct.Struct("<Q").unpack_from
    start = 0
    with gc_paused():
        while start < have:
            end = data.find(b"\r", start)
            end = have if end < 0 else end + 1
            (cyc,) = cycle_of(buf, cycles_at + 8 * (end - 1))
            out.records.append(
                CaptureRecord(
                    cyc * 1_000_000_000 // f_cpu, Direction.RX, data[start:end], data_at + start
                )
            )
            start = end
    return out


def _parse_header(buf: bytes, out: CaptureContents) -> int:
    """Decode the header into ``out``; returns where records begin."""
    if len(buf) < HEADER_BYTES:
        out.skipped.append(
            SkippedRange(0, len(buf), f"file header cut off ({len(buf)} of {HEADER_BYTES} bytes)")
        )
        return len(buf)
    magic, version, header_len, baud, start, _reserved = _HEADER.unpack_from(buf, 0)
    (crc,) = _HEADER_CRC.unpack_from(buf, _HEADER.size)
    if crc != crc32(bytes(buf[: _HEADER.size])):
        out.skipped.append(SkippedRange(0, HEADER_BYTES, "file header CRC mismatch"))
        return HEADER_BYTES
    if version != CAPTURE_VERSION or header_len != HEADER_BYTES:
        raise CaptureError(
            f"capture format version {version} (header {header_len} bytes) is not supported;"
            f" this reader knows version {CAPTURE_VERSION}"
        )
    out.header = CaptureHeader(version, baud, start)
    return HEADER_BYTES


#: CRC bytes the reader may spend on records that fail, beyond twice the file
#: size, before it switches to batched resynchronisation (see :func:`_scan_records`).
_DIRECT_CRC_ALLOWANCE_BYTES = 1 << 16


def _scan_records(buf: bytes, pos: int) -> tuple[list[CaptureRecord], list[SkippedRange]]:
    """Walk the records from ``pos``; resynchronise past anything that fails.

    Records are checked one at a time, each with one CRC over its own bytes,
    and after damage the next intact record is looked for candidate by
    candidate (:func:`_next_intact_record`). A candidate that fails its CRC
    costs the length it claims, up to 1 MiB, so forged record heads could make
    that quadratic: once the CRC bytes spent on failed candidates exceed twice
    the file size (plus :data:`_DIRECT_CRC_ALLOWANCE_BYTES`), every intact record
    start of the rest of the file is found in one batch
    (:func:`_intact_record_starts`) and the walk continues on that list. Either
    way the result is the same and the total cost linear in the file.
    """
    records: list[CaptureRecord] = []
    skipped: list[SkippedRange] = []
    mv = memoryview(buf)
    total = len(buf)
    head = _RECORD_HEAD.unpack_from
    head_size = _RECORD_HEAD.size
    residue = CRC32_RESIDUE
    rx, tx = Direction.RX, Direction.TX
    budget = [2 * total + _DIRECT_CRC_ALLOWANCE_BYTES]  # CRC bytes left for failures
    intact: set[int] | None = None  # record starts whose CRC verifies (batched mode)
    intact_sorted: list[int] = []
    while pos < total:
        reason = None
        if total - pos < RECORD_OVERHEAD_BYTES:
            reason = f"record cut off at end of file ({total - pos} bytes)"
        else:
            sync, direction, _flags, t_ns, length = head(mv, pos)
            end = pos + head_size + length
            if sync != RECORD_SYNC:
                reason = "no record marker"
            elif direction > 1:
                reason = f"invalid direction {direction}"
            elif length > MAX_RECORD_BYTES:
                reason = f"invalid length {length}"
            elif end + 4 > total:
                reason = f"record cut off at end of file ({total - pos} of {end + 4 - pos} bytes)"
            elif (crc32(mv[pos : end + 4]) == residue) if intact is None else (pos in intact):
                data = bytes(mv[pos + head_size : end])
                records.append(CaptureRecord(t_ns, tx if direction else rx, data, pos))
                pos = end + 4
                continue
            else:
                reason = "record CRC mismatch"
                if intact is None:
                    budget[0] -= end + 4 - pos
        nxt = -1
        if intact is None and budget[0] > 0:
            nxt = _next_intact_record(mv, buf, pos + 1, budget)
        if nxt < 0:
            if intact is None:
                intact_sorted = _intact_record_starts(buf, pos + 1)
                intact = set(intact_sorted)
            k = bisect.bisect_left(intact_sorted, pos + 1)
            nxt = intact_sorted[k] if k < len(intact_sorted) else total
        skipped.append(SkippedRange(pos, nxt - pos, reason))
        pos = nxt
    return records, skipped


def _next_intact_record(mv: memoryview, buf: bytes, start: int, budget: list[int]) -> int:
    """Offset of the next intact record at or after ``start`` (or the end of the file).

    Each candidate that fails its CRC is charged to ``budget[0]`` (bytes); -1
    when the budget runs out before the answer is known.
    """
    total = len(buf)
    head = _RECORD_HEAD.unpack_from
    while True:
        i = buf.find(RECORD_SYNC, start)
        if i < 0 or total - i < RECORD_OVERHEAD_BYTES:
            return total
        _sync, direction, _flags, _t, length = head(mv, i)
        end = i + _RECORD_HEAD.size + length + 4
        if direction <= 1 and length <= MAX_RECORD_BYTES and end <= total:
            if crc32(mv[i:end]) == CRC32_RESIDUE:
                return i
            budget[0] -= end - i
            if budget[0] <= 0:
                return -1
        start = i + 1


#: Candidate record starts examined per batch by :func:`_intact_record_starts`.
_RESYNC_WINDOW_BYTES = 1 << 18


def _intact_record_starts(buf: bytes, start: int) -> list[int]:
    """Every offset at or after ``start`` where an intact record begins, in order.

    A record is intact when its sync bytes, direction and length are valid, it
    lies inside the file and its CRC verifies. The candidates are found with
    numpy and all their CRCs checked together (``ground_station.crc32_batch``),
    so the cost is linear in the file, independent of the lengths claimed.
    """
    total = len(buf)
    last = total - RECORD_OVERHEAD_BYTES  # the last offset where a record fits
    if start > last:
        return []
    # numpy only here: an undamaged capture (and every `fcgs` start-up) does without it
    import numpy as np

    from ground_station import crc32_batch

    a = np.frombuffer(buf, dtype=np.uint8)
    prefix: crc32_batch.PrefixCrc | None = None
    out: list[int] = []
    for w0 in range(start, last + 1, _RESYNC_WINDOW_BYTES):
        w1 = min(w0 + _RESYNC_WINDOW_BYTES, last + 1)
        idx = np.flatnonzero((a[w0:w1] == RECORD_SYNC[0]) & (a[w0 + 1 : w1 + 1] == RECORD_SYNC[1]))
        if idx.size == 0:
            continue
        idx = idx.astype(np.int64) + w0
        idx = idx[a[idx + 2] <= 1]
        length = (
            a[idx + 12].astype(np.int64)
            | (a[idx + 13].astype(np.int64) << 8)
            | (a[idx + 14].astype(np.int64) << 16)
            | (a[idx + 15].astype(np.int64) << 24)
        )
        ends = idx + RECORD_OVERHEAD_BYTES + length
        keep = (length <= MAX_RECORD_BYTES) & (ends <= total)
        idx, ends = idx[keep], ends[keep]
        if idx.size == 0:
            continue
        if prefix is None:
            prefix = crc32_batch.PrefixCrc(buf)
        ok = crc32_batch.range_crcs(prefix, idx, ends) == CRC32_RESIDUE
        out.extend(idx[ok].tolist())
    return out


#: Largest file the reader loads (bytes): it holds a capture in memory. An hour
#: of the debug stream at the line rate is about 25 MB: this is twenty hours.
MAX_CAPTURE_FILE_BYTES = 512 << 20


def _kind_of(mode: int) -> str | None:
    """What a file that is not a regular file is, for the error message (None: regular)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISCHR(mode):
        return "a character device (a serial port, a terminal or a device such as /dev/zero)"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def read_capture(path: str | os.PathLike[str]) -> CaptureContents:
    """Read a capture (or plain raw serial bytes) from a file; see :func:`parse_capture`.

    Only a regular file of at most :data:`MAX_CAPTURE_FILE_BYTES` is read; a
    device (a live serial port or pty, ``/dev/zero``), a FIFO, a socket or a
    directory is refused with :class:`CaptureError` before anything is read (a
    FIFO without a writer would block forever, a device never ends). Record a
    live port with ``fcgs log --capture``; pipe other streams to stdin.
    """
    name = os.fspath(path)
    try:
        with open(name, "rb", opener=_open_nonblocking) as f:
            st = os.fstat(f.fileno())
            kind = _kind_of(st.st_mode)
            if kind is not None:
                raise CaptureError(
                    f"{name} is {kind}, not a capture file; record a live port with"
                    " `fcgs log --capture FILE`, or pipe a stream to stdin with '-'"
                )
            if st.st_size > MAX_CAPTURE_FILE_BYTES:  # (read_bounded also stops a growing file)
                raise CaptureError(_too_large(name, st.st_size))
            buf = read_bounded(f, name)
    except OSError as exc:
        raise CaptureError(f"cannot read {name}: {exc.strerror or exc}") from exc
    return parse_capture(buf)


def _open_nonblocking(path: str, flags: int) -> int:
    """Open without blocking (a FIFO without a writer), then read blocking again."""
    fd = os.open(path, flags | getattr(os, "O_NONBLOCK", 0))
    if hasattr(os, "set_blocking"):
        os.set_blocking(fd, True)
    return fd


def _too_large(name: str, size: int) -> str:
    return (
        f"{name} is too large ({size} bytes; the reader holds a capture in memory and"
        f" reads at most {MAX_CAPTURE_FILE_BYTES} bytes)"
    )


def read_bounded(f: BinaryIO, name: str, limit: int | None = None) -> bytes:
    """All of ``f``, or :class:`CaptureError` once more than ``limit`` bytes arrive.

    For stdin as much as for files: ``fcgs replay - < /dev/zero`` stops with a
    message instead of exhausting memory. ``limit`` defaults to
    :data:`MAX_CAPTURE_FILE_BYTES`.
    """
    if limit is None:
        limit = MAX_CAPTURE_FILE_BYTES
    try:
        buf = f.read(limit + 1)
    except MemoryError:
        raise CaptureError(f"not enough memory to read {name}") from None
    if len(buf) > limit:
        raise CaptureError(
            f"{name} holds more than {limit} bytes (the reader holds a capture in memory)"
        )
    return buf


def timed_chunks(
    contents: CaptureContents, direction: Direction = Direction.RX
) -> Iterator[tuple[int, bytes]]:
    """``(t_ns, data)`` for each record of one direction, in file order.

    A raw byte file has no receive times, so its bytes are split after every
    ``'\\r'`` (the end of a MikroKopter frame) and each piece is stamped with the
    nominal line time of its last byte (:func:`raw_byte_time_ns`): every frame
    then carries the time at which it would have finished arriving on a
    back-to-back 57,600-baud line.
    """
    if contents.raw:
        if direction != Direction.RX or not contents.records:
            return
        data = contents.records[0].data
        start = 0
        n = len(data)
        while start < n:
            end = data.find(b"\r", start)
            end = n if end < 0 else end + 1
            yield raw_byte_time_ns(end - 1), data[start:end]
            start = end
        return
    for rec in contents.records:
        if rec.direction == direction:
            yield rec.t_ns, rec.data
