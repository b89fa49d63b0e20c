"""Long fuzz target of the wire formats: N random streams through every decoder and reader.

Run by hand or nightly, not in CI (``docs/fuzzing.md``)::

    PYTHONPATH=. .venv/bin/python scripts/fuzz_streams.py --streams 1000000 --seed 1

Each stream ``i`` is drawn from ``random.Random(f"{seed}:{i}")``, so a failure
is reproduced with ``--first i --streams 1``. A stream mixes valid frames (both
checksums, every message of ``protocol.messages``), garbage, floods of ``'#'``
and ``'\\r'``, cut-off and over-long frames, bit flips, insertions and deletions.
Every stream goes through:

* ``FrameDecoder`` in one call and in random chunks (bytes, bytearray,
  memoryview): no exception; the same frames and counters however chunked;
  every frame delivered occurs verbatim in the stream; ``counters.bytes`` is
  the stream length;
* ``parse_frame`` on every frame: a ``Message`` or ``MessageError``, nothing else;
* a capture holding the stream in random records, then damaged (flips,
  insertions, deletions, forged record heads claiming long records, the
  emulator's magic): ``parse_capture`` never raises; every record it returns
  is the exact bytes at its offset; records, skipped ranges and header account
  for every byte; the result equals that of a plain reference reader that
  checks every candidate record on its own (every other stream is read with
  the real reader's batched resynchronisation forced from the first failure,
  so that both of its paths are compared with the reference);
* ``decode_capture`` and ``DebugTable.from_capture`` on the recovered capture.

Prints one summary line (streams, bytes, time, failures) and exits 1 on any
failure, with the stream index, seed and exception of the first few.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import platform
import random
import struct
import sys
import time
import traceback

import ground_station.capture as capture_mod
from ground_station.capture import (
    CRC32_RESIDUE,
    EMULATOR_TX_MAGIC,
    HEADER_BYTES,
    MAX_RECORD_BYTES,
    RECORD_OVERHEAD_BYTES,
    RECORD_SYNC,
    CaptureContents,
    CaptureWriter,
    Direction,
    crc32,
    encode_record,
    parse_capture,
)
from ground_station.debugstream import DebugTable, decode_capture
from protocol.framing import CHECKSUMS, FrameDecoder, encode_frame
from protocol.messages import _SPECS, MessageError, parse_frame

_HEAD = struct.Struct("<2sBBQI")
_ALLOWANCE = capture_mod._DIRECT_CRC_ALLOWANCE_BYTES
_KINDS = (bytes, bytearray, memoryview)


def _frames(rnd: random.Random, checksum: str) -> bytes:
    out = []
    for _ in range(rnd.randrange(1, 8)):
        spec = rnd.choice(_SPECS)
        size = spec.size if rnd.random() < 0.8 else rnd.randrange(0, 90)
        out.append(encode_frame(rnd.randrange(26), spec.command, rnd.randbytes(size), checksum))
    return b"".join(out)


def _stream(rnd: random.Random, checksum: str) -> bytes:
    parts: list[bytes] = []
    for _ in range(rnd.randrange(1, 12)):
        k = rnd.random()
        if k < 0.45:
            parts.append(_frames(rnd, checksum))
        elif k < 0.6:
            parts.append(rnd.randbytes(rnd.randrange(1, 60)))
        elif k < 0.7:
            parts.append(rnd.choice(b"#\r=a").to_bytes(1, "little") * rnd.randrange(1, 700))
        elif k < 0.8:
            f = _frames(rnd, checksum)
            parts.append(f[: rnd.randrange(len(f) + 1)])
        elif k < 0.9:
            parts.append(b"#" + bytes(rnd.choices(b"=>?@AZaz", k=rnd.randrange(600))))
        else:
            parts.append(bytes(rnd.choices(b"#\r=>", k=rnd.randrange(1, 40))))
    data = bytearray(b"".join(parts))
    for _ in range(rnd.randrange(0, 4)):
        if data:
            data[rnd.randrange(len(data))] ^= 1 << rnd.randrange(8)
    return bytes(data)


def _decode(data: bytes, checksum: str, cuts: list[int], kind: type) -> tuple[list, dict, int]:
    dec = FrameDecoder(checksum=checksum)
    out = []
    prev = 0
    for c in [*cuts, len(data)]:
        out.extend(dec.feed(kind(data[prev:c])))
        prev = c
    return out, dict(vars(dec.counters)), dec.pending


def check_decoder(rnd: random.Random, data: bytes, checksum: str) -> list:
    whole, counters, pending = _decode(data, checksum, [], bytes)
    cuts = sorted(rnd.sample(range(len(data) + 1), min(len(data) + 1, rnd.randrange(0, 6))))
    assert _decode(data, checksum, cuts, rnd.choice(_KINDS)) == (whole, counters, pending)
    assert counters["bytes"] == len(data)
    for f in whole:
        assert encode_frame(f.address, f.command, f.payload, checksum) in data, f
        with contextlib.suppress(MessageError):
            parse_frame(f)
    return whole


def _reference_scan(buf: bytes, pos: int) -> tuple[list, list]:
    """The capture record walk with every candidate checked on its own (quadratic, small files)."""
    total = len(buf)

    def intact(i: int) -> bool:
        if total - i < RECORD_OVERHEAD_BYTES:
            return False
        sync, direction, _f, _t, length = _HEAD.unpack_from(buf, i)
        end = i + 16 + length
        return (
            sync == RECORD_SYNC
            and direction <= 1
            and length <= MAX_RECORD_BYTES
            and end + 4 <= total
            and crc32(buf[i : end + 4]) == CRC32_RESIDUE
        )

    records = []
    skipped = []
    while pos < total:
        if intact(pos):
            _s, direction, _f, t_ns, length = _HEAD.unpack_from(buf, pos)
            records.append((t_ns, direction, buf[pos + 16 : pos + 16 + length], pos))
            pos += 20 + length
            continue
        nxt = pos + 1
        while nxt < total and not intact(nxt):
            nxt += 1
        skipped.append((pos, nxt - pos))
        pos = nxt
    return records, skipped


def _damage(rnd: random.Random, blob: bytearray) -> None:
    for _ in range(rnd.randrange(0, 5)):
        k = rnd.random()
        w = rnd.randrange(len(blob) + 1)
        if k < 0.3 and w < len(blob):
            blob[w] ^= 1 << rnd.randrange(8)
        elif k < 0.5:
            blob[w:w] = rnd.randbytes(rnd.randrange(1, 40))
        elif k < 0.65:
            del blob[w : w + rnd.randrange(1, 40)]
        elif k < 0.85:
            claim = rnd.randrange(0, 2 * len(blob) + 1)
            blob[w:w] = _HEAD.pack(RECORD_SYNC, rnd.randrange(2), 0, rnd.randrange(99), claim)
        elif k < 0.9:
            blob[w:w] = encode_record(rnd.randrange(2), rnd.randrange(99), rnd.randbytes(9))
        elif k < 0.93:
            blob[0:8] = EMULATOR_TX_MAGIC
        elif k < 0.96:
            del blob[rnd.randrange(len(blob) + 1) :]


def check_capture(rnd: random.Random, data: bytes, checksum: str, batched: bool) -> None:
    buf = io.BytesIO()
    w = CaptureWriter(buf, start_unix_ns=rnd.randrange(1 << 62))
    pos = 0
    t = 0
    while pos < len(data):
        n = rnd.randrange(1, 200)
        t += rnd.randrange(1_000_000)
        w.write(rnd.choice((Direction.RX, Direction.RX, Direction.TX)), data[pos : pos + n], t)
        pos += n
    blob = bytearray(buf.getvalue())
    _damage(rnd, blob)
    b = bytes(blob)
    if batched:  # resynchronise in batch from the first failure (no direct-walk budget)
        capture_mod._DIRECT_CRC_ALLOWANCE_BYTES = -(1 << 40)
    try:
        got = parse_capture(b)
    finally:
        capture_mod._DIRECT_CRC_ALLOWANCE_BYTES = _ALLOWANCE
    _check_contents(b, got)
    decode_capture(got, Direction.RX, checksum)
    decode_capture(got, Direction.TX, checksum)
    DebugTable.from_capture(got)


def _check_contents(b: bytes, got: CaptureContents) -> None:
    if got.raw:
        assert [r.data for r in got.records] == ([b] if b else [])
        return
    if b.startswith(EMULATOR_TX_MAGIC):
        timed = sum(len(r.data) for r in got.records)
        assert b"".join(r.data for r in got.records) == b[16 : 16 + timed]
        assert 16 + 9 * timed + got.skipped_bytes == len(b) or got.skipped[0].offset == 0
        return
    for r in got.records:
        assert b[r.offset : r.offset + RECORD_OVERHEAD_BYTES + len(r.data)] == encode_record(
            r.direction, r.t_ns, r.data
        )
    covered = sum(RECORD_OVERHEAD_BYTES + len(r.data) for r in got.records) + got.skipped_bytes
    start = HEADER_BYTES if len(b) >= HEADER_BYTES else len(b)
    if not (got.skipped and got.skipped[0].offset == 0):
        assert covered + start == len(b), (covered, start, len(b))
    if len(b) >= HEADER_BYTES:
        ref_records, ref_skipped = _reference_scan(b, HEADER_BYTES)
        mine = [(r.t_ns, int(r.direction), r.data, r.offset) for r in got.records]
        assert mine == ref_records
        body = [(s.offset, s.length) for s in got.skipped if s.offset >= HEADER_BYTES]
        assert body == ref_skipped, (body, ref_skipped)


def run_one(seed: int, i: int) -> int:
    """Fuzz stream ``i``; returns its length in bytes (raises on a failed check)."""
    rnd = random.Random(f"{seed}:{i}")
    checksum = rnd.choice(sorted(CHECKSUMS))
    data = _stream(rnd, checksum)
    check_decoder(rnd, data, checksum)
    check_capture(rnd, data, checksum, batched=i % 2 == 1)
    return len(data)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--streams", type=int, default=10_000, help="number of streams (default 10000)")
    p.add_argument("--seed", type=int, default=1, help="seed of the whole run (default 1)")
    p.add_argument("--first", type=int, default=0, help="index of the first stream (default 0)")
    p.add_argument("--progress", type=int, default=0, metavar="N", help="a line every N streams")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    failures = 0
    nbytes = 0
    for i in range(args.first, args.first + args.streams):
        try:
            nbytes += run_one(args.seed, i)
        except Exception:  # a fuzz target reports every failure
            failures += 1
            if failures <= 5:
                print(f"FAIL stream {i} (seed {args.seed}):", file=sys.stderr)
                traceback.print_exc()
        if args.progress and (i + 1 - args.first) % args.progress == 0:
            dt = time.perf_counter() - t0
            print(f"  {i + 1 - args.first} streams, {dt:.0f} s, {failures} failures", flush=True)
    dt = time.perf_counter() - t0
    print(
        f"fuzz_streams: {args.streams} streams (seed {args.seed}, first {args.first}),"
        f" {nbytes / 1e6:.1f} MB of stream, {dt:.1f} s, failures {failures}"
        f" [Python {platform.python_version()}, {platform.machine()}]"
    )
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
