"""firmware.cint reproduces C (avr-gcc) integer semantics."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from firmware import cint


def test_division_truncates_toward_zero_like_c():
    assert cint.div(7, 2) == 3
    assert cint.div(-7, 2) == -3
    assert cint.div(7, -2) == -3
    assert cint.div(-7, -2) == 3
    assert cint.mod(-7, 2) == -1
    assert cint.mod(7, -2) == 1


@given(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1).filter(bool))
def test_div_and_mod_satisfy_c_identity(a, b):
    assert cint.div(a, b) * b + cint.mod(a, b) == a
    assert abs(cint.mod(a, b)) < abs(b)


def test_wraps_are_twos_complement():
    assert cint.wrap8(128) == -128
    assert cint.wrap16(0x8000) == -32768
    assert cint.wrap16(-32769) == 32767
    assert cint.wrap32(2**31) == -(2**31)
    assert cint.wrapu8(-1) == 255
    assert cint.wrapu16(0x12345) == 0x2345


def test_saturation_clamps_at_type_limits():
    assert cint.sat16(40000) == 32767
    assert cint.sat16(-40000) == -32768
    assert cint.satu8(-3) == 0
    assert cint.satu8(300) == 255


def test_arithmetic_shift_rounds_toward_minus_infinity():
    assert cint.asr(-1, 4) == -1
    assert cint.asr(-17, 4) == -2


@given(st.integers(0, 2**32 - 1))
def test_isqrt32_is_floor_sqrt(x):
    assert cint.isqrt32(x) == math.isqrt(x)


def test_mulsr_rounds_to_nearest_with_halves_up():
    assert cint.mulsr(3, 1, 1) == 2  # 1.5 -> 2
    assert cint.mulsr(-3, 1, 1) == -1  # -1.5 -> -1 (halves toward +inf)
    assert cint.mulsr(5, 3, 2) == 4  # 3.75 -> 4
    assert cint.mulsr(-5, 3, 2) == -4
    assert cint.mulsr(7, 9, 0) == 63


@given(st.integers(-(2**15), 2**15 - 1), st.integers(-(2**14), 2**14 - 1), st.integers(1, 30))
def test_mulsr_is_within_half_an_lsb_of_the_exact_product(x, k, s):
    exact = x * k / 2**s
    assert abs(cint.mulsr(x, k, s) - exact) <= 0.5


# --- reciprocal (the adaptive law's only division) ---------------------------------------
def test_recip30_is_the_exact_floor_for_every_normalised_divisor():
    for d in range(0x8000, 0x10000):
        q = cint.recip30(d)
        assert q == cint.RECIP_NUM // d
        assert 1 << 14 <= q < 1 << 15


def _check_recip_bound(v: int) -> None:
    from fractions import Fraction

    r, e = cint.recip_norm(v)
    assert 1 << 14 <= r < 1 << 15
    rel = Fraction(r, 1 << e) * v - 1
    assert Fraction(-1, 1 << 14) < rel < Fraction(1, 1 << 15), (v, r, e, float(rel))


def test_recip_norm_error_bound_exhaustively_up_to_2_pow_17():
    for v in range(1, (1 << 17) + 1):
        _check_recip_bound(v)


@given(st.integers(1, cint.INT32_MAX))
def test_recip_norm_error_bound_over_the_int32_range(v):
    _check_recip_bound(v)


@given(
    st.integers(cint.INT32_MIN, cint.INT32_MAX),
    st.integers(cint.INT32_MIN, cint.INT32_MAX),
    st.integers(1, 62),
)
def test_mulsr64_rounds_the_exact_product(a, b, s):
    from fractions import Fraction

    exact = Fraction(a * b, 1 << s)
    got = cint.mulsr64(a, b, s)
    if -(1 << 31) <= exact < (1 << 31) - 1:
        assert -Fraction(1, 2) < got - exact <= Fraction(1, 2)
