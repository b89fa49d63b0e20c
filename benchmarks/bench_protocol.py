"""Streaming decode speed: 66-byte DebugOut frames (target >= 20 MB/s on one core), and
adversarial streams, which must stay linear and within a third of the normal stream.

The normal stream is 50,000 DebugOut frames fed in 4 KiB chunks (as serial reads
deliver them). The adversarial streams (issue 15, item 7) are 4 MiB each:

* ``flood``: '#' and nothing else (each '#' abandons the frame before it);
  was quadratic in the bytes of one call (512 KiB took 1.73 s);
* ``flood_alternating``: '#a' repeated (a cut-off frame every 2 bytes);
* ``overlong``: '#' followed by 600 payload characters, repeated (every frame
  over-long, skipped to the next '#').

Each adversarial case is fed both in one call and in 4 KiB chunks, and reports
its MB/s and the ratio to the normal stream measured in the same run.
``shortest_frames`` (6-byte frames with a bad checksum, each a complete frame
the decoder must check) is reported too: its cost is per frame, not per byte.

Run: python3 -m pytest benchmarks/bench_protocol.py --benchmark-enable -s
"""

from __future__ import annotations

import time

import pytest

from protocol.framing import FrameDecoder, encode_frame
from protocol.messages import build_payload

N_FRAMES = 50_000
ADVERSARIAL_BYTES = 4 << 20
CHUNK = 4096


def _stream() -> bytes:
    frames = [
        encode_frame(
            1,
            "D",
            build_payload("D", status=[i & 255, 0], analog=[(i * k) % 30000 for k in range(32)]),
        )
        for i in range(256)
    ]
    return b"".join(frames[i % 256] for i in range(N_FRAMES))


def _decode_chunked(data: bytes) -> int:
    dec = FrameDecoder()
    n = 0
    for i in range(0, len(data), CHUNK):  # chunks as a serial read would deliver
        n += len(dec.feed(data[i : i + CHUNK]))
    return n


def _best_mb_s(fn, data: bytes, rounds: int = 3) -> float:
    best = float("inf")
    for _ in range(rounds):
        t = time.perf_counter()
        fn(data)
        best = min(best, time.perf_counter() - t)
    return len(data) / best / 1e6


@pytest.fixture(scope="module")
def normal_mb_s() -> float:
    """The normal stream's speed in this run (best of 3), the yardstick of the ratios."""
    return _best_mb_s(_decode_chunked, _stream())


def test_bench_stream_decode_debugout(benchmark):
    data = _stream()
    assert benchmark(_decode_chunked, data) == N_FRAMES
    mb_s = len(data) / benchmark.stats.stats.mean / 1e6
    benchmark.extra_info["MB_per_s"] = round(mb_s, 1)
    print(f"\nstream decode: {mb_s:.1f} MB/s ({len(data)} bytes, {N_FRAMES} DebugOut frames)")


def _repeat(pattern: bytes) -> bytes:
    return (pattern * (ADVERSARIAL_BYTES // len(pattern) + 1))[:ADVERSARIAL_BYTES]


ADVERSARIAL = {
    "flood": _repeat(b"#"),
    "flood_alternating": _repeat(b"#a"),
    "overlong": _repeat(b"#" + b"=" * 600),
    "shortest_frames": _repeat(b"#aa==\r"),  # the checksum of "#aa" is "@b", not "=="
}


@pytest.mark.parametrize("how", ["one_call", "chunked"])
@pytest.mark.parametrize("case", sorted(ADVERSARIAL))
def test_bench_adversarial_decode(benchmark, normal_mb_s, case, how):
    data = ADVERSARIAL[case]

    def one_call(d: bytes) -> int:
        return len(FrameDecoder().feed(d))

    fn = one_call if how == "one_call" else _decode_chunked
    assert benchmark.pedantic(fn, args=(data,), rounds=3, iterations=1) == 0
    # best of 3, the same statistic as the yardstick (the first round also pays warm-up)
    mb_s = len(data) / benchmark.stats.stats.min / 1e6
    ratio = mb_s / normal_mb_s
    benchmark.extra_info.update(MB_per_s=round(mb_s, 1), ratio_to_normal=round(ratio, 2))
    print(
        f"\nadversarial decode {case} ({how}): {mb_s:.1f} MB/s,"
        f" {ratio:.2f}x the normal stream ({normal_mb_s:.1f} MB/s)"
    )
