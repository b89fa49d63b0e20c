"""C integer semantics for the firmware (the only arithmetic helpers it may use).

Python integers never overflow, ``//`` floors toward minus infinity and ``>>``
on negatives is arithmetic; avr-gcc's ``int`` is 16 bits, division truncates
toward zero, and signed right shift of a negative value is arithmetic (gcc's
documented implementation-defined behaviour). Every firmware computation that
could leave its C type goes through these helpers, so the Python firmware and
the C twin under ``firmware/avr/`` compute the same bits.

Naming: ``wrapN`` / ``wrapuN`` reduce modulo 2**N into the signed / unsigned
range (C's conversion to ``intN_t`` / ``uintN_t`` as gcc does it); ``satN`` /
``satuN`` clamp instead; ``div`` and ``mod`` are C's ``/`` and ``%``.
"""

from __future__ import annotations

INT8_MIN, INT8_MAX = -0x80, 0x7F
INT16_MIN, INT16_MAX = -0x8000, 0x7FFF
INT32_MIN, INT32_MAX = -0x8000_0000, 0x7FFF_FFFF
UINT8_MAX, UINT16_MAX, UINT32_MAX = 0xFF, 0xFFFF, 0xFFFF_FFFF


def wrap8(x: int) -> int:
    """``(int8_t)x``: two's complement wrap into -128..127."""
    return ((x + 0x80) & 0xFF) - 0x80


def wrap16(x: int) -> int:
    """``(int16_t)x``: two's complement wrap into -32768..32767."""
    return ((x + 0x8000) & 0xFFFF) - 0x8000


def wrap32(x: int) -> int:
    """``(int32_t)x``: two's complement wrap into -2**31..2**31-1."""
    return ((x + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


def wrapu8(x: int) -> int:
    """``(uint8_t)x``."""
    return x & 0xFF


def wrapu16(x: int) -> int:
    """``(uint16_t)x``."""
    return x & 0xFFFF


def wrapu32(x: int) -> int:
    """``(uint32_t)x``."""
    return x & 0xFFFF_FFFF


def clamp(x: int, lo: int, hi: int) -> int:
    """Saturate ``x`` into ``lo..hi`` (inclusive)."""
    return lo if x < lo else hi if x > hi else x


def sat8(x: int) -> int:
    return clamp(x, INT8_MIN, INT8_MAX)


def sat16(x: int) -> int:
    return clamp(x, INT16_MIN, INT16_MAX)


def sat32(x: int) -> int:
    return clamp(x, INT32_MIN, INT32_MAX)


def satu8(x: int) -> int:
    return clamp(x, 0, UINT8_MAX)


def satu16(x: int) -> int:
    return clamp(x, 0, UINT16_MAX)


def div(a: int, b: int) -> int:
    """C's ``a / b`` on integers: the quotient truncated toward zero.

    Raises ``ZeroDivisionError`` for ``b == 0`` (undefined behaviour in C).
    """
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def mod(a: int, b: int) -> int:
    """C's ``a % b``: the remainder has the sign of ``a``; ``a == div(a,b)*b + mod(a,b)``."""
    return a - div(a, b) * b


def asr(x: int, n: int) -> int:
    """Arithmetic shift right (gcc's ``x >> n`` for signed ``x``): rounds toward -inf."""
    return x >> n


def shl32(x: int, n: int) -> int:
    """``(int32_t)(x << n)`` with the wrap of a 32-bit register."""
    return wrap32(x << n)


def isqrt32(x: int) -> int:
    """Integer square root of an unsigned 32-bit value, rounded down (``floor(sqrt(x))``).

    The firmware's C twin uses the classic bit-by-bit method; the result is the
    same for every ``0 <= x < 2**32``.
    """
    if x < 0 or x > UINT32_MAX:
        raise ValueError("isqrt32 takes 0..2**32-1")
    root, bit = 0, 1 << 30
    while bit > x:
        bit >>= 2
    while bit:
        if x >= root + bit:
            x -= root + bit
            root = (root >> 1) + bit
        else:
            root >>= 1
        bit >>= 2
    return root


def mul_q(a: int, b: int, q: int) -> int:
    """``(int32_t)(((int32_t)a * b) >> q)``: product of two fixed-point values, arithmetic shift."""
    return wrap32(wrap32(a * b) >> q)


def mulsr(x: int, k: int, s: int) -> int:
    """``(int32_t)(((int32_t)x * k + (1L << (s - 1))) >> s)`` (just ``x * k`` for ``s == 0``).

    Product of a value and a fixed-point constant ``k / 2**s``, rounded to
    nearest (halves toward +inf) with an arithmetic shift. Callers keep
    ``|x * k| < 2**30`` so the rounding term cannot overflow.
    """
    p = wrap32(x * k)
    if s == 0:
        return p
    return wrap32(p + (1 << (s - 1))) >> s


# --- reciprocal and wide products (the adaptive law, firmware/law/adaptive.py) ---------
RECIP_NUM = (1 << 30) - 1
"""Numerator of :func:`recip30`: ``2**30 - 1`` so the quotient always fits 15 bits."""


def recip30(d: int) -> int:
    """``floor((2**30 - 1) / d)`` for a normalised divisor ``2**15 <= d < 2**16``.

    The only division in the firmware, done the way the AVR (no divide
    instruction) does it in ``firmware/avr/adaptive.c``: restoring
    shift-subtract, one quotient bit per step. Because ``d >= 2**15`` the
    quotient is below ``2**15`` (15 bits, 15 steps), and because the top
    15 bits of the numerator are below ``d`` the first partial remainder is
    ``RECIP_NUM >> 15 = 32767 < d``. Result in ``2**14 .. 2**15 - 1``;
    exact (tests/test_cint.py checks every one of the 32768 divisors).
    Cost on the ATmega1284p: see docs/control.md (the adaptive law).
    """
    if not 0x8000 <= d <= 0xFFFF:
        raise ValueError("recip30 takes a normalised divisor 2**15..2**16-1")
    rem = RECIP_NUM >> 15  # 32767, below d
    q = 0
    for _ in range(15):
        rem = (rem << 1) | 1  # the next numerator bit (all ones)
        q <<= 1
        if rem >= d:
            rem -= d
            q |= 1
    return q


def recip_norm(v: int) -> tuple[int, int]:
    """Reciprocal of ``1 <= v <= 2**31 - 1`` as ``(r, e)`` with ``1/v ~ r / 2**e``.

    ``v`` is shifted into ``2**15 <= d < 2**16`` (``d = v >> n`` for ``n > 0``,
    dropping bits; ``d = v << -n`` for ``n <= 0``, exact), ``r = recip30(d)``
    and ``e = 30 + n``. ``r`` lies in ``2**14 .. 2**15 - 1`` (an int16 operand).

    Error bound: ``(1 - 2**-14) / v < r / 2**e < (1 + 2**-15) / v`` (relative
    error in ``(-2**-14, +2**-15)``). Proof: ``d 2**n <= v < (d + 1) 2**n``
    puts ``1/(d 2**n)`` in ``[1/v, (1 + 2**-15)/v)`` (``d >= 2**15``; equal to
    ``1/v`` when ``n <= 0``); ``r = floor((2**30 - 1)/d)`` lies in
    ``((2**30 - 1 - d)/d, (2**30 - 1)/d]``, i.e. within a factor
    ``(1 - 2**-14, 1)`` of ``2**30 / d`` because ``d + 1 <= 2**16``.
    tests/test_cint.py checks the bound exhaustively over ``1 .. 2**17`` and
    by hypothesis over the whole range.
    """
    if not 1 <= v <= INT32_MAX:
        raise ValueError("recip_norm takes 1..2**31-1")
    n = 0
    d = v
    while d >= 0x10000:
        d >>= 1
        n += 1
    while d < 0x8000:
        d <<= 1
        n -= 1
    return recip30(d), 30 + n


def mulsr64(a: int, b: int, s: int) -> int:
    """``(int32_t)(((int64_t)a * b + (1LL << (s - 1))) >> s)`` for int32 ``a``, ``b``, ``1 <= s <= 62``.

    The 64-bit product cannot overflow for int32 operands, so only the final
    conversion wraps (the caller keeps the result in int32; the adaptive law
    saturates where it could leave it). Rounds to nearest, halves toward +inf.
    """
    return wrap32((a * b + (1 << (s - 1))) >> s)
