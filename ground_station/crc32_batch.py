"""CRC-32 of many overlapping byte ranges of one buffer, in time linear in the buffer.

Information
-----------
The capture reader resynchronises after damage by looking for the next record
whose CRC verifies (``docs/capture.md``). Checked one at a time, every candidate
record head costs a CRC over the length it claims, up to 1 MiB: a file of fake
record heads, each claiming a long record, costs the square of its size. This
module checks every candidate of a buffer at once, at a cost per candidate that
does not depend on the length it claims.

The CRC-32 here is the ISO-HDLC CRC of :mod:`zlib` (the same function as the
capture format's ``crcmod`` "crc-32"). With ``Z(p) = zlib.crc32(buf[:p])``, the
CRC of any range follows from two prefix CRCs (the identity behind zlib's
``crc32_combine``)::

    crc32(buf[i:e]) = Z(e) ^ mulmod(x^(8 (e - i)), Z(i))

where ``mulmod`` is multiplication of polynomials over GF(2) modulo the CRC
polynomial, in the reflected bit order of the CRC register (bit 31 is x^0).
``Z`` at any position costs one :func:`zlib.crc32` call over at most
:data:`CHECKPOINT_BYTES` bytes from a table of prefix CRCs; the powers
``x^(8 n)`` come from a table built by doubling; the products are computed for
all candidates at once with numpy.
"""

from __future__ import annotations

import zlib

import numpy as np
import numpy.typing as npt

#: The reflected CRC-32 polynomial (0x04C11DB7 bit-reversed).
POLY = 0xEDB88320
#: x^0 in the reflected bit order.
_ONE = 0x80000000
#: Prefix CRCs are kept every this many bytes (a power of two).
CHECKPOINT_BYTES = 256
_CHECKPOINT_SHIFT = 8

U32 = npt.NDArray[np.uint32]
I64 = npt.NDArray[np.int64]


def mulmod(a: U32, b: U32) -> U32:
    """Products ``a * b`` modulo the CRC polynomial, element by element (reflected order)."""
    a = np.asarray(a, dtype=np.uint32)
    b = np.asarray(b, dtype=np.uint32)
    shape = np.broadcast_shapes(a.shape, b.shape)
    p = np.zeros(shape, dtype=np.uint32)
    one = np.uint32(1)
    poly = np.uint32(POLY)
    for k in range(32):
        p ^= b * ((a >> np.uint32(31 - k)) & one)
        b = (b >> one) ^ (poly * (b & one))
    return p


def _times_constant(values: U32, c: int) -> U32:
    """``values * c`` modulo the polynomial, by four byte tables of the constant ``c``."""
    tables = [
        mulmod(np.uint32(c), np.arange(256, dtype=np.uint32) << np.uint32(8 * j)) for j in range(4)
    ]
    v = values
    m = np.uint32(255)
    return (
        tables[0][v & m]
        ^ tables[1][(v >> np.uint32(8)) & m]
        ^ tables[2][(v >> np.uint32(16)) & m]
        ^ tables[3][v >> np.uint32(24)]
    )


_powers: U32 = np.array([_ONE], dtype=np.uint32)


def byte_shift_powers(n: int) -> U32:
    """``x^(8 k)`` modulo the polynomial for k = 0 .. at least ``n`` (a cached table).

    Built by doubling: the powers for ``m .. 2m-1`` are those for ``0 .. m-1``
    times ``x^(8 m)``.
    """
    global _powers
    while len(_powers) <= n:
        m = len(_powers)
        step = int(mulmod(_powers[m - 1 : m], np.array([_ONE >> 8], dtype=np.uint32))[0])
        _powers = np.concatenate([_powers, _times_constant(_powers, step)])
    return _powers


class PrefixCrc:
    """``Z(p) = zlib.crc32(buf[:p])`` for any ``p``, from checkpoints every 256 bytes."""

    def __init__(self, buf: bytes | memoryview) -> None:
        self._mv = memoryview(buf).cast("B")
        n = len(self._mv)
        crc = zlib.crc32
        mv = self._mv
        table = [0]
        z = 0
        for c in range(CHECKPOINT_BYTES, n + 1, CHECKPOINT_BYTES):
            z = crc(mv[c - CHECKPOINT_BYTES : c], z)
            table.append(z)
        self._table = table

    def at(self, positions: I64) -> U32:
        """``Z`` at every position of ``positions`` (each 0 .. len(buf))."""
        crc = zlib.crc32
        mv = self._mv
        table = self._table
        sh = _CHECKPOINT_SHIFT
        out = [crc(mv[(p >> sh) << sh : p], table[p >> sh]) for p in positions.tolist()]
        return np.array(out, dtype=np.uint32)


def range_crcs(prefix: PrefixCrc, starts: I64, ends: I64) -> U32:
    """``zlib.crc32(buf[s:e])`` for every pair (``starts[k]``, ``ends[k]``)."""
    if len(starts) == 0:
        return np.zeros(0, dtype=np.uint32)
    lengths = ends - starts
    powers = byte_shift_powers(int(lengths.max()))
    z = prefix.at(np.concatenate([ends, starts]))
    return z[: len(ends)] ^ mulmod(powers[lengths], z[len(ends) :])
