"""Fixed-point primitives of the module firmware (the libfixmath / CMSIS-DSP of this project).

Flat functions, one job each, the number format in the name, no hidden state. Every value is a
signed 32-bit integer (int32_t in C); products and shifted dividends use 64-bit intermediates
(int64_t), exactly as a Cortex-M port computes them. Python integers never overflow, so every
function saturates its result to int32 explicitly: nothing ever wraps.

Number formats (a value v is stored as the integer round(v * 2**f)):

==========  ======  ============================================  ==============  ============
format      frac f  quantities                                    range           resolution
==========  ======  ============================================  ==============  ============
Q24 (Q7.24)   24    lengths, positions [m], curvature [1/m],      +-128           5.96e-8
                    angles [rad], gains, rates, Jacobian entries
Q30 (Q1.30)   30    sin, cos, rotation-matrix entries, unit       +-2             9.31e-10
                    vectors, normalised intermediates
Q29 (Q2.29)   29    angles inside atan2 (+-pi)                     +-4             1.86e-9
Q16 (Q15.16)  16    pressures [kPa]                               +-32768         1.53e-5
Q12 (Q19.12)  12    loads: forces [N], moments [N m], and the     +-524288        2.44e-4
                    dynamic controller's gains
==========  ======  ============================================  ==============  ============

Rounding: every right shift by n > 0 that drops bits rounds half up, ``(x + (1 << (n-1))) >> n``
with an ARITHMETIC shift (floor) of negative numbers. Python's ``>>`` on a negative int is an
arithmetic shift; in C the port must use ``>>`` on int64_t, which GCC and Clang for ARM and x86
implement as arithmetic (C23 and C++20 define it so). Division rounds half away from zero and is
computed on magnitudes (unsigned division in C), so it does not depend on C's truncation rule.

Errors against ``math`` (measured in tests/test_fixmath.py over dense sweeps): sin/cos <= 4 LSB
of Q30 (< 4e-9); atan2 <= 16 LSB of Q29 (< 3e-8 rad); sqrt and division are correctly rounded to
within 1 LSB of their output format.
"""

from __future__ import annotations

INT32_MAX: int = 2147483647
INT32_MIN: int = -2147483648

Q24_ONE: int = 1 << 24
Q30_ONE: int = 1 << 30
Q29_ONE: int = 1 << 29
Q16_ONE: int = 1 << 16

# pi and its fractions, rounded to nearest.
PI_Q29: int = 1686629713  # pi * 2**29
HALF_PI_Q29: int = 843314857
HALF_PI_Q40: int = 1727108826179  # pi/2 * 2**40
PI_Q24: int = 52707179  # pi * 2**24
HALF_PI_Q24: int = 26353589

# Taylor coefficients for |x| <= pi/4 in Q30: truncation error < 2e-9 for sin, < 1e-10 for cos.
_SIN_C3: int = -178956971  # -1/6
_SIN_C5: int = 8947849  # 1/120
_SIN_C7: int = -213044  # -1/5040
_SIN_C9: int = 2959  # 1/362880
_COS_C2: int = -536870912  # -1/2
_COS_C4: int = 44739243  # 1/24
_COS_C6: int = -1491308  # -1/720
_COS_C8: int = 26631  # 1/40320
_COS_C10: int = -296  # -1/3628800

# CORDIC: atan(2**-i) in Q29 for i = 0..29, and the inverse gain 1/prod(sqrt(1 + 2**-2i)) in Q30.
CORDIC_ITERATIONS: int = 30
CORDIC_ATAN_Q29: tuple[int, ...] = (
    421657428, 248918915, 131521918, 66762579, 33510843, 16771758, 8387925, 4194219,
    2097141, 1048575, 524288, 262144, 131072, 65536, 32768, 16384,
    8192, 4096, 2048, 1024, 512, 256, 128, 64,
    32, 16, 8, 4, 2, 1,
)
CORDIC_INV_GAIN_Q30: int = 652032874


def sat32(x: int) -> int:
    """Clamp an integer to the int32 range [-2**31, 2**31 - 1]."""
    if x > INT32_MAX:
        return INT32_MAX
    if x < INT32_MIN:
        return INT32_MIN
    return x


def add_sat(a: int, b: int) -> int:
    """a + b in any common Q format, saturated to int32."""
    return sat32(a + b)


def sub_sat(a: int, b: int) -> int:
    """a - b in any common Q format, saturated to int32."""
    return sat32(a - b)


def neg_sat(a: int) -> int:
    """-a, saturated (the negation of INT32_MIN is INT32_MAX)."""
    return sat32(-a)


def abs_sat(a: int) -> int:
    """|a|, saturated (|INT32_MIN| is INT32_MAX)."""
    if a < 0:
        return sat32(-a)
    return a


def clamp(x: int, lo: int, hi: int) -> int:
    """x limited to [lo, hi] (same Q format for all three)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


def shr_round(x: int, n: int) -> int:
    """x / 2**n rounded half up (arithmetic shift), n >= 1; not saturated (int64 in C)."""
    return (x + (1 << (n - 1))) >> n


def shr_round_sat(x: int, n: int) -> int:
    """x / 2**n rounded half up, saturated to int32; n >= 1."""
    return sat32((x + (1 << (n - 1))) >> n)


def shl_sat(x: int, n: int) -> int:
    """x * 2**n saturated to int32, n >= 0 (C: check the headroom before shifting)."""
    return sat32(x << n)


def mul_q(a: int, b: int, n: int) -> int:
    """(a * b) / 2**n rounded half up, saturated: Qa x Qb -> Q(a + b - n); n >= 1."""
    return sat32((a * b + (1 << (n - 1))) >> n)


def q24_mul(a: int, b: int) -> int:
    """Q24 x Q24 -> Q24, rounded, saturated."""
    return sat32((a * b + 8388608) >> 24)


def q30_mul(a: int, b: int) -> int:
    """Q30 x Q30 -> Q30 (also Q24 x Q30 -> Q24), rounded, saturated."""
    return sat32((a * b + 536870912) >> 30)


def div_q(a: int, b: int, n: int) -> int:
    """(a * 2**n) / b rounded half away from zero, saturated; b = 0 gives the signed limit.

    Qa / Qb -> Q(a - b + n). The quotient is computed on magnitudes (unsigned in C).
    """
    neg = (a < 0) != (b < 0)
    ua = -a if a < 0 else a
    ub = -b if b < 0 else b
    if ub == 0:
        if ua == 0:
            return 0
        return INT32_MIN if neg else INT32_MAX
    quotient = ((ua << n) + (ub >> 1)) // ub
    if neg:
        return sat32(-quotient)
    return sat32(quotient)


def div_wide_q(num: int, den: int, n: int) -> int:
    """(num * 2**n) / den for int64 num and den (|den| < 2**63), rounded, saturated to int32.

    For wide intermediates (e.g. Q60 / Q60): den is first normalised below 2**32 (num shifted
    by the same amount), then the quotient is formed as integer part and fraction so that no
    intermediate exceeds 64 bits in the C port. n <= 31. den = 0 gives the signed limit.
    """
    neg = (num < 0) != (den < 0)
    un = -num if num < 0 else num
    ud = -den if den < 0 else den
    while ud >= (1 << 32):
        un >>= 1
        ud >>= 1
    if ud == 0:
        if un == 0:
            return 0
        return INT32_MIN if neg else INT32_MAX
    whole = un // ud
    if whole >= (1 << (31 - n)):
        return INT32_MIN if neg else INT32_MAX
    frac = ((un - whole * ud) << n) + (ud >> 1)
    quotient = (whole << n) + frac // ud
    if neg:
        return sat32(-quotient)
    return sat32(quotient)


def q24_div(a: int, b: int) -> int:
    """Q24 / Q24 -> Q24, rounded, saturated."""
    return div_q(a, b, 24)


def isqrt_u64(x: int) -> int:
    """floor(sqrt(x)) for 0 <= x < 2**64 by Newton's iteration; x <= 0 -> 0.

    The start 2**ceil(bits / 2) lies above the root, so the iterates decrease monotonically to
    floor(sqrt(x)) (C: the bit count is 64 - __builtin_clzll(x); at most 6 iterations).
    """
    if x <= 0:
        return 0
    r = 1 << ((x.bit_length() + 1) >> 1)
    while True:
        nxt = (r + x // r) >> 1
        if nxt >= r:
            return r
        r = nxt


def q24_sqrt(x: int) -> int:
    """sqrt of a Q24 value -> Q24, rounded to nearest; x <= 0 -> 0 (documented clamp)."""
    if x <= 0:
        return 0
    wide = x << 26  # Q50: sqrt gives Q25, then round to Q24
    root = isqrt_u64(wide)
    return sat32((root + 1) >> 1)


def q30_sqrt(x: int) -> int:
    """sqrt of a Q30 value -> Q30, rounded to nearest; x <= 0 -> 0."""
    if x <= 0:
        return 0
    root = isqrt_u64(x << 32)  # Q62 -> Q31
    return sat32((root + 1) >> 1)


def _sin_poly_q30(r: int) -> int:
    """sin(r) for |r| <= pi/4, r and result in Q30 (Horner, int64 intermediates)."""
    r2 = (r * r + 536870912) >> 30
    t = _SIN_C9
    t = _SIN_C7 + ((r2 * t + 536870912) >> 30)
    t = _SIN_C5 + ((r2 * t + 536870912) >> 30)
    t = _SIN_C3 + ((r2 * t + 536870912) >> 30)
    t = (r2 * t + 536870912) >> 30
    return r + ((r * t + 536870912) >> 30)


def _cos_poly_q30(r: int) -> int:
    """cos(r) for |r| <= pi/4, r and result in Q30."""
    r2 = (r * r + 536870912) >> 30
    t = _COS_C10
    t = _COS_C8 + ((r2 * t + 536870912) >> 30)
    t = _COS_C6 + ((r2 * t + 536870912) >> 30)
    t = _COS_C4 + ((r2 * t + 536870912) >> 30)
    t = _COS_C2 + ((r2 * t + 536870912) >> 30)
    return Q30_ONE + ((r2 * t + 536870912) >> 30)


def _quadrant_reduce(angle_q24: int) -> int:
    """Split |angle| = n pi/2 + r, |r| <= pi/4: n mod 4 in bits 32..33 of the result, r in Q30
    biased by 2**31 in bits 0..31 (no shared scratch: safe from any task; C: two locals)."""
    mag = (-angle_q24 if angle_q24 < 0 else angle_q24) << 16  # Q40, < 2**47
    n = (mag + (HALF_PI_Q40 >> 1)) // HALF_PI_Q40
    rem = mag - n * HALF_PI_Q40
    return ((n & 3) << 32) | (((rem + 512) >> 10) + 2147483648)


def q24_sin_q30(angle_q24: int) -> int:
    """sin of an angle in Q24 radians (any int32 value) -> Q30."""
    reduced = _quadrant_reduce(angle_q24)
    quadrant = reduced >> 32
    r = (reduced & 0xFFFFFFFF) - 2147483648
    if quadrant == 0:
        value = _sin_poly_q30(r)
    elif quadrant == 1:
        value = _cos_poly_q30(r)
    elif quadrant == 2:
        value = -_sin_poly_q30(r)
    else:
        value = -_cos_poly_q30(r)
    if angle_q24 < 0:
        value = -value
    return clamp(value, -Q30_ONE, Q30_ONE)


def q24_cos_q30(angle_q24: int) -> int:
    """cos of an angle in Q24 radians (any int32 value) -> Q30."""
    reduced = _quadrant_reduce(angle_q24)
    quadrant = reduced >> 32
    r = (reduced & 0xFFFFFFFF) - 2147483648
    if quadrant == 0:
        value = _cos_poly_q30(r)
    elif quadrant == 1:
        value = -_sin_poly_q30(r)
    elif quadrant == 2:
        value = -_cos_poly_q30(r)
    else:
        value = _sin_poly_q30(r)
    return clamp(value, -Q30_ONE, Q30_ONE)


def q24_sin_cos_q30(angle_q24: int, out2: list[int]) -> None:
    """sin and cos of an angle in Q24 radians -> out2[0], out2[1] in Q30 (one reduction; the
    caller's buffer, so it is safe from any task: arm_sin_cos_q31 style)."""
    reduced = _quadrant_reduce(angle_q24)
    quadrant = reduced >> 32
    r = (reduced & 0xFFFFFFFF) - 2147483648
    ps = _sin_poly_q30(r)
    pc = _cos_poly_q30(r)
    if quadrant == 0:
        s = ps
        c = pc
    elif quadrant == 1:
        s = pc
        c = -ps
    elif quadrant == 2:
        s = -ps
        c = -pc
    else:
        s = -pc
        c = ps
    if angle_q24 < 0:
        s = -s
    out2[0] = clamp(s, -Q30_ONE, Q30_ONE)
    out2[1] = clamp(c, -Q30_ONE, Q30_ONE)


def atan2_q29(y: int, x: int) -> int:
    """atan2(y, x) for integers of any one common scale -> angle in Q29 radians, (-pi, pi].

    CORDIC vectoring with the inputs first normalised to 2**28 <= max(|x|, |y|) < 2**29 so the
    result keeps full precision whatever the input scale. atan2(0, 0) = 0.
    """
    if y == 0:
        return PI_Q29 if x < 0 else 0
    if x == 0:
        return HALF_PI_Q29 if y > 0 else -HALF_PI_Q29
    ax = -x if x < 0 else x
    ay = -y if y < 0 else y
    big = ax if ax > ay else ay
    shift = 0
    while big < (1 << 28):
        big <<= 1
        shift += 1
    while big >= (1 << 29):
        big >>= 1
        shift -= 1
    if shift >= 0:
        xv = x << shift
        yv = y << shift
    else:
        xv = x >> -shift
        yv = y >> -shift
    angle = 0
    if xv < 0:  # rotate by +-pi into the right half plane
        if yv >= 0:
            angle = PI_Q29
        else:
            angle = -PI_Q29
        xv = -xv
        yv = -yv
    i = 0
    while i < CORDIC_ITERATIONS:
        if yv > 0:
            x_next = xv + (yv >> i)
            yv = yv - (xv >> i)
            angle += CORDIC_ATAN_Q29[i]
        else:
            x_next = xv - (yv >> i)
            yv = yv + (xv >> i)
            angle -= CORDIC_ATAN_Q29[i]
        xv = x_next
        i += 1
    if angle > PI_Q29:
        angle -= 2 * PI_Q29
    elif angle <= -PI_Q29:
        angle += 2 * PI_Q29
    return angle


def atan2_q24(y: int, x: int) -> int:
    """atan2(y, x) for integers of one common scale -> Q24 radians, (-pi, pi]."""
    return (atan2_q29(y, x) + 16) >> 5


def q30_hypot(x: int, y: int) -> int:
    """sqrt(x**2 + y**2) for Q30 (or any common Q) inputs, same format, saturated."""
    return sat32(isqrt_u64(x * x + y * y))


def wrap_angle_q24(angle_q24: int) -> int:
    """Angle in Q24 radians wrapped to (-pi, pi]."""
    two_pi = 2 * PI_Q24
    a = angle_q24
    while a > PI_Q24:
        a -= two_pi
    while a <= -PI_Q24:
        a += two_pi
    return a


def q24_from_float(value: float, name: str) -> int:
    """Convert a configuration float to Q24 at init (never in a step); ValueError names it."""
    return _from_float(value, 24, name)


def q30_from_float(value: float, name: str) -> int:
    """Convert a configuration float to Q30 at init; ValueError names the field."""
    return _from_float(value, 30, name)


def q16_from_float(value: float, name: str) -> int:
    """Convert a configuration float to Q16 at init; ValueError names the field."""
    return _from_float(value, 16, name)


def q8_from_float(value: float, name: str) -> int:
    """Convert a configuration float to Q8 at init; ValueError names the field."""
    return _from_float(value, 8, name)


def q12_from_float(value: float, name: str) -> int:
    """Convert a configuration float to Q12 at init; ValueError names the field."""
    return _from_float(value, 12, name)


def _from_float(value: float, frac_bits: int, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    if value != value or value in (float("inf"), float("-inf")):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    raw = round(value * (1 << frac_bits))
    if raw > INT32_MAX or raw < INT32_MIN:
        limit = INT32_MAX / (1 << frac_bits)
        raise ValueError(f"{name}: {value!r} is outside the Q{frac_bits} range +-{limit:.6g}")
    return raw
