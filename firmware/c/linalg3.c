/* 3x3 fixed-point linear algebra: see linalg3.h and firmware/linalg3.py (the reference). */
#include "linalg3.h"

#include "fixmath.h"

#define R24 INT64_C(8388608)
#define R30 INT64_C(536870912)

#if defined(__GNUC__)
#define LINALG_NOINLINE __attribute__((noinline))
#define LINALG_INLINE inline __attribute__((always_inline))
#else
#define LINALG_NOINLINE
#define LINALG_INLINE inline
#endif

/* floor((a0 b0 + a1 b1 + a2 b2 + 2^(n-1)) / 2^n), 1 <= n <= 30, exactly: each product
 * (|p| <= 2^62) is split as h 2^n + l with 0 <= l < 2^n, so the sum of three, up to 3 2^62
 * for int32 operands, is never formed in int64 */
static LINALG_INLINE int64_t dot3_body(int32_t a0, int32_t b0, int32_t a1, int32_t b1, int32_t a2,
                                       int32_t b2, int n)
{
    int64_t mask = (INT64_C(1) << n) - 1;
    int64_t p = mul_i32(a0, b0); /* one product live at a time: fewer int64 values to spill */
    int64_t high = p >> n;
    int64_t low = (p & mask) + (INT64_C(1) << (n - 1));
    p = mul_i32(a1, b1);
    high += p >> n;
    low += p & mask;
    p = mul_i32(a2, b2);
    high += p >> n;
    low += p & mask;
    return high + (low >> n);
}

/* dot3_body with a variable n (the factorisation's 18 and 24) */
static int64_t dot3_shr(int32_t a0, int32_t b0, int32_t a1, int32_t b1, int32_t a2, int32_t b2,
                        int n)
{
    return dot3_body(a0, b0, a1, b1, a2, b2, n);
}

/* dot3_body for n = 30 (every Q30 matrix product): its 64-bit shifts by a constant inline,
 * where a variable one is a libgcc call on the M0+ (__ashrdi3, __ashldi3) */
static int64_t dot3_shr30(int32_t a0, int32_t b0, int32_t a1, int32_t b1, int32_t a2, int32_t b2)
{
    return dot3_body(a0, b0, a1, b1, a2, b2, 30);
}

/* floor((a b + 2^23) / 2^24) for |b| < 2^56, where a b may pass int64: b = h 2^24 + l with
 * 0 <= l < 2^24, so a b = (a h) 2^24 + a l and both products fit */
static int64_t mul_shr24(int32_t a, int64_t b)
{
    int64_t high = b >> 24;
    int64_t low = b - high * Q24_ONE;
    return (int64_t)a * high + (((int64_t)a * low + R24) >> 24);
}

void mat3_vec_q30_q24(const int32_t m9[9], const int32_t v3[3], int32_t out3[3])
{
    out3[0] = sat32(dot3_shr30(m9[0], v3[0], m9[1], v3[1], m9[2], v3[2]));
    out3[1] = sat32(dot3_shr30(m9[3], v3[0], m9[4], v3[1], m9[5], v3[2]));
    out3[2] = sat32(dot3_shr30(m9[6], v3[0], m9[7], v3[1], m9[8], v3[2]));
}

void mat3t_vec_q30_q24(const int32_t m9[9], const int32_t v3[3], int32_t out3[3])
{
    out3[0] = sat32(dot3_shr30(m9[0], v3[0], m9[3], v3[1], m9[6], v3[2]));
    out3[1] = sat32(dot3_shr30(m9[1], v3[0], m9[4], v3[1], m9[7], v3[2]));
    out3[2] = sat32(dot3_shr30(m9[2], v3[0], m9[5], v3[1], m9[8], v3[2]));
}

void mat3_mul_q30_qn(const int32_t a9[9], const int32_t b9[9], int32_t out9[9])
{
    int r;
    for (r = 0; r < 3; r++) {
        int32_t a0 = a9[3 * r];
        int32_t a1 = a9[3 * r + 1];
        int32_t a2 = a9[3 * r + 2];
        out9[3 * r] = sat32(dot3_shr30(a0, b9[0], a1, b9[3], a2, b9[6]));
        out9[3 * r + 1] = sat32(dot3_shr30(a0, b9[1], a1, b9[4], a2, b9[7]));
        out9[3 * r + 2] = sat32(dot3_shr30(a0, b9[2], a1, b9[5], a2, b9[8]));
    }
}

/* Bounds for any int32 input (the Python's ints, reproduced exactly): column norms and the
 * diagonal reach 3 2^44 + 2^31, so e <= 16; after the normalisation the diagonal lies in
 * [-2^31, 2^30] and, by Cauchy-Schwarz, |off-diagonal| <= 3 2^30 + 2, so l a (l int32) fits;
 * |d1|, |b21| < 2^39, |d2| < 2^46 (d2 2^e < 2^62), |r| <= 3 2^38, |z1| < 2^47, |z2| < 2^55,
 * |y1| < 2^39: the products l21 b21, l r0, l21 z1 and l10 y1 may pass int64 and go through
 * mul_shr24. */
void dls3_solve_q24(const int32_t jn9[9], int32_t lam_sq_q30, const int32_t w3[3], int32_t out3[3])
{
    const int32_t *j = jn9;
    /* A in Q30 (Q48 products >> 18), r = Jn^T w in Q24 */
    int64_t a00 = dot3_shr(j[0], j[0], j[3], j[3], j[6], j[6], 18) + lam_sq_q30;
    int64_t a11 = dot3_shr(j[1], j[1], j[4], j[4], j[7], j[7], 18) + lam_sq_q30;
    int64_t a22 = dot3_shr(j[2], j[2], j[5], j[5], j[8], j[8], 18) + lam_sq_q30;
    int64_t a10 = dot3_shr(j[0], j[1], j[3], j[4], j[6], j[7], 18);
    int64_t a20 = dot3_shr(j[0], j[2], j[3], j[5], j[6], j[8], 18);
    int64_t a21 = dot3_shr(j[1], j[2], j[4], j[5], j[7], j[8], 18);
    int64_t r0 = dot3_shr(j[0], w3[0], j[3], w3[1], j[6], w3[2], 24);
    int64_t r1 = dot3_shr(j[1], w3[0], j[4], w3[1], j[7], w3[2], 24);
    int64_t r2 = dot3_shr(j[2], w3[0], j[5], w3[1], j[8], w3[2], 24);
    int64_t big = a00;
    int64_t scale;
    int64_t d0;
    int64_t d1;
    int64_t d2;
    int64_t b21;
    int64_t z1;
    int64_t z2;
    int64_t y1;
    int64_t y0;
    int32_t l10;
    int32_t l20;
    int32_t l21;
    int32_t y2;
    int e = 0;
    /* block floating point: A = 2^e A' with max |a'_ii| < 2^30 */
    if (a11 > big) {
        big = a11;
    }
    if (a22 > big) {
        big = a22;
    }
    while (big >= (INT64_C(1) << 30)) {
        big >>= 1;
        e++;
    }
    if (e > 0) {
        int64_t half = INT64_C(1) << (e - 1);
        a00 = (a00 + half) >> e;
        a11 = (a11 + half) >> e;
        a22 = (a22 + half) >> e;
        a10 = (a10 + half) >> e;
        a20 = (a20 + half) >> e;
        a21 = (a21 + half) >> e;
    }
    /* L D L^T: pivots Q30, multipliers Q24 */
    d0 = a00;
    l10 = div_wide_q(a10, d0, 24);
    l20 = div_wide_q(a20, d0, 24);
    d1 = a11 - (((int64_t)l10 * a10 + R24) >> 24);
    b21 = a21 - (((int64_t)l20 * a10 + R24) >> 24);
    l21 = div_wide_q(b21, d1, 24);
    d2 = a22 - (((int64_t)l20 * a20 + R24) >> 24) - mul_shr24(l21, b21);
    /* forward substitution (Q24), then D^-1 and back substitution; y = y' / 2^e */
    z1 = r1 - mul_shr24(l10, r0);
    z2 = r2 - mul_shr24(l20, r0) - mul_shr24(l21, z1);
    scale = INT64_C(1) << e; /* the Python's d << e, for negative d too */
    y2 = div_wide_q(z2, d2 * scale, 30);
    y1 = div_wide_q(z1, d1 * scale, 30) - (((int64_t)l21 * y2 + R24) >> 24);
    y0 = div_wide_q(r0, d0 * scale, 30) - mul_shr24(l10, y1) - (((int64_t)l20 * y2 + R24) >> 24);
    out3[0] = sat32(y0);
    out3[1] = sat32(y1);
    out3[2] = y2;
}

/* quat_xyz_to_rot_q30's matrix from the unit quaternion (w, x, y, z), |x|, |y|, |z| <= 2^30 +
 * 2^15, 0 <= w <= 2^30 (a leaf frame of its own: its nine int64 products are not under
 * dot3_shr30's call) */
static LINALG_NOINLINE void quat_rot_entries(int32_t w, int32_t x, int32_t y, int32_t z, int32_t out9[9])
{
    int64_t one = Q30_ONE;
    int64_t xx = (mul_i32(x, x) + R30) >> 30;
    int64_t yy = (mul_i32(y, y) + R30) >> 30;
    int64_t zz = (mul_i32(z, z) + R30) >> 30;
    out9[0] = sat32(one - 2 * (yy + zz));
    out9[4] = sat32(one - 2 * (xx + zz));
    out9[8] = sat32(one - 2 * (xx + yy));
    /* the off-diagonal entries pair by pair: two int64 products live at a time */
    {
        int64_t xy = (mul_i32(x, y) + R30) >> 30;
        int64_t wz = (mul_i32(w, z) + R30) >> 30;
        out9[1] = sat32(2 * (xy - wz));
        out9[3] = sat32(2 * (xy + wz));
    }
    {
        int64_t xz = (mul_i32(x, z) + R30) >> 30;
        int64_t wy = (mul_i32(w, y) + R30) >> 30;
        out9[2] = sat32(2 * (xz + wy));
        out9[6] = sat32(2 * (xz - wy));
    }
    {
        int64_t yz = (mul_i32(y, z) + R30) >> 30;
        int64_t wx = (mul_i32(w, x) + R30) >> 30;
        out9[5] = sat32(2 * (yz - wx));
        out9[7] = sat32(2 * (yz + wx));
    }
}

int32_t quat_xyz_to_rot_q30(int32_t x, int32_t y, int32_t z, int32_t out9[9])
{
    int64_t n2 = dot3_shr30(x, x, y, y, z, z); /* Q30; exact up to 3 2^32 */
    int64_t rest;
    if (n2 > (int64_t)Q30_ONE + (1 << 16)) {
        return 1;
    }
    rest = (int64_t)Q30_ONE - n2; /* in [-2^16, 2^30]: |x|, |y|, |z| <= 2^30 + 2^15 from here on */
    quat_rot_entries(rest > 0 ? q30_sqrt((int32_t)rest) : 0, x, y, z, out9);
    return 0;
}
