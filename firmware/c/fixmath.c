/* Fixed-point primitives: see fixmath.h and firmware/fixmath.py (the reference). */
#include "fixmath.h"

#define INT32_MAX_64 ((int64_t)INT32_MAX)
#define INT32_MIN_64 ((int64_t)INT32_MIN)

/* sin / cos polynomial coefficients, Q30 */
#define SIN_C3 INT64_C(-178956971) /* -1/6 */
#define SIN_C5 INT64_C(8947849)    /* 1/120 */
#define SIN_C7 INT64_C(-213044)    /* -1/5040 */
#define SIN_C9 INT64_C(2959)       /* 1/362880 */
#define COS_C2 INT64_C(-536870912) /* -1/2 */
#define COS_C4 INT64_C(44739243)   /* 1/24 */
#define COS_C6 INT64_C(-1491308)   /* -1/720 */
#define COS_C8 INT64_C(26631)      /* 1/40320 */
#define COS_C10 INT64_C(-296)      /* -1/3628800 */
#define HALF_Q30 INT64_C(536870912)

/* a small helper body in its caller (no call, no frame) */
#if defined(__GNUC__)
#define FIX_INLINE inline __attribute__((always_inline))
#else
#define FIX_INLINE inline
#endif

#define CORDIC_ITERATIONS 30
/* atan(2^-i) in Q29, i = 0..29 */
static const int32_t cordic_atan_q29[CORDIC_ITERATIONS] = {
    421657428, 248918915, 131521918, 66762579, 33510843, 16771758, 8387925, 4194219,
    2097141, 1048575, 524288, 262144, 131072, 65536, 32768, 16384,
    8192, 4096, 2048, 1024, 512, 256, 128, 64,
    32, 16, 8, 4, 2, 1,
};

/* x fits int32 exactly when its high word is the sign extension of its low word's top bit
 * (one 32-bit compare on a 32-bit core instead of two 64-bit ones) */
int32_t sat32(int64_t x)
{
    uint32_t hi = (uint32_t)((uint64_t)x >> 32);
    uint32_t top = (uint32_t)x >> 31;
    if (hi == 0u - top) {
        return (int32_t)x; /* -2^31 <= x < 2^31 */
    }
    return x < 0 ? INT32_MIN : INT32_MAX;
}

/* a b exactly for int32 a and b, from the four products of 16-bit halves (Cortex-M0+'s MULS
 * keeps only the low 32 bits; libgcc's __aeabi_lmul there multiplies 64 by 64 bits):
 * a = ah 2^16 + al with -2^15 <= ah < 2^15, 0 <= al < 2^16, so al bl < 2^32 and the cross
 * products m = ah bl, al bh fit int32; a b = ah bh 2^32 + m1 2^16 + m2 2^16 + al bl. Each m
 * splits as (m >> 16) 2^16 + (m & 0xFFFF) (arithmetic shift: the floor), so the bits 16..
 * of the low part sum without carries into mid = (al bl >> 16) + (m1 & 0xFFFF) +
 * (m2 & 0xFFFF) < 3 2^16, whose bits 16.. go to the high word floor(a b / 2^32) (it fits
 * int32: |a b| <= 2^62) and whose low half is bits 16..31 of the result (two instructions
 * fewer on the M0+ than adding m 2^16 to the words with a carry test each); the result is
 * the words joined (int64_t is two's complement: the OR with lo is the sum) */
static FIX_INLINE int64_t mul_halves(int32_t a, int32_t b)
{
    int32_t ah = a >> 16;
    uint32_t al = (uint32_t)a & 0xFFFFu;
    int32_t bh = b >> 16;
    uint32_t bl = (uint32_t)b & 0xFFFFu;
    int32_t m1 = ah * (int32_t)bl;
    int32_t m2 = (int32_t)al * bh;
    uint32_t lo = al * bl;
    uint32_t mid = (lo >> 16) + ((uint32_t)m1 & 0xFFFFu) + ((uint32_t)m2 & 0xFFFFu);
    int32_t hi = ah * bh + (m1 >> 16) + (m2 >> 16) + (int32_t)(mid >> 16);
    lo = (mid << 16) | (lo & 0xFFFFu);
    return ((int64_t)hi * INT64_C(4294967296)) | (int64_t)lo; /* two words, two's complement */
}

/* a b exactly for int32 a and b: mul_halves on ARMv6-M (no 32x32->64 multiply), the
 * compiler's product (one SMULL on the M4F) elsewhere */
int64_t mul_i32(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__)
    return mul_halves(a, b);
#else
    return (int64_t)a * b;
#endif
}

/* mul_halves on every target (the host tests it); on ARMv6-M mul_i32 itself (two copies of
 * one body would be folded into a call of one from the other) */
int64_t mul_i32_halves(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__)
    return mul_i32(a, b);
#else
    return mul_halves(a, b);
#endif
}

int32_t add_sat(int32_t a, int32_t b) { return sat32((int64_t)a + b); }

int32_t sub_sat(int32_t a, int32_t b) { return sat32((int64_t)a - b); }

int32_t neg_sat(int32_t a) { return sat32(-(int64_t)a); }

int32_t abs_sat(int32_t a) { return a < 0 ? sat32(-(int64_t)a) : a; }

int32_t clamp(int32_t x, int32_t lo, int32_t hi)
{
    if (x < lo) {
        return lo;
    }
    if (x > hi) {
        return hi;
    }
    return x;
}

int64_t shr_round(int64_t x, int n) { return (x + (INT64_C(1) << (n - 1))) >> n; }

int32_t shr_round_sat(int64_t x, int n) { return sat32(shr_round(x, n)); }

int32_t shl_sat(int32_t x, int n)
{
    if (x == 0) {
        return 0;
    }
    if (n > 31) {
        return x < 0 ? INT32_MIN : INT32_MAX;
    }
    return sat32((int64_t)x * (INT64_C(1) << n)); /* |x| 2^n < 2^62: no overflow */
}

int32_t mul_q(int32_t a, int32_t b, int n)
{
    return sat32((mul_i32(a, b) + (INT64_C(1) << (n - 1))) >> n);
}

int32_t q24_mul(int32_t a, int32_t b) { return sat32((mul_i32(a, b) + INT64_C(8388608)) >> 24); }

int32_t q30_mul(int32_t a, int32_t b) { return sat32((mul_i32(a, b) + HALF_Q30) >> 30); }

/* magnitude of an int64 as uint64 (|INT64_MIN| = 2^63 included) */
static uint64_t magnitude_u64(int64_t v) { return v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v; }

/* one step of a shift-and-subtract division on the pair num = rem 2^32 + bits: the next
 * dividend bit (the top of bits) into the remainder rem < den <= 2^31 (2 rem + 1 < 2^32), the
 * quotient bit into the bottom of bits (-(den 2^32) + 1: subtract and set it in one add) */
static FIX_INLINE uint64_t div_step(uint64_t num, uint32_t den)
{
    num <<= 1;
    if ((uint32_t)(num >> 32) >= den) {
        num -= ((uint64_t)den << 32) - 1u;
    }
    return num;
}

/* the quotient bits num / den still has to find (32, 16 or fewer: multiples of 4), its
 * leading zero bits skipped 16, 8, 4 at a time by shifting num up (rem < den / 2^k: rem 2^k
 * plus the next k bits stays below den); for num / den < 2^32 */
static FIX_INLINE int quotient_steps(uint64_t *num, uint32_t den)
{
    int steps = 32;
    if ((uint32_t)(*num >> 32) < (den >> 16)) {
        *num <<= 16;
        steps = 16;
    }
    if ((uint32_t)(*num >> 32) < (den >> 8)) {
        *num <<= 8;
        steps -= 8;
    }
    if ((uint32_t)(*num >> 32) < (den >> 4)) {
        *num <<= 4;
        steps -= 4;
    }
    return steps;
}

/* floor(num / den) for 0 < den <= 2^31, saturated to 2^32 - 1 (every caller saturates the
 * quotient to int32): the 32-bit division below 2^32, else one quotient bit per step on
 * 32-bit words (ARMv6-M has no divide; libgcc's __udivmoddi4 is a 64-bit loop), the leading
 * zero bits of the quotient skipped (quotient_steps) */
static FIX_INLINE uint32_t div_u64_u32_body(uint64_t num, uint32_t den)
{
    uint32_t hi = (uint32_t)(num >> 32);
    int steps;
    if (hi >= den) {
        return UINT32_MAX; /* num / den >= 2^32 */
    }
    if (hi == 0u) {
        return (uint32_t)num / den;
    }
    steps = quotient_steps(&num, den);
    for (; steps > 0; steps -= 4) {
        num = div_step(num, den);
        num = div_step(num, den);
        num = div_step(num, den);
        num = div_step(num, den);
    }
    return (uint32_t)num;
}

/* the same on every target (the host tests it); on ARMv6-M the one copy that
 * div_sat_u64_u32 and div_wide_q call */
uint32_t div_u64_u32_steps(uint64_t num, uint32_t den) { return div_u64_u32_body(num, den); }

/* floor(num / den) for 2^31 < den < 2^32 (any 0 < den < 2^32), saturated to 2^32 - 1: the
 * quotient's leading zero bits skipped (quotient_steps), then
 * shift-and-subtract steps that keep the bit shifted out of the top word (2 rem + 1 may reach
 * 2^33 here; with that bit the remainder is >= 2^32 > den, and the subtraction's result,
 * < den, is right modulo 2^64). ARMv6-M's division by a divisor above 2^31 (div_wide_q),
 * instead of libgcc's __udivmoddi4 (about 470 bytes of flash for this one use); the same on
 * every target (the host tests it) */
uint32_t div_u64_u32_long(uint64_t num, uint32_t den)
{
    int steps;
    if ((uint32_t)(num >> 32) >= den) {
        return UINT32_MAX; /* num / den >= 2^32 */
    }
    steps = quotient_steps(&num, den);
    for (; steps > 0; steps--) {
        uint32_t carry = (uint32_t)(num >> 63);
        num <<= 1;
        if (carry != 0u || (uint32_t)(num >> 32) >= den) {
            num -= ((uint64_t)den << 32) - 1u;
        }
    }
    return (uint32_t)num;
}

/* a signed quotient of magnitude q saturated to int32 */
static int32_t signed_sat(uint64_t q, int neg)
{
    if (neg) {
        return q > (uint64_t)INT32_MAX + 1u ? INT32_MIN : (int32_t)(-(int64_t)q);
    }
    return q > (uint64_t)INT32_MAX ? INT32_MAX : (int32_t)q;
}

/* floor(num / den) with the sign neg, saturated to int32 (the Python's sat32(+-q)), for
 * 0 < den <= 2^31 (div_q's division, and dynamic_control.c's of a wider dividend): the steps
 * on ARMv6-M (their 2^32 - 1 saturates as any quotient >= 2^32), the compiler's 64-bit
 * division (libgcc's, with the M4F's UDIV) elsewhere */
int32_t div_sat_u64_u32(uint64_t num, uint32_t den, int neg)
{
#if defined(__ARM_ARCH_6M__)
    return signed_sat(div_u64_u32_steps(num, den), neg);
#else
    return signed_sat(num / den, neg);
#endif
}

int32_t div_q(int32_t a, int32_t b, int n)
{
    int neg = (a < 0) != (b < 0);
    uint64_t ua = magnitude_u64(a);
    uint64_t ub = magnitude_u64(b);
    if (ub == 0u) {
        if (ua == 0u) {
            return 0;
        }
        return neg ? INT32_MIN : INT32_MAX;
    }
    return div_sat_u64_u32((ua << n) + (ub >> 1), (uint32_t)ub, neg); /* n <= 32: ua 2^n <= 2^63 */
}

int32_t div_wide_q(int64_t num, int64_t den, int n)
{
    int neg = (num < 0) != (den < 0);
    uint64_t un = magnitude_u64(num);
    uint64_t ud = magnitude_u64(den);
    uint64_t frac;
    uint32_t top = (uint32_t)(ud >> 32);
    int shift = 0;
    while (top != 0u) { /* the Python's halving of both until den < 2^32, as one shift */
        top >>= 1;
        shift++;
    }
    un >>= shift;
    ud >>= shift;
    if (ud == 0u) {
        if (un == 0u) {
            return 0;
        }
        return neg ? INT32_MIN : INT32_MAX;
    }
#if defined(__ARM_ARCH_6M__)
    { /* ud < 2^32: the steps (no __udivmoddi4), the long form above 2^31: the quotients,
       * 2^32 - 1 for any whole >= 2^32 (saturated below alike), and the remainder (< ud) in
       * 32 bits, exact modulo 2^32 */
        uint32_t d = (uint32_t)ud;
        int small = d <= (UINT32_C(1) << 31);
        uint32_t w = small ? div_u64_u32_steps(un, d) : div_u64_u32_long(un, d);
        if (w >= (UINT32_C(1) << (31 - n))) {
            return neg ? INT32_MIN : INT32_MAX;
        }
        frac = ((uint64_t)((uint32_t)un - w * d) << n) + (d >> 1);
        return signed_sat(((uint64_t)w << n) + (small ? div_u64_u32_steps(frac, d)
                                                      : div_u64_u32_long(frac, d)), neg);
    }
#else
    uint64_t whole = un / ud;
    if (whole >= (UINT64_C(1) << (31 - n))) {
        return neg ? INT32_MIN : INT32_MAX;
    }
    frac = ((un - whole * ud) << n) + (ud >> 1);
    return signed_sat((whole << n) + frac / ud, neg);
#endif
}

int32_t q24_div(int32_t a, int32_t b) { return div_q(a, b, 24); }

/* one digit of a square root taken two bits at a time (the pencil-and-paper method in base 4):
 * the top two bits of the stream *bits shift into the remainder *rem, and the next root bit
 * into *twice (= 2 root): with root' = 2 root, the bit is 1 exactly when rem' >= 2 root' + 1,
 * i.e. rem' > twice'. The invariant rem = x' - root^2 <= 2 root for the bits x' taken so far
 * gives rem < 2^(k+1) after k digits, so 4 rem + 3 fits 32 bits for the first 30. */
static FIX_INLINE void sqrt_digit(uint32_t *bits, uint32_t *rem, uint32_t *twice)
{
    uint32_t r = (*rem << 2) | (*bits >> 30);
    uint32_t t = *twice << 1;
    *bits <<= 2;
    if (r > t) {
        r -= t + 1u;
        t += 2u;
    }
    *rem = r;
    *twice = t;
}

/* floor(sqrt(x)) exactly, digit by digit (no division, 32-bit words): the leading zero pairs
 * of x are skipped by a binary search on its first nonzero word, whose pairs then run two
 * digits per loop; below 2^32 that is all. Otherwise the low word's first 14 pairs follow
 * (30 in all), then pair 31, whose 4 rem + 3 may reach 2^33 (rem < 2^31: the carry out of
 * the shift is bit 30 of rem, and with it the digit is 1 and the new remainder
 * <= 2 root < 2^32 is right modulo 2^32), then pair 32, of which only the root bit is
 * needed: (2 root + 1)^2 <= 4 x' + p exactly when rem >= root + (p == 0 ? 1 : 0). The same
 * result as the Python's Newton iteration (both are the exact integer square root). */
uint64_t isqrt_u64(uint64_t x)
{
    uint32_t hi = (uint32_t)(x >> 32);
    uint32_t lo = (uint32_t)x;
    uint32_t bits = hi != 0u ? hi : lo;
    uint32_t rem = 0u;
    uint32_t twice = 0u;
    uint32_t carry;
    uint32_t root;
    int pairs = 16;
    int i;
    if (bits == 0u) {
        return 0u;
    }
    if (bits < (UINT32_C(1) << 16)) { /* the leading zero pairs of the first word */
        bits <<= 16;
        pairs -= 8;
    }
    if (bits < (UINT32_C(1) << 24)) {
        bits <<= 8;
        pairs -= 4;
    }
    if (bits < (UINT32_C(1) << 28)) {
        bits <<= 4;
        pairs -= 2;
    }
    if (bits < (UINT32_C(1) << 30)) {
        bits <<= 2;
        pairs -= 1;
    }
    if ((pairs & 1) != 0) {
        sqrt_digit(&bits, &rem, &twice);
    }
    for (pairs >>= 1; pairs > 0; pairs--) {
        sqrt_digit(&bits, &rem, &twice);
        sqrt_digit(&bits, &rem, &twice);
    }
    if (hi == 0u) {
        return twice >> 1;
    }
    for (i = 0; i < 7; i++) { /* pairs 17..30 */
        sqrt_digit(&lo, &rem, &twice);
        sqrt_digit(&lo, &rem, &twice);
    }
    carry = rem >> 30; /* pair 31 */
    rem = (rem << 2) | (lo >> 30);
    twice <<= 1;
    if (carry != 0u || rem > twice) {
        rem -= twice + 1u;
        twice += 2u;
    }
    root = twice >> 1;
    if (rem > root || (rem == root && ((lo >> 28) & 3u) != 0u)) { /* pair 32 */
        return 2u * (uint64_t)root + 1u;
    }
    return 2u * (uint64_t)root;
}

int32_t q24_sqrt(int32_t x)
{
    if (x <= 0) {
        return 0;
    }
    return sat32((int64_t)((isqrt_u64((uint64_t)x << 26) + 1u) >> 1)); /* Q50 -> Q25 -> Q24 */
}

int32_t q30_sqrt(int32_t x)
{
    if (x <= 0) {
        return 0;
    }
    return sat32((int64_t)((isqrt_u64((uint64_t)x << 32) + 1u) >> 1)); /* Q62 -> Q31 -> Q30 */
}

/* (a b + 2^29) >> 30 for |a|, |b| < 2^31 */
static int64_t q30_mul_i64(int64_t a, int64_t b) { return (mul_i32((int32_t)a, (int32_t)b) + HALF_Q30) >> 30; }

/* the Horner sums of sin and cos, highest power first, Q30: sin's t ends with 0 (its last
 * step is t = r2 t), cos's with 1 (cos = 1 + r2 t) */
static const int32_t SIN_HORNER_Q30[5] = {(int32_t)SIN_C9, (int32_t)SIN_C7, (int32_t)SIN_C5,
                                          (int32_t)SIN_C3, 0};
static const int32_t COS_HORNER_Q30[6] = {(int32_t)COS_C10, (int32_t)COS_C8, (int32_t)COS_C6,
                                          (int32_t)COS_C4, (int32_t)COS_C2, Q30_ONE};

/* t = c[0], then t = c[k] + r2 t (Q30) for k = 1 .. count - 1: one loop for both series (a
 * few instructions more per call than the ten products inlined, 200 bytes of M0+ flash fewer;
 * a frame of its own, in int32: 0 <= r2 < 2^30 and every |t| <= 2^30, so each product is
 * exact in int64 and each sum the int64 one) */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
static int32_t horner_q30(int32_t r2, const int32_t *c, int count)
{
    int32_t t = c[0];
    int k;
    for (k = 1; k < count; k++) {
        t = c[k] + (int32_t)((mul_i32(r2, t) + HALF_Q30) >> 30);
    }
    return t;
}

/* sin(r) for |r| <= pi/4, Q30 in and out */
static int64_t sin_poly_q30(int64_t r)
{
    return r + q30_mul_i64(r, horner_q30((int32_t)q30_mul_i64(r, r), SIN_HORNER_Q30, 5));
}

/* cos(r) for |r| <= pi/4, Q30 in and out (the same bounds) */
static int64_t cos_poly_q30(int64_t r)
{
    return horner_q30((int32_t)q30_mul_i64(r, r), COS_HORNER_Q30, 6);
}

/* |angle| = n pi/2 + r, |r| <= pi/4: the quadrant n mod 4 and r in Q30 (locals only).
 * n = floor((|angle| 2^16 + H / 2) / H) with H = HALF_PI_Q40 exactly: a 32-bit estimate
 * (|angle| 2^-12 2608 2^-24 = |angle| / (pi/2 2^24), off by at most one) corrected until
 * 0 <= t < H for t = |angle| 2^16 + H / 2 - n H; n <= 82. */
static int quadrant_reduce(int32_t angle_q24, int64_t *r_q30)
{
    uint32_t mag_q24 = (uint32_t)magnitude_u64(angle_q24);
    int32_t n = (int32_t)(((mag_q24 >> 12) * 2608u) >> 24);
    int64_t t = ((int64_t)mag_q24 << 16) + (HALF_PI_Q40 >> 1) - n * HALF_PI_Q40;
    while (t < 0) {
        t += HALF_PI_Q40;
        n--;
    }
    while (t >= HALF_PI_Q40) {
        t -= HALF_PI_Q40;
        n++;
    }
    *r_q30 = (t - (HALF_PI_Q40 >> 1) + 512) >> 10;
    return (int)(n & 3);
}

static int32_t clamp_unit_q30(int64_t v)
{
    if (v > Q30_ONE) {
        return Q30_ONE;
    }
    if (v < -(int64_t)Q30_ONE) {
        return -Q30_ONE;
    }
    return (int32_t)v;
}

void q24_sin_cos_q30(int32_t angle_q24, int32_t *sin_q30, int32_t *cos_q30)
{
    int64_t r;
    int64_t s;
    int64_t c;
    int quadrant = quadrant_reduce(angle_q24, &r);
    int64_t ps = sin_poly_q30(r);
    int64_t pc = cos_poly_q30(r);
    switch (quadrant) {
    case 0:
        s = ps;
        c = pc;
        break;
    case 1:
        s = pc;
        c = -ps;
        break;
    case 2:
        s = -ps;
        c = -pc;
        break;
    default:
        s = -pc;
        c = ps;
        break;
    }
    if (angle_q24 < 0) {
        s = -s;
    }
    *sin_q30 = clamp_unit_q30(s);
    *cos_q30 = clamp_unit_q30(c);
}

int32_t q24_sin_q30(int32_t angle_q24)
{
    int32_t s;
    int32_t c;
    q24_sin_cos_q30(angle_q24, &s, &c);
    return s;
}

int32_t q24_cos_q30(int32_t angle_q24)
{
    int32_t s;
    int32_t c;
    q24_sin_cos_q30(angle_q24, &s, &c);
    return c;
}

/* the CORDIC's rotations of (xv, yv), xv > 0: the sum of the turns (Q29). A leaf of its own,
 * so that its five values and the table pointer stay in registers (under atan2_q29's int64
 * values the M0+ spilled them in every iteration) */
#if defined(__GNUC__)
__attribute__((noinline))
#endif
static int32_t cordic_turn(int32_t xv, int32_t yv)
{
    const int32_t *atan_q29 = cordic_atan_q29;
    int32_t turn = 0;
    int32_t x_next;
    int i;
    for (i = 0; i < CORDIC_ITERATIONS; i++) {
        if (yv > 0) {
            x_next = xv + (yv >> i);
            yv = yv - (xv >> i);
            turn += *atan_q29;
        } else {
            x_next = xv - (yv >> i);
            yv = yv + (xv >> i);
            turn -= *atan_q29;
        }
        atan_q29++;
        xv = x_next;
    }
    return turn;
}

/* The CORDIC runs in int32: after the normalisation |x|, |y| < 2^29, the rotations grow the
 * vector by at most the CORDIC gain 1.65 (plus one unit per floor shift), so every xv, yv
 * stays below 2^30.3; the sum of the table is below 2^30. The int64 Python's values are the
 * same. */
int32_t atan2_q29(int64_t y, int64_t x)
{
    uint64_t ax;
    uint64_t ay;
    uint64_t big;
    int shift = 0;
    int32_t xv;
    int32_t yv;
    int64_t angle = 0;
    if (y == 0) {
        return x < 0 ? PI_Q29 : 0;
    }
    if (x == 0) {
        return y > 0 ? HALF_PI_Q29 : -HALF_PI_Q29;
    }
    ax = magnitude_u64(x);
    ay = magnitude_u64(y);
    big = ax > ay ? ax : ay;
    while (big < (UINT64_C(1) << 28)) {
        big <<= 1;
        shift++;
    }
    while (big >= (UINT64_C(1) << 29)) {
        big >>= 1;
        shift--;
    }
    if (shift >= 0) { /* |x| 2^shift < 2^29 */
        xv = (int32_t)x * (INT32_C(1) << shift);
        yv = (int32_t)y * (INT32_C(1) << shift);
    } else {
        xv = (int32_t)(x >> -shift);
        yv = (int32_t)(y >> -shift);
    }
    if (xv < 0) { /* rotate by +-pi into the right half plane */
        angle = yv >= 0 ? PI_Q29 : -PI_Q29;
        xv = -xv;
        yv = -yv;
    }
    angle += cordic_turn(xv, yv);
    if (angle > PI_Q29) {
        angle -= 2 * (int64_t)PI_Q29;
    } else if (angle <= -(int64_t)PI_Q29) {
        angle += 2 * (int64_t)PI_Q29;
    }
    return (int32_t)angle;
}

int32_t atan2_q24(int64_t y, int64_t x) { return (int32_t)((atan2_q29(y, x) + 16) >> 5); }

int32_t q30_hypot(int32_t x, int32_t y)
{
    uint64_t sum = (uint64_t)mul_i32(x, x) + (uint64_t)mul_i32(y, y); /* <= 2^63 */
    return sat32((int64_t)isqrt_u64(sum));
}

int32_t wrap_angle_q24(int32_t angle_q24)
{
    int32_t two_pi = 2 * PI_Q24;
    int32_t a = angle_q24;
    while (a > PI_Q24) {
        a -= two_pi;
    }
    while (a <= -PI_Q24) {
        a += two_pi;
    }
    return a;
}
