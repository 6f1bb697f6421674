"""Fixed-point primitives: worst-case error against math, saturation, rounding, int32 domain."""

from __future__ import annotations

import math
import random

from hypothesis import given
from hypothesis import strategies as st

from firmware import fixmath as fm

INT32 = st.integers(min_value=fm.INT32_MIN, max_value=fm.INT32_MAX)
SHIFT = st.integers(min_value=1, max_value=31)


def is_int32(x: int) -> bool:
    return fm.INT32_MIN <= x <= fm.INT32_MAX


def worst_trig_error_lsb(count: int) -> float:
    rng = random.Random(1)
    worst = 0.0
    for i in range(count):
        raw = rng.randint(fm.INT32_MIN, fm.INT32_MAX) if i % 2 else rng.randint(-(8 << 24), 8 << 24)
        x = raw / 2**24
        worst = max(
            worst,
            abs(fm.q24_sin_q30(raw) / 2**30 - math.sin(x)) * 2**30,
            abs(fm.q24_cos_q30(raw) / 2**30 - math.cos(x)) * 2**30,
        )
    return worst


def test_sin_cos_worst_case_error_is_within_4_lsb_of_q30():
    worst = worst_trig_error_lsb(40000)
    print(f"sin/cos worst error {worst:.2f} LSB of Q30 = {worst / 2**30:.2e}")
    assert worst <= 4.0


def test_sin_cos_exact_landmarks():
    assert fm.q24_sin_q30(0) == 0
    assert fm.q24_cos_q30(0) == fm.Q30_ONE
    assert abs(fm.q24_sin_q30(fm.HALF_PI_Q24) - fm.Q30_ONE) <= 2
    assert abs(fm.q24_cos_q30(fm.PI_Q24) + fm.Q30_ONE) <= 2


def test_atan2_worst_case_error_over_all_scales_and_quadrants():
    rng = random.Random(2)
    worst = 0.0
    for _ in range(20000):
        y = rng.randint(fm.INT32_MIN, fm.INT32_MAX) >> rng.randint(0, 30)
        x = rng.randint(fm.INT32_MIN, fm.INT32_MAX) >> rng.randint(0, 30)
        if x == 0 and y == 0:
            continue
        err = abs(fm.atan2_q29(y, x) / 2**29 - math.atan2(y, x))
        worst = max(worst, min(err, abs(err - 2 * math.pi)))
    print(f"atan2 worst error {worst:.2e} rad = {worst * 2**29:.1f} LSB of Q29")
    assert worst * 2**29 <= 16.0
    assert fm.atan2_q29(0, 0) == 0
    assert fm.atan2_q29(0, -5) == fm.PI_Q29  # (-pi, pi]: the negative x axis is +pi


def test_sqrt_is_correctly_rounded():
    rng = random.Random(3)
    for _ in range(20000):
        raw = rng.randint(0, fm.INT32_MAX) >> rng.randint(0, 30)
        exact = math.sqrt(raw / 2**24) * 2**24
        assert abs(fm.q24_sqrt(raw) - exact) <= 0.5 + 1e-6
        exact30 = math.sqrt(raw / 2**30) * 2**30
        assert abs(fm.q30_sqrt(raw) - exact30) <= 0.5 + 1e-6
    assert fm.q24_sqrt(-5) == 0
    assert fm.isqrt_u64(2**64 - 1) == 2**32 - 1


def test_division_is_correctly_rounded_and_saturates():
    rng = random.Random(4)
    for _ in range(20000):
        a = rng.randint(fm.INT32_MIN, fm.INT32_MAX) >> rng.randint(0, 30)
        b = rng.randint(fm.INT32_MIN, fm.INT32_MAX) >> rng.randint(0, 30)
        if b == 0:
            continue
        exact = a * 2**24 / b
        got = fm.q24_div(a, b)
        if fm.INT32_MIN <= exact <= fm.INT32_MAX:
            assert abs(got - exact) <= 0.5 + 1e-9
        else:
            assert got == (fm.INT32_MAX if exact > 0 else fm.INT32_MIN)
    assert fm.q24_div(5, 0) == fm.INT32_MAX
    assert fm.q24_div(-5, 0) == fm.INT32_MIN
    assert fm.q24_div(0, 0) == 0


def test_wide_division_matches_exact_ratio():
    rng = random.Random(5)
    for _ in range(20000):
        num = rng.randint(-(2**62), 2**62) >> rng.randint(0, 60)
        den = rng.randint(1, 2**62) >> rng.randint(0, 60)
        if den == 0:
            continue
        exact = num * 2**24 / den
        got = fm.div_wide_q(num, den, 24)
        if abs(exact) < 2**31 - 1:
            assert abs(got - exact) <= 1.0 + abs(exact) * 2**-31
        else:
            assert got == (fm.INT32_MAX if exact > 0 else fm.INT32_MIN)


def test_right_shift_rounds_half_up_with_arithmetic_shift_of_negatives():
    assert fm.shr_round(3, 1) == 2  # 1.5 -> 2
    assert fm.shr_round(-3, 1) == -1  # -1.5 -> -1 (half up)
    assert fm.shr_round(-5, 2) == -1  # -1.25 -> -1
    assert fm.shr_round(-7, 2) == -2  # -1.75 -> -2
    assert -7 >> 2 == -2  # the arithmetic (floor) shift the C port must use


@given(INT32, INT32)
def test_add_sub_saturate_instead_of_wrapping(a: int, b: int):
    assert fm.add_sat(a, b) == max(fm.INT32_MIN, min(fm.INT32_MAX, a + b))
    assert fm.sub_sat(a, b) == max(fm.INT32_MIN, min(fm.INT32_MAX, a - b))


@given(INT32, INT32, SHIFT)
def test_mul_saturates_and_rounds(a: int, b: int, n: int):
    got = fm.mul_q(a, b, n)
    exact = a * b / 2**n
    assert is_int32(got)
    if fm.INT32_MIN <= exact <= fm.INT32_MAX:
        assert abs(got - exact) <= 0.5
    else:
        assert got == (fm.INT32_MAX if exact > 0 else fm.INT32_MIN)
    assert fm.q24_mul(a, b) == fm.mul_q(a, b, 24)
    assert fm.q30_mul(a, b) == fm.mul_q(a, b, 30)


@given(INT32, st.integers(min_value=0, max_value=31))
def test_shifts_never_wrap(a: int, n: int):
    assert is_int32(fm.shl_sat(a, n))
    assert fm.shl_sat(a, n) == max(fm.INT32_MIN, min(fm.INT32_MAX, a << n))
    if n >= 1:
        assert is_int32(fm.shr_round_sat(a, n))


@given(INT32, INT32)
def test_every_primitive_is_total_over_int32(a: int, b: int):
    for value in (
        fm.neg_sat(a), fm.abs_sat(a), fm.q24_div(a, b), fm.div_q(a, b, 30), fm.q24_sqrt(a),
        fm.q30_sqrt(a), fm.q24_sin_q30(a), fm.q24_cos_q30(a), fm.atan2_q24(a, b),
        fm.q30_hypot(a, b), fm.wrap_angle_q24(a),
    ):
        assert is_int32(value)
    assert -fm.Q30_ONE <= fm.q24_sin_q30(a) <= fm.Q30_ONE
    assert -fm.PI_Q24 < fm.wrap_angle_q24(a) <= fm.PI_Q24


def test_config_conversion_names_the_bad_field():
    assert fm.q24_from_float(0.205, "module_length") == round(0.205 * 2**24)
    for bad in (float("nan"), float("inf"), 1e9, "x", True):
        try:
            fm.q24_from_float(bad, "kp_gain")
        except ValueError as exc:
            assert "kp_gain" in str(exc)
        else:
            raise AssertionError(f"{bad!r} accepted")


@given(st.integers(min_value=0, max_value=2**64 - 1))
def test_integer_square_root_is_exact_over_the_uint64_domain(x: int):
    assert fm.isqrt_u64(x) == math.isqrt(x)
