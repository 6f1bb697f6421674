"""The Cortex-M0+'s own division paths, run on the emulated core against the Python firmware.

On ARMv6-M (no divide instruction) fixmath's div_wide_q and wide.c's div_q_i64 divide by a
divisor above 2^31 with their own shift-and-subtract loops instead of libgcc's __udivmoddi4
(about 470 bytes of flash: div_u64_u32_long, and div_q_i64's 96-bit long division taken for a
64-bit dividend too). Those branches exist only in the M0+ build, so the host's tests
(tests/test_c_fixmath.py, tests/test_c_wide.py) never run them: here each function is called
on the M0+ image with operands that reach every branch (divisors on both sides of 2^31 and
2^32, quotients on both sides of the saturation) and compared with the Python's
fixmath.div_wide_q and fixmath.div_q (which take any int). div_u64_u32_long is the same on
every target and is compared with Python's integer division on the host build as well.
"""

from __future__ import annotations

import random

import pytest
from c_checks import unavailable
from cortexm_checks import m0plus_image

from firmware import fixmath as fm

U32 = (1 << 32) - 1
U64 = (1 << 64) - 1
I64_MIN = -(1 << 63)
I64_MAX = (1 << 63) - 1
SAMPLES = 600
FUNCTIONS = ("div_wide_q", "div_q_i64", "div_u64_u32_long")


@pytest.fixture(scope="module")
def m0plus(tmp_path_factory):
    """An M0+ image holding the three divisions (and what they reach)."""
    return m0plus_image(tmp_path_factory, "divisions",  # the library holds them
                        '#include "fixmath.h"\nint32_t division_image;\n', FUNCTIONS)


def words(value: int) -> tuple[int, int]:
    """An (u)int64 as the AAPCS passes it: low word, high word."""
    value &= U64
    return value & U32, value >> 32


def i32(word: int) -> int:
    return word - (1 << 32) if word >> 31 else word


def long_cases(r: random.Random) -> list[tuple[int, int]]:
    """(num, den) with 2^31 < den < 2^32 (the long form's domain) and a few below: the edges
    of its 16-, 8- and 4-bit skips and of the quotient's 2^32, and random pairs."""
    dens = [(1 << 31) + 1, (1 << 31) + 2, U32, U32 - 1, 0xC000_0000, 0x8000_FFFF, 3, 1 << 31]
    cases = [(num, d) for d in dens
             for num in (0, 1, d - 1, d, d << 31, (d << 32) - 1, d << 32, U64,
                         *(((d >> k) << (32 + k)) + e for k in (4, 8, 16) for e in (-1, 0)))
             if 0 <= num <= U64]
    for _ in range(SAMPLES):
        d = r.randint((1 << 31) + 1, U32)
        cases.append((r.randint(0, U64) >> r.randint(0, 63), d))
        cases.append((min(r.randint(0, U32) * d + r.randint(0, d - 1), U64), d))
    return cases


def test_the_long_division_is_exact_on_the_core(m0plus):
    bad = []
    for num, d in long_cases(random.Random(31)):
        got = m0plus.call("div_u64_u32_long", *words(num), d)
        if got != min(num // d, U32):
            bad.append((num, d, got))
    assert bad == [], bad[:3]


def test_the_long_division_is_exact_on_the_host():
    from hil_sim import cfirmware
    try:
        lib, _ = cfirmware.load()
    except cfirmware.CBuildError as exc:
        unavailable(str(exc))
    bad = [(num, d) for num, d in long_cases(random.Random(32))
           if lib.div_u64_u32_long(num, d) != min(num // d, U32)]
    assert bad == [], bad[:3]


def wide_operands(r: random.Random) -> tuple[int, int, int]:
    """div_wide_q's (num, den, n), |den| < 2^63: half of the denominators normalise to
    (2^31, 2^32) (the long form), the rest anywhere; quotients near the saturation."""
    n = r.randint(0, 31)
    if r.random() < 0.5:
        den = r.randint((1 << 31) + 1, U32) << r.randint(0, 30)
    else:
        den = r.randint(1, I64_MAX) >> r.randint(0, 62)
    den = min(den, I64_MAX)
    if r.random() < 0.5:  # a quotient around 2^(31 - n), whole-part saturation's edge
        num = min(max(den * (1 << (31 - n)) + r.randint(-den, den), 0), I64_MAX)
    else:
        num = r.randint(0, I64_MAX) >> r.randint(0, 63)
    return (-num if r.random() < 0.5 else num), (-den if r.random() < 0.5 else den), n


def test_div_wide_q_on_the_core_is_the_pythons(m0plus):
    r = random.Random(33)
    cases = [wide_operands(r) for _ in range(SAMPLES)]
    cases += [(num, den, n) for den in ((1 << 31) + 1, U32, -(U32 << 20), 1 << 31)
              for num in (0, 1, -1, I64_MAX, I64_MIN + 1, den, -den) for n in (0, 16, 30)]
    bad = []
    for num, den, n in cases:
        got = i32(m0plus.call("div_wide_q", *words(num), *words(den), n))
        if got != fm.div_wide_q(num, den, n):
            bad.append((num, den, n, got))
    assert bad == [], bad[:3]


def test_div_q_i64_on_the_core_is_the_pythons(m0plus):
    """Divisors on both sides of 2^31 and 2^32 with dividends below 2^64 after the shift
    (the branch that no longer calls __udivmoddi4) and above it."""
    r = random.Random(34)
    cases = []
    for _ in range(SAMPLES):
        n = r.randint(0, 32)
        b = r.choice((r.randint((1 << 31) + 1, U32),
                      r.randint(1 << 32, I64_MAX) >> r.randint(0, 30), r.randint(1, 1 << 31)))
        a = r.randint(0, I64_MAX) >> r.randint(0, 63)
        if r.random() < 0.5:
            a >>= n  # |a| 2^n below 2^64: the dividend's high word zero
        cases.append((-a if r.random() < 0.5 else a, -b if r.random() < 0.5 else b, n))
    cases += [(a, b, n) for b in ((1 << 31) + 1, U32, 1 << 32, I64_MAX)
              for a in (0, 1, -1, b, b >> 1, (b << 31) >> 24, I64_MAX) for n in (0, 24, 32)]
    bad = []
    for a, b, n in cases:
        a, b = max(min(a, I64_MAX), I64_MIN), max(min(b, I64_MAX), I64_MIN)
        got = i32(m0plus.call("div_q_i64", *words(a), *words(b), n))
        if got != fm.div_q(a, b, n):
            bad.append((a, b, n, got))
    assert bad == [], bad[:3]
