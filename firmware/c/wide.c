/* Exact integer arithmetic beyond 64 bits: see wide.h. */
#include "wide.h"

#include "fixmath.h"

#define LOW32 UINT64_C(0xFFFFFFFF)

#if defined(__GNUC__)
#define WIDE_INLINE inline __attribute__((always_inline))
#else
#define WIDE_INLINE inline
#endif

/* a deep or wide path in a frame of its own, not under its caller's other calls */
#if defined(__GNUC__)
#define WIDE_NOINLINE __attribute__((noinline))
#else
#define WIDE_NOINLINE
#endif

/* |v| as uint64 (INT64_MIN included) */
uint64_t mag_u64(int64_t v) { return v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v; }

/* the int64 of the two's complement bits u (no implementation-defined conversion) */
int64_t i64_of_bits(uint64_t u)
{
    return u <= (uint64_t)INT64_MAX ? (int64_t)u : -(int64_t)(~u) - 1;
}

/* 1 if -2^bits < v < 2^bits, 0 <= bits <= 62; bits = 31 (every caller's fast-path test) is
 * read off the words: the high word the sign extension of the low word's top bit, v != -2^31
 * (no 64-bit variable shift, a library call on a 32-bit core) */
int fits_bits(int64_t v, int bits)
{
    if (bits == 31) {
        uint32_t hi = (uint32_t)((uint64_t)v >> 32);
        uint32_t top = (uint32_t)v >> 31;
        return hi == 0u - top && v != -(INT64_C(1) << 31);
    }
    return v > -(INT64_C(1) << bits) && v < (INT64_C(1) << bits);
}

/* 1 if x < 0 (two's complement) */
int wide_is_neg(wide_t x) { return (x.hi >> 63) != 0u; }

/* -x modulo 2^128 */
wide_t wide_neg(wide_t x)
{
    wide_t r;
    r.lo = (uint64_t)0 - x.lo;
    r.hi = ~x.hi + (x.lo == 0u ? UINT64_C(1) : UINT64_C(0));
    return r;
}

/* x + y modulo 2^128 */
wide_t wide_add(wide_t x, wide_t y)
{
    wide_t r;
    r.lo = x.lo + y.lo;
    r.hi = x.hi + y.hi + (r.lo < x.lo ? UINT64_C(1) : UINT64_C(0));
    return r;
}

/* a b for unsigned 32-bit operands, exact: from 16-bit halves on ARMv6-M (which has no
 * 32x32->64 multiply; a leaf, where libgcc's 64x64 __aeabi_lmul is a call and a frame), the
 * compiler's product (one UMULL) elsewhere */
static uint64_t mul_u32(uint32_t a, uint32_t b)
{
#if defined(__ARM_ARCH_6M__)
    uint32_t al = a & 0xFFFFu;
    uint32_t ah = a >> 16;
    uint32_t bl = b & 0xFFFFu;
    uint32_t bh = b >> 16;
    uint32_t lo = al * bl;
    uint32_t m1 = ah * bl;
    uint32_t m2 = al * bh;
    uint32_t mid = (lo >> 16) + (m1 & 0xFFFFu) + (m2 & 0xFFFFu); /* < 3 2^16 */
    uint32_t hi = ah * bh + (m1 >> 16) + (m2 >> 16) + (mid >> 16);
    return ((uint64_t)hi << 32) | ((mid << 16) | (lo & 0xFFFFu));
#else
    return (uint64_t)a * b;
#endif
}

/* ua ub for unsigned 64-bit operands, exact (schoolbook on 32-bit halves); its body is
 * inlined into wide_mul, one frame instead of two under the callers of wide_mul (the paper
 * law's leader, the deepest kinematic stack, is one) */
static WIDE_INLINE wide_t mul_u64_wide(uint64_t ua, uint64_t ub)
{
    uint32_t a0 = (uint32_t)ua;
    uint32_t a1 = (uint32_t)(ua >> 32);
    uint32_t b0 = (uint32_t)ub;
    uint32_t b1 = (uint32_t)(ub >> 32);
    uint64_t p00 = mul_u32(a0, b0);
    uint64_t p01 = mul_u32(a0, b1);
    uint64_t p10 = mul_u32(a1, b0);
    uint64_t mid = (p00 >> 32) + (p01 & LOW32) + (p10 & LOW32);
    wide_t r;
    r.lo = (mid << 32) | (p00 & LOW32);
    r.hi = mul_u32(a1, b1) + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
    return r;
}

/* the same, one copy that sum_sq3 and isqrt_wide call (inlined into both it was about 250
 * bytes more of M0+ flash; they are the planner's and the command guard's, not under the
 * deepest stack) */
static WIDE_NOINLINE wide_t mul_u64_call(uint64_t ua, uint64_t ub) { return mul_u64_wide(ua, ub); }

wide_t wide_mul_u64(uint64_t ua, uint64_t ub) { return mul_u64_wide(ua, ub); }

/* a b, exact, two's complement (wide_neg's negation in place: no call under this frame) */
wide_t wide_mul(int64_t a, int64_t b)
{
    wide_t r = mul_u64_wide(mag_u64(a), mag_u64(b));
    if ((a < 0) != (b < 0)) {
        r.hi = ~r.hi + (r.lo == 0u ? UINT64_C(1) : UINT64_C(0));
        r.lo = (uint64_t)0 - r.lo;
    }
    return r;
}

/* 1 if x <= y for unsigned 128-bit values */
int uwide_le(wide_t x, wide_t y) { return x.hi < y.hi || (x.hi == y.hi && x.lo <= y.lo); }

/* floor((x + 2^(n-1)) / 2^n), 1 <= n <= 63, for a result that fits int64 (the Python's
 * (x + R) >> n) */
int64_t wide_shr_round(wide_t x, int n)
{
    wide_t half;
    half.hi = 0u;
    half.lo = UINT64_C(1) << (n - 1);
    x = wide_add(x, half);
    return i64_of_bits((x.lo >> n) | (x.hi << (64 - n)));
}

/* (a b + 2^(n-1)) >> n exactly, 1 <= n <= 63; the result must fit int64 */
int64_t mul_shr(int64_t a, int64_t b, int n)
{
    if (fits_bits(a, 31) && fits_bits(b, 31)) {
        return (mul_i32((int32_t)a, (int32_t)b) + (INT64_C(1) << (n - 1))) >> n; /* |a b| < 2^62 */
    }
    return wide_shr_round(wide_mul(a, b), n);
}

/* x^2 + y^2 + z^2 for |x|, |y|, |z| < 2^63, unsigned 128 bits (never wraps below 3 2^126):
 * the squares in a loop (84 bytes of M0+ flash fewer than three calls) */
wide_t sum_sq3(int64_t x, int64_t y, int64_t z)
{
    int64_t v[3];
    wide_t sum;
    int k;
    v[0] = x;
    v[1] = y;
    v[2] = z;
    sum.hi = 0u;
    sum.lo = 0u;
    for (k = 0; k < 3; k++) {
        uint64_t m = mag_u64(v[k]);
        sum = wide_add(sum, mul_u64_call(m, m));
    }
    return sum;
}

/* floor(sqrt(x)) for an unsigned 128-bit x (fixmath's isqrt_u64, which the Python's int
 * runs for any width): isqrt_u64 below 2^64, else bit by bit (the root is < 2^64) */
uint64_t isqrt_wide(wide_t x)
{
    uint64_t root = 0u;
    int bit;
    if (x.hi == 0u) {
        return isqrt_u64(x.lo);
    }
    for (bit = 63; bit >= 0; bit--) {
        uint64_t trial = root | (UINT64_C(1) << bit);
        if (uwide_le(mul_u64_call(trial, trial), x)) {
            root = trial;
        }
    }
    return root;
}

/* a quotient of magnitude q with its sign, saturated to int32 (fixmath's sat32(+-q)) */
int32_t signed_sat(uint64_t q, int neg)
{
    if (neg) {
        return q > (uint64_t)INT32_MAX + 1u ? INT32_MIN : (int32_t)(-(int64_t)q);
    }
    return q > (uint64_t)INT32_MAX ? INT32_MAX : (int32_t)q;
}

/* div_q_i64's long division of the 96-bit dividend hi:lo (hi:lo < ub 2^32) by ub: the
 * quotient (< 2^32), a frame of its own. The dividend's low word enters from its top bit and
 * the quotient from the bottom, one constant shift each (a variable 64-bit shift is a libgcc
 * call on the M0+); rem < ub <= 2^63, so 2 rem + 1 fits 64 bits */
static WIDE_NOINLINE uint64_t div_96_by_64(uint64_t hi, uint64_t lo, uint64_t ub)
{
    uint64_t rem = (hi << 32) | (lo >> 32); /* (hi:lo) / 2^32 < |b| */
    uint32_t bits = (uint32_t)lo;
    uint32_t q = 0u;
    int i;
    for (i = 0; i < 32; i++) {
        rem = (rem << 1) | (bits >> 31);
        bits <<= 1;
        q <<= 1;
        if (rem >= ub) {
            rem -= ub;
            q |= 1u;
        }
    }
    return q;
}

/* fixmath's div_q(a, b, n), 0 <= n <= 32, for int64 a and b (the Python's div_q takes any
 * int): ((|a| 2^n + |b| / 2) / |b|) on magnitudes, the dividend in 96 bits where it passes
 * 64; a quotient >= 2^32 saturates whatever its sign, a smaller one is found by long
 * division (div_96_by_64: the remainder stays below |b| <= 2^63). */
int32_t div_q_i64(int64_t a, int64_t b, int n)
{
    int neg = (a < 0) != (b < 0);
    uint64_t ua = mag_u64(a);
    uint64_t ub = mag_u64(b);
    uint64_t hi = n > 0 ? ua >> (64 - n) : 0u;
    uint64_t lo = ua << n;
    if (ub == 0u) {
        if (ua == 0u) {
            return 0;
        }
        return neg ? INT32_MIN : INT32_MAX;
    }
    lo += ub >> 1;
    if (lo < (ub >> 1)) {
        hi++;
    }
    if (hi == 0u) {
#if defined(__ARM_ARCH_6M__)
        if (ub <= (UINT64_C(1) << 31)) { /* fixmath's shift-and-subtract steps, not __udivmoddi4 */
            return div_sat_u64_u32(lo, (uint32_t)ub, neg);
        }
        if (ub <= UINT32_MAX) { /* its long form (2^32 - 1 for any quotient >= 2^32) */
            return signed_sat(div_u64_u32_long(lo, (uint32_t)ub), neg);
        }
        /* else the long division below (hi:lo < |b| 2^32 or saturated): libgcc's
         * __udivmoddi4 would be about 470 bytes of flash for this and div_wide_q's uses */
#else
        return signed_sat(lo / ub, neg);
#endif
    }
    if (hi > (ub >> 32) || (hi == (ub >> 32) && lo >= (ub << 32))) {
        return neg ? INT32_MIN : INT32_MAX; /* hi:lo >= |b| 2^32 */
    }
    return signed_sat(div_96_by_64(hi, lo, ub), neg);
}
