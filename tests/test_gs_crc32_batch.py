"""Batched range CRCs: the same values as zlib.crc32 over each range, for any ranges."""

from __future__ import annotations

import random
import zlib

import numpy as np
import pytest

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


def test_prefix_crcs_are_zlibs_on_every_path(monkeypatch):
    """Dense blocks (stepped together), sparse ones (one zlib call each), counted or sorted."""
    rnd = random.Random(11)
    buf = rnd.randbytes(40_000)
    prefix = crc32_batch.PrefixCrc(buf)
    dense = [rnd.randrange(8192, 9000) for _ in range(3000)]  # many per block
    sparse = [rnd.randrange(40_001) for _ in range(200)] + [0, 40_000, 39_999, 256, 255]
    positions = np.array(dense + sparse, dtype=np.int64)
    want = [zlib.crc32(buf[:p]) for p in positions.tolist()]
    assert crc32_batch.PrefixCrc(buf).at(positions).tolist() == want
    monkeypatch.setattr(crc32_batch, "_BINCOUNT_SLACK_BLOCKS", -(10**9))  # number blocks by sorting
    assert prefix.at(positions).tolist() == want
    monkeypatch.setattr(crc32_batch, "_DENSE_MIN_TOTAL", 10**9)  # every position alone
    assert prefix.at(positions).tolist() == want


def test_byte_shifts_cover_every_digit_up_to_two_mebibytes():
    lengths = np.array([0, 127, 128, 16_383, 16_384, (1 << 21) - 1], dtype=np.int64)
    z = np.uint32(0x0BADF00D)
    got = crc32_batch.shift_by_bytes(np.full(len(lengths), z), lengths).tolist()
    assert got == [zlib.crc32(bytes(n), int(z)) ^ zlib.crc32(bytes(n)) for n in lengths.tolist()]
    with pytest.raises(ValueError, match="2 MiB"):
        crc32_batch.shift_by_bytes(z, np.array([1 << 21]))
