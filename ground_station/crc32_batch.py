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


def _powers(count: int, step: int) -> U32:
    """``step^k`` modulo the polynomial for k = 0 .. count-1 (count a power of two), by doubling."""
    out = np.array([_ONE], dtype=np.uint32)
    c = step  # step^len(out)
    while len(out) < count:
        out = np.concatenate([out, _times_constant(out, c)])
        c = int(mulmod(np.uint32(c), np.uint32(c)))
    return out


def _byte_tables(constants: U32) -> U32:
    """Byte tables of multiplication by each of ``constants``: shape (len, 4, 256).

    ``v * c`` is the XOR over the four bytes ``j`` of ``v`` of
    ``tables[c, j, (v >> 8 j) & 255]`` (multiplication by ``c`` is linear over
    GF(2)); each table is the XOR combinations of ``c`` times the byte's 8 bits.
    """
    c = np.asarray(constants, dtype=np.uint32)[:, None]
    bits = mulmod(c, np.uint32(1) << np.arange(32, dtype=np.uint32)[None, :])  # (len, 32)
    out = np.zeros((len(c), 4, 256), dtype=np.uint32)
    for j in range(4):
        table = np.zeros((len(c), 1), dtype=np.uint32)
        for k in range(8):
            table = np.concatenate([table, table ^ bits[:, 8 * j + k, None]], axis=1)
        out[:, j, :] = table
    return out


#: A shift by ``n`` bytes, ``n`` below ``2**(_SHIFT_DIGIT_BITS * _SHIFT_DIGITS)``
#: (2 MiB, beyond the longest record), is a product of one table entry per
#: 7-bit digit of ``n``: ``x^(8 n) = prod_d x^(8 * digit_d * 128**d)``.
_SHIFT_DIGIT_BITS = 7
_SHIFT_DIGITS = 3
_shift_tables_cache: U32 | None = None


def _shift_tables() -> U32:
    """Byte tables of ``x^(8 * k * 128**d)`` for every digit ``d`` and ``k`` < 128 (1.5 MB, once)."""
    global _shift_tables_cache
    if _shift_tables_cache is None:
        radix = 1 << _SHIFT_DIGIT_BITS
        step = _ONE >> 8  # x^8
        levels = []
        for _d in range(_SHIFT_DIGITS):
            powers = _powers(radix, step)  # step^k, k < radix
            levels.append(_byte_tables(powers))
            step = int(mulmod(powers[-1], np.uint32(step)))  # step^radix
        _shift_tables_cache = np.stack(levels).reshape(-1)  # [d, k, j, byte]
    return _shift_tables_cache


def shift_by_bytes(values: U32, lengths: I64) -> U32:
    """``values * x^(8 n)`` modulo the polynomial for ``n`` of ``lengths`` (each below 2 MiB).

    The effect on a CRC register of ``n`` zero bytes, element by element: one
    table multiplication per 7-bit digit of ``n`` (four byte look-ups each), so
    the cost per element does not depend on ``n``.
    """
    v = np.asarray(values, dtype=np.uint32)
    n = np.asarray(lengths, dtype=np.int64)
    if len(n) and (int(n.max()) >> (_SHIFT_DIGIT_BITS * _SHIFT_DIGITS) or int(n.min()) < 0):
        raise ValueError("byte shift outside 0 .. 2 MiB")
    v = np.ascontiguousarray(np.broadcast_to(v, n.shape), dtype="<u4")
    tables = _shift_tables()
    radix = 1 << _SHIFT_DIGIT_BITS
    for d in range(_SHIFT_DIGITS):
        digit = (n >> np.int64(_SHIFT_DIGIT_BITS * d)) & np.int64(radix - 1)
        row = (digit + np.int64(d * radix)) * np.int64(1024)  # [d, k, j, byte]
        four = v.view(np.uint8).reshape(-1, 4)  # each value's bytes, little endian
        acc = tables[row + four[:, 0]]
        for j in range(1, 4):
            row += 256
            acc ^= tables[row + four[:, j]]
        v = acc
    return v


def byte_shift_powers(lengths: I64) -> U32:
    """``x^(8 n)`` modulo the polynomial for every ``n`` of ``lengths`` (each below 2 MiB)."""
    return shift_by_bytes(np.uint32(_ONE), lengths)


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
#: A checkpoint block holding at least this many of the positions asked for is
#: stepped byte by byte (all such blocks at once, with numpy) rather than given
#: one zlib call per position: stepping a block costs about as much as a few
#: zlib calls.
_DENSE_POSITIONS = 8
#: ... provided at least this many positions fall in such blocks (the stepping's
#: per-step numpy overhead is paid once for all of them).
_DENSE_MIN_TOTAL = 2048
#: Blocks are counted with one bincount over the span of the positions when
#: that span is at most 4 blocks per position plus this many; else by sorting.
_BINCOUNT_SLACK_BLOCKS = 65_536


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
        self._rows: npt.NDArray[np.uint8] | None = None

    def at(self, positions: I64) -> U32:
        """``Z`` at every position of ``positions`` (each 0 .. len(buf), any order).

        Positions in blocks with few others cost one :func:`zlib.crc32` call
        each; blocks holding many (:data:`_DENSE_POSITIONS`) are stepped byte by
        byte, all such blocks at once, keeping the CRC at every offset.
        """
        positions = np.asarray(positions, dtype=np.int64)
        out = np.zeros(len(positions), dtype=np.uint32)
        if len(positions) == 0:
            return out
        sh = _CHECKPOINT_SHIFT
        blocks = positions >> sh
        b0 = int(blocks.min())
        span = int(blocks.max()) - b0 + 1
        if span * _DENSE_POSITIONS <= len(positions) and len(positions) >= _DENSE_MIN_TOTAL:
            # dense throughout: step every block of the span, no selection needed
            z = self._step_blocks(np.arange(b0, b0 + span, dtype=np.int64), CHECKPOINT_BYTES - 1)
            return ~z[positions & np.int64(CHECKPOINT_BYTES - 1), blocks - b0]
        by_count = span <= 4 * len(positions) + _BINCOUNT_SLACK_BLOCKS
        if by_count:
            rel = blocks - b0
            counts = np.bincount(rel, minlength=span)
        else:  # few positions spread over a long buffer: number the blocks used
            used, rel, counts = np.unique(blocks, return_inverse=True, return_counts=True)
            rel = rel.reshape(-1)
        dense_blocks = np.flatnonzero(counts >= _DENSE_POSITIONS)
        dense = counts[rel] >= _DENSE_POSITIONS
        if np.count_nonzero(dense) < _DENSE_MIN_TOTAL:
            dense[:] = False
            dense_blocks = dense_blocks[:0]
        sparse = np.flatnonzero(~dense)
        if len(sparse):
            crc = zlib.crc32
            mv = self._mv
            table = self._table
            out[sparse] = [
                crc(mv[(p >> sh) << sh : p], table[p >> sh]) for p in positions[sparse].tolist()
            ]
        if len(dense_blocks):
            dense_at = np.flatnonzero(dense)
            slot_of = np.full(len(counts), -1, dtype=np.int64)
            slot_of[dense_blocks] = np.arange(len(dense_blocks))
            first = positions[dense_at]
            offsets = first & np.int64(CHECKPOINT_BYTES - 1)
            ub = (dense_blocks + b0) if by_count else used[dense_blocks]
            z = self._step_blocks(ub, int(offsets.max()))
            out[dense_at] = ~z[offsets, slot_of[rel[dense_at]]]
        return out

    def _blocks_2d(self) -> npt.NDArray[np.uint8]:
        """The buffer as rows of 256 bytes, zero-padded by one row (made on first use).

        Bytes past the end only ever feed offsets that no position asks for.
        """
        if self._rows is None:
            n = len(self._bytes)
            rows = np.zeros(((n >> _CHECKPOINT_SHIFT) + 2, CHECKPOINT_BYTES), dtype=np.uint8)
            rows.reshape(-1)[:n] = self._bytes
            self._rows = rows
        return self._rows

    def _step_blocks(self, blocks: I64, top: int) -> U32:
        """The CRC registers (``~Z``) at offsets 0..``top`` of each of ``blocks``.

        Shape (top + 1, len(blocks)). All blocks are stepped together, one byte
        per step, from their checkpoints, in place (five passes per step).
        """
        z = np.empty((top + 1, len(blocks)), dtype=np.uint32)
        np.invert(self._table_np[blocks], out=z[0])  # the register at each block's start
        if top:
            data = self._blocks_2d()[blocks, :top].T.astype(np.uint32)  # (top, len)
            table = _BYTE_TABLE
            m = np.uint32(255)
            eight = np.uint32(8)
            idx = np.empty(len(blocks), dtype=np.uint32)
            looked_up = np.empty(len(blocks), dtype=np.uint32)
            for j in range(top):
                reg, nxt = z[j], z[j + 1]
                np.bitwise_and(reg, m, out=idx)
                np.bitwise_xor(idx, data[j], out=idx)
                table.take(idx, out=looked_up)
                np.right_shift(reg, eight, out=nxt)
                np.bitwise_xor(nxt, looked_up, out=nxt)
        return z


def range_crcs(prefix: PrefixCrc, starts: I64, ends: I64) -> U32:
    """``zlib.crc32(buf[s:e])`` for every pair (``starts[k]``, ``ends[k]``)."""
    if len(starts) == 0:
        return np.zeros(0, dtype=np.uint32)
    z = prefix.at(np.concatenate([ends, starts]))
    return z[: len(ends)] ^ shift_by_bytes(z[len(ends) :], ends - starts)
