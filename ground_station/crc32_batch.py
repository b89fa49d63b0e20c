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
``x^(8 n)`` are products of two entries of small tables built by doubling;
the products are computed for all candidates at once with numpy.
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
    """``values * c`` modulo the polynomial, by four byte tables of the constant ``c``.

    Multiplication by ``c`` is linear over GF(2): the tables are XOR combinations
    of ``c`` times each of the 32 single bits, built by doubling.
    """
    bits = mulmod(np.uint32(c), np.uint32(1) << np.arange(32, dtype=np.uint32))
    v = values
    out = np.zeros(v.shape, dtype=np.uint32)
    for j in range(4):
        table = np.zeros(1, dtype=np.uint32)
        for k in range(8):
            table = np.concatenate([table, table ^ bits[8 * j + k]])
        out ^= table[(v >> np.uint32(8 * j)) & np.uint32(255)]
    return out


#: ``x^(8 n)`` for n = ``n_hi * 2**_LOW_BITS + n_lo`` is ``_LOW[n_lo] * _HIGH[n_hi]``.
_LOW_BITS = 11
_tables: tuple[U32, U32] | None = None


def _powers(count: int, step: int) -> U32:
    """``step^k`` modulo the polynomial for k = 0 .. count-1 (count a power of two), by doubling."""
    out = np.array([_ONE], dtype=np.uint32)
    c = step  # step^len(out)
    while len(out) < count:
        out = np.concatenate([out, _times_constant(out, c)])
        c = int(mulmod(np.uint32(c), np.uint32(c)))
    return out


def _shift_tables() -> tuple[U32, U32]:
    """The two small tables of :func:`byte_shift_powers` (built once, about 4,000 entries)."""
    global _tables
    if _tables is None:
        x8 = _ONE >> 8  # x^8
        low = _powers(1 << _LOW_BITS, x8)
        x8_block = int(mulmod(low[-1], np.uint32(x8)))  # x^(8 * 2**_LOW_BITS)
        high = _powers(1 << (32 - _LOW_BITS - 10), x8_block)  # lengths below 2**22
        _tables = (low, high)
    return _tables


def byte_shift_powers(lengths: I64) -> U32:
    """``x^(8 n)`` modulo the polynomial for every ``n`` of ``lengths`` (each below 2**22).

    Two tables, of ``x^(8 n_lo)`` and ``x^(8 * 2048 * n_hi)``, and one product per
    element: no table as long as the longest record.
    """
    low, high = _shift_tables()
    if len(lengths) and int(lengths.max()) >= len(high) << _LOW_BITS:
        raise ValueError("range longer than 4 MiB")
    mask = np.int64((1 << _LOW_BITS) - 1)
    return mulmod(low[lengths & mask], high[lengths >> np.int64(_LOW_BITS)])


def _byte_table() -> U32:
    """The 256-entry table of the byte-at-a-time reflected CRC-32 update."""
    t = []
    for k in range(256):
        c = k
        for _ in range(8):
            c = (c >> 1) ^ (POLY if c & 1 else 0)
        t.append(c)
    return np.array(t, dtype=np.uint32)


_BYTE_TABLE = _byte_table()
#: Positions in one checkpoint block from which stepping the block is cheaper
#: than one zlib call per position.
_DENSE_POSITIONS = 2


class PrefixCrc:
    """``Z(p) = zlib.crc32(buf[:p])`` for any ``p``, from checkpoints every 256 bytes."""

    def __init__(self, buf: bytes | memoryview) -> None:
        self._mv = memoryview(buf).cast("B")
        self._bytes = np.frombuffer(self._mv, dtype=np.uint8)
        n = len(self._mv)
        crc = zlib.crc32
        mv = self._mv
        table = [0]
        z = 0
        for c in range(CHECKPOINT_BYTES, n + 1, CHECKPOINT_BYTES):
            z = crc(mv[c - CHECKPOINT_BYTES : c], z)
            table.append(z)
        self._table = table
        self._table_np = np.array(table, dtype=np.uint32)

    def at(self, positions: I64) -> U32:
        """``Z`` at every position of ``positions`` (each 0 .. len(buf)).

        Positions alone in their block cost one :func:`zlib.crc32` call each;
        blocks holding several positions are stepped byte by byte, all such
        blocks at once (numpy), recording the CRC as each position is reached.
        """
        out = np.zeros(len(positions), dtype=np.uint32)
        if len(positions) == 0:
            return out
        sh = _CHECKPOINT_SHIFT
        uniq, inverse = np.unique(positions, return_inverse=True)
        blocks = uniq >> sh
        ublocks, first, counts = np.unique(blocks, return_index=True, return_counts=True)
        dense_block = np.repeat(counts >= _DENSE_POSITIONS, counts)
        z = np.zeros(len(uniq), dtype=np.uint32)
        sparse = np.flatnonzero(~dense_block)
        if len(sparse):
            crc = zlib.crc32
            mv = self._mv
            table = self._table
            z[sparse] = [
                crc(mv[(p >> sh) << sh : p], table[p >> sh]) for p in uniq[sparse].tolist()
            ]
        dense = np.flatnonzero(dense_block)
        if len(dense):
            z[dense] = self._step_blocks(uniq[dense])
        out[:] = z[inverse.reshape(-1)]
        return out

    def _step_blocks(self, positions: I64) -> U32:
        """``Z`` at sorted ``positions`` by stepping their blocks together, a byte per step."""
        sh = _CHECKPOINT_SHIFT
        blocks = positions >> sh
        ublocks, slot = np.unique(blocks, return_inverse=True)
        slot = slot.reshape(-1)
        offsets = positions - (blocks << sh)
        order = np.argsort(offsets, kind="stable")
        sorted_offsets = offsets[order]
        top = int(sorted_offsets[-1])
        bounds = np.searchsorted(sorted_offsets, np.arange(top + 2))
        reg = ~self._table_np[ublocks]  # the CRC register at each block's start
        base = ublocks << sh
        data = self._bytes
        last = len(data) - 1
        table = _BYTE_TABLE
        m = np.uint32(255)
        eight = np.uint32(8)
        out = np.zeros(len(positions), dtype=np.uint32)
        for j in range(top + 1):
            lo, hi = bounds[j], bounds[j + 1]
            if hi > lo:
                sel = order[lo:hi]
                out[sel] = ~reg[slot[sel]]
            if j == top:
                break
            # bytes past the end only ever feed blocks with no position left to reach
            byte = data[np.minimum(base + j, last)] if last >= 0 else np.zeros(1, np.uint8)
            reg = table[(reg ^ byte) & m] ^ (reg >> eight)
        return out


def range_crcs(prefix: PrefixCrc, starts: I64, ends: I64) -> U32:
    """``zlib.crc32(buf[s:e])`` for every pair (``starts[k]``, ``ends[k]``)."""
    if len(starts) == 0:
        return np.zeros(0, dtype=np.uint32)
    z = prefix.at(np.concatenate([ends, starts]))
    return z[: len(ends)] ^ mulmod(byte_shift_powers(ends - starts), z[len(ends) :])
