"""Decoding an hour-long capture of the debug stream to DebugOut records (target: 1-2 s).

An hour at the line-limited 61.1 Hz is about 220,000 DebugOut frames (94 bytes
each on the wire). The capture holds one record per frame, the granularity of
`fcgs log` at that rate (one serial read per frame; the worst case for the
reader, since every record costs a header and a CRC check), plus the 32 label
frames at the start. Measured: read the file, verify every record, decode the
frames, and turn every DebugOut into a row (what `fcgs replay --csv` does
before formatting the CSV).

Resynchronisation on crafted input (issue 15, item 7): the reader must stay linear
however many forged record heads a file holds and whatever lengths they claim. Each
case reports MB/s over the whole file and the ratio to ``parse_capture`` of an
undamaged capture of DebugOut records measured in the same run:

* ``issue_32k``: the case of the issue, 32 KiB of forged 16-byte heads each claiming
  about 1 MiB, then the 1 MiB they claim (was 7.7 s);
* ``heads_1m``: 1 MiB of forged heads, each claiming a record to the end of the file;
* ``dense_4``: ``A5 5A 00 00`` repeated (a candidate head every 4 bytes, each
  claiming 23,205 bytes) for 1 MiB;
* ``alternating``: a forged head claiming 1 MiB before every one of 20,000 intact
  records (the walk itself, not only the search, meets a failure each time).

Run: python3 -m pytest benchmarks/bench_capture.py --benchmark-enable -s
"""

from __future__ import annotations

import io
import struct
import time

import pytest

from ground_station.capture import (
    RECORD_SYNC,
    CaptureWriter,
    Direction,
    encode_header,
    encode_record,
    parse_capture,
)
from ground_station.debugstream import ROW_ANALOG, DebugTable
from protocol.framing import encode_frame
from protocol.messages import build_frame, fast_unpacker

#: One hour at 61.1 DebugOut frames per second.
N_FRAMES = 220_000
#: Nanoseconds between frames at 61.1 Hz.
PERIOD_NS = 16_366_612


@pytest.fixture(scope="module")
def hour_capture() -> bytes:
    pack = fast_unpacker("D").pack
    buf = io.BytesIO()
    w = CaptureWriter(buf, start_unix_ns=0)
    for i in range(32):
        w.write(Direction.RX, build_frame("A", index=i, label=f"channel {i}"), t_ns=i * 1_000_000)
    t0 = 50_000_000
    for k in range(N_FRAMES):
        analog = [((k * 13 + c * 2_000) & 0xFFFF) - 32_768 for c in range(32)]
        w.write(
            Direction.RX, encode_frame(1, "D", pack(k & 255, 0, *analog)), t_ns=t0 + k * PERIOD_NS
        )
    return buf.getvalue()


def test_bench_decode_hour_capture_to_records(benchmark, hour_capture):
    def decode() -> DebugTable:
        table, _counters = DebugTable.from_capture(parse_capture(hour_capture))
        return table

    table = benchmark.pedantic(decode, rounds=3, iterations=1)
    assert len(table.rows) == N_FRAMES
    assert table.labels[31] == "channel 31"
    assert table.rows[-1][ROW_ANALOG + 1] == (((N_FRAMES - 1) * 13 + 2_000) & 0xFFFF) - 32_768
    s = benchmark.stats.stats.mean
    benchmark.extra_info["seconds"] = round(s, 3)
    benchmark.extra_info["capture_MB"] = round(len(hour_capture) / 1e6, 1)
    print(
        f"\nhour capture ({N_FRAMES} DebugOut, {len(hour_capture) / 1e6:.1f} MB):"
        f" decoded to records in {s:.3f} s (mean of 3)"
    )


_HEAD = struct.Struct("<2sBBQI")
MIB = 1 << 20


def _forged(length: int) -> bytes:
    return _HEAD.pack(RECORD_SYNC, 0, 0, 0, length)


def _adversarial_captures() -> dict[str, tuple[bytes, int]]:
    """name -> (file, intact records in it)."""
    out: dict[str, tuple[bytes, int]] = {}
    n = (32 << 10) // 16
    heads = b"".join(_forged(MIB - 16 * k) for k in range(n))
    out["issue_32k"] = (encode_header(0) + heads + bytes(MIB), 0)
    n = MIB // 16
    total = 32 + 16 * n + 64
    heads = b"".join(_forged(total - 32 - 16 * k - 20) for k in range(n))
    out["heads_1m"] = (encode_header(0) + heads + bytes(64), 0)
    out["dense_4"] = (encode_header(0) + b"\xa5\x5a\x00\x00" * (MIB // 4), 0)
    rec = encode_record(Direction.RX, 1, encode_frame(1, "D", bytes(66)))
    body = (_forged(MIB) + rec) * 20_000
    out["alternating"] = (encode_header(0) + body, 20_000)
    return out


ADVERSARIAL = _adversarial_captures()


@pytest.fixture(scope="module")
def normal_parse_mb_s(hour_capture) -> float:
    """``parse_capture`` of the undamaged hour (best of 3): the yardstick of the ratios."""
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        parse_capture(hour_capture)
        best = min(best, time.perf_counter() - t)
    return len(hour_capture) / best / 1e6


def test_bench_parse_undamaged_capture(benchmark, hour_capture):
    got = benchmark.pedantic(parse_capture, args=(hour_capture,), rounds=3, iterations=1)
    assert len(got.records) == N_FRAMES + 32 and not got.skipped
    mb_s = len(hour_capture) / benchmark.stats.stats.mean / 1e6
    benchmark.extra_info["MB_per_s"] = round(mb_s, 1)
    print(f"\nparse undamaged capture: {mb_s:.1f} MB/s ({len(hour_capture) / 1e6:.1f} MB)")


@pytest.mark.parametrize("case", sorted(ADVERSARIAL))
def test_bench_adversarial_resync(benchmark, normal_parse_mb_s, case):
    blob, intact = ADVERSARIAL[case]
    got = benchmark.pedantic(parse_capture, args=(blob,), rounds=3, iterations=1)
    assert len(got.records) == intact
    # best of 3, the same statistic as the yardstick (the first round also pays warm-up)
    mb_s = len(blob) / benchmark.stats.stats.min / 1e6
    ratio = mb_s / normal_parse_mb_s
    benchmark.extra_info.update(MB_per_s=round(mb_s, 1), ratio_to_normal=round(ratio, 2))
    print(
        f"\nadversarial resync {case} ({len(blob) / 1e6:.2f} MB): {mb_s:.1f} MB/s,"
        f" {ratio:.2f}x the undamaged capture ({normal_parse_mb_s:.1f} MB/s)"
    )
