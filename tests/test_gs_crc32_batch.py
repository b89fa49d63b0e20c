"""Batched range CRCs: the same values as zlib.crc32 over each range, for any ranges."""

from __future__ import annotations

import random
import zlib

import numpy as np

from ground_station import crc32_batch
from ground_station.capture import crc32


def test_range_crcs_equal_zlib_over_each_range():
    rnd = random.Random(7)
    buf = rnd.randbytes(3000)
    prefix = crc32_batch.PrefixCrc(buf)
    pairs = [(0, 0), (0, 3000), (255, 256), (256, 512), (3000, 3000)]
    pairs += [tuple(sorted((rnd.randrange(3001), rnd.randrange(3001)))) for _ in range(300)]
    starts = np.array([s for s, _ in pairs], dtype=np.int64)
    ends = np.array([e for _, e in pairs], dtype=np.int64)
    got = crc32_batch.range_crcs(prefix, starts, ends).tolist()
    assert got == [zlib.crc32(buf[s:e]) for s, e in pairs]
    assert got == [crc32(buf[s:e]) for s, e in pairs]  # the capture format's crcmod CRC


def test_mulmod_matches_multiplication_by_x_one_bit_at_a_time():
    # x^1 in the reflected order is 0x40000000: multiplying by it is one CRC shift
    vals = np.array([1, 0x80000000, 0xDEADBEEF, 0xFFFFFFFF], dtype=np.uint32)
    got = crc32_batch.mulmod(np.uint32(0x40000000), vals).tolist()
    assert got == [(v >> 1) ^ (crc32_batch.POLY if v & 1 else 0) for v in vals.tolist()]


def test_shift_powers_are_crcs_of_zero_bytes():
    # x^(8n) applied to a CRC is the effect of n zero bytes on the register
    lengths = np.array([0, 1, 7, 256, 1000, 2047, 2048, 2049, 100_000, (1 << 20) + 20])
    powers = crc32_batch.byte_shift_powers(lengths)
    z = np.uint32(0x12345678)
    for n, power in zip(lengths.tolist(), powers, strict=True):
        shifted = int(crc32_batch.mulmod(power, z))
        assert shifted ^ zlib.crc32(bytes(n)) == zlib.crc32(bytes(n), 0x12345678)
