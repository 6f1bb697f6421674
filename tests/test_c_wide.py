"""firmware/c/wide.c, the exact arithmetic beyond 64 bits that the C uses where the Python's
ints pass int64: every function against Python's int arithmetic on its domain, on the edges
(0, +-1, the int64 and uint64 limits, exact squares and their neighbours) and on
SOFTARM_C_SAMPLES (10^4) random operands of every magnitude each."""

from __future__ import annotations

import math
import os
import random

import pytest

from firmware import fixmath as fm

SAMPLES = int(os.environ.get("SOFTARM_C_SAMPLES", "10000"))
I64_MIN = -(1 << 63)
I64_MAX = (1 << 63) - 1
U64_MAX = (1 << 64) - 1
MASK128 = (1 << 128) - 1
EDGES = [0, 1, -1, 2, -2, I64_MAX, I64_MIN, I64_MIN + 1, 1 << 32, -(1 << 32), (1 << 31) - 1,
         -(1 << 31), (1 << 62), -(1 << 62)]


def i64(r: random.Random) -> int:
    """An int64 of any magnitude (uniform bits shifted right by 0..63, either sign)."""
    return r.randint(I64_MIN, I64_MAX) >> r.randint(0, 63)


def u64(r: random.Random) -> int:
    return r.randint(0, U64_MAX) >> r.randint(0, 63)


def to_wide(ffi, value: int):
    w = ffi.new("wide_t *")
    w.hi = (value & MASK128) >> 64
    w.lo = value & U64_MAX
    return w[0]


def of_wide(w, signed: bool = True) -> int:
    value = (int(w.hi) << 64) | int(w.lo)
    return value - (1 << 128) if signed and value >> 127 else value


def test_products_and_sums_are_exact(core):
    lib, ffi = core
    r = random.Random(1)
    pairs = [(a, b) for a in EDGES for b in EDGES] + [(i64(r), i64(r)) for _ in range(SAMPLES)]
    for a, b in pairs:
        assert of_wide(lib.wide_mul(a, b)) == a * b, (a, b)
        assert of_wide(lib.wide_mul_u64(abs(a) & U64_MAX, abs(b) & U64_MAX), False) == \
            (abs(a) & U64_MAX) * (abs(b) & U64_MAX)
        wa, wb = to_wide(ffi, a * b), to_wide(ffi, a)
        assert of_wide(lib.wide_add(wa, wb)) == a * b + a
        assert of_wide(lib.wide_neg(wa)) == -(a * b)
        assert lib.wide_is_neg(wa) == (a * b < 0)
        assert lib.mag_u64(a) == abs(a) and lib.i64_of_bits(a & U64_MAX) == a


@pytest.mark.parametrize("n", [1, 7, 24, 30, 48, 62, 63])
def test_rounded_shifts_are_the_pythons(core, n: int):
    lib, ffi = core
    r = random.Random(n)
    for _ in range(SAMPLES // 5):
        a, b = i64(r), i64(r) >> 31
        exact = (a * b + (1 << (n - 1))) >> n
        if I64_MIN <= exact <= I64_MAX:  # the stated domain: the result fits int64
            assert lib.mul_shr(a, b, n) == exact, (a, b, n)
            assert lib.wide_shr_round(to_wide(ffi, a * b), n) == exact


def test_square_roots_and_sums_of_squares_are_exact(core):
    lib, ffi = core
    r = random.Random(2)
    roots = [0, 1, 2, (1 << 32) - 1, 1 << 32, (1 << 33) + 5, U64_MAX]
    for root in roots + [u64(r) for _ in range(SAMPLES)]:
        for x in (root * root - 1, root * root, root * root + 1):
            if 0 <= x <= MASK128:
                assert lib.isqrt_wide(to_wide(ffi, x)) == math.isqrt(x), x
    for _ in range(SAMPLES):
        x, y, z = (i64(r) for _ in range(3))
        x, y, z = (max(v, I64_MIN + 1) for v in (x, y, z))  # |v| < 2^63
        assert of_wide(lib.sum_sq3(x, y, z), False) == x * x + y * y + z * z
        assert lib.uwide_le(to_wide(ffi, x * x), to_wide(ffi, y * y)) == (x * x <= y * y)


def test_division_and_saturation_are_fixmaths(core):
    lib, _ = core
    r = random.Random(3)
    for _ in range(SAMPLES):
        a, b, n = i64(r), i64(r), r.randint(0, 32)
        assert lib.div_q_i64(a, b, n) == fm.div_q(a, b, n), (a, b, n)
        q, neg = u64(r) >> r.randint(0, 40), r.random() < 0.5
        assert lib.signed_sat(q, neg) == fm.sat32(-q if neg else q)
    for v, bits in ((0, 0), (1, 1), (-1, 1), (1 << 31, 31), ((1 << 31) - 1, 31), (-(1 << 31), 31)):
        assert lib.fits_bits(v, bits) == (-(1 << bits) < v < (1 << bits))
