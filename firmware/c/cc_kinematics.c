/* Constant-curvature kinematics of one module: see cc_kinematics.h and
 * firmware/cc_kinematics.py (the reference, with the derivation). */
#include "cc_kinematics.h"

#include "fixmath.h"
#include "wide.h"

#define R24 INT64_C(8388608)
#define R30 INT64_C(536870912)
#define R36 INT64_C(34359738368)

/* the solves' and the inverse kinematics' int64 work stays in leaf frames of its own, out of
 * the frames under which the deep calls (wide products, divisions) run */
#if defined(__GNUC__)
#define CC_NOINLINE __attribute__((noinline))
#else
#define CC_NOINLINE
#endif
#if defined(__GNUC__)
#define CC_INLINE inline __attribute__((always_inline))
#else
#define CC_INLINE inline
#endif

/* Series coefficients in Q30 (see firmware/cc_kinematics.py). */
static const int32_t F1[5] = {536870912, -44739243, 1491308, -26631, 296};      /* f1 / t */
static const int32_t F2[5] = {1073741824, -178956971, 8947849, -213044, 2959};  /* f2 */
static const int32_t F1P[5] = {536870912, -134217728, 7456540, -186414, 2663};  /* f1' */
static const int32_t F2P[5] = {-357913941, 35791394, -1278264, 23672, -269};    /* f2' / t */

/* --- exact wide arithmetic ---------------------------------------------------------------
 * The Python's ints are unbounded. For the default law's box every intermediate fits int64
 * (the fast paths take it), but s beyond ~22 m (the paper law's box reaches s = 100 m) makes
 * s^2 f1' and s2^2 pass 64 bits, and worst-case bounds over all int32 inputs let the phi
 * DLS's b v'x and b^2, the 2x2 determinant and its numerators, and div_q's shifted dividend
 * pass them too. Those few are formed in 128 bits with wide.h's helpers (C99 has no wider
 * type), so the result is the Python's for every int32 input; the paths no configuration
 * reaches are checked white-box (tests/test_c_kinematics.py). */
/* the bit length of v (0 for 0) */
static int bit_length_u64(uint64_t v)
{
#if defined(__GNUC__)
    uint32_t hi = (uint32_t)(v >> 32);
    uint32_t lo = (uint32_t)v;
    if (hi != 0u) {
        return 64 - __builtin_clz(hi);
    }
    return lo != 0u ? 32 - __builtin_clz(lo) : 0;
#else
    int n = 0;
    while (v != 0u) {
        v >>= 1;
        n++;
    }
    return n;
#endif
}

/* (a b + c d + 2^(n-1)) >> n exactly for an operand beyond int32 (dot2_shr's wide path, a
 * frame of its own): in int64 where the operands' bit lengths put both products below 2^61
 * (the sum and the rounding term then fit; on the M0+ two 64-bit multiplies instead of eight
 * 32-bit ones), else in 128 bits */
static CC_NOINLINE int64_t dot2_shr_wide(int64_t a, int64_t b, int64_t c, int64_t d, int n)
{
    if (bit_length_u64(mag_u64(a)) + bit_length_u64(mag_u64(b)) <= 61
        && bit_length_u64(mag_u64(c)) + bit_length_u64(mag_u64(d)) <= 61) {
        return (a * b + c * d + (INT64_C(1) << (n - 1))) >> n;
    }
    return wide_shr_round(wide_add(wide_mul(a, b), wide_mul(c, d)), n);
}

/* (a b + c d + 2^(n-1)) >> n exactly; the result must fit int64 (inlined into dls_ks_rates,
 * so that the wide path's frame is the only one between the solve and the products) */
static CC_INLINE int64_t dot2_shr(int64_t a, int64_t b, int64_t c, int64_t d, int n)
{
    if (fits_bits(a, 31) && fits_bits(b, 31) && fits_bits(c, 31) && fits_bits(d, 31)) {
        /* < 2^63 - 2^33 + 2^(n-1); the operands are int32 */
        return (mul_i32((int32_t)a, (int32_t)b) + mul_i32((int32_t)c, (int32_t)d)
                + (INT64_C(1) << (n - 1))) >> n;
    }
    return dot2_shr_wide(a, b, c, d, n);
}

/* fixmath's div_wide_q(num, den, 30) for 128-bit num and den, as the Python computes it for
 * any width: den is normalised below 2^32 (num shifted by as much), then the int64 routine */
static CC_NOINLINE int32_t div_wide_q30_wide(wide_t num, wide_t den)
{
    int neg = wide_is_neg(num) != wide_is_neg(den);
    wide_t un = wide_is_neg(num) ? wide_neg(num) : num;
    wide_t ud = wide_is_neg(den) ? wide_neg(den) : den;
    int shift = 0;
    uint64_t top = ud.hi != 0u ? ud.hi : ud.lo >> 32;
    while (top != 0u) { /* the bits of |den| above 2^32 */
        top >>= 1;
        shift++;
    }
    if (ud.hi != 0u) {
        shift += 32;
    }
    if (shift >= 64) {
        un.lo = un.hi >> (shift - 64);
        un.hi = 0u;
        ud.lo = ud.hi >> (shift - 64);
    } else if (shift > 0) {
        un.lo = (un.lo >> shift) | (un.hi << (64 - shift));
        un.hi >>= shift;
        ud.lo = (ud.lo >> shift) | (ud.hi << (64 - shift));
    }
    if (un.hi != 0u || un.lo >= (UINT64_C(1) << 62)) {
        return neg ? INT32_MIN : INT32_MAX; /* num != 0 and |quotient| >= 2^30 > 2^(31-30) */
    }
    return div_wide_q(neg ? -(int64_t)un.lo : (int64_t)un.lo, (int64_t)ud.lo, 30);
}

/* the angle difference wrapped to (-pi, pi] (fixmath's wrap_angle_q24 on int64: phi - hint
 * spans two int32 ranges) */
static int64_t wrap_angle_i64(int64_t a)
{
    while (a > PI_Q24) {
        a -= 2 * (int64_t)PI_Q24;
    }
    while (a <= -(int64_t)PI_Q24) {
        a += 2 * (int64_t)PI_Q24;
    }
    return a;
}

/* --- the module's kinematics ------------------------------------------------------------ */

/* c0 + c1 u + c2 u^2 + c3 u^3 + c4 u^4 in Q30 (Horner), u in Q30 (0 <= u < 2^28 here, every
 * t below 2^30: each product is one of two int32 values) */
static int64_t poly4_q30(const int32_t c[5], int64_t u)
{
    int32_t u32 = (int32_t)u;
    int64_t t = c[4];
    t = c[3] + ((mul_i32(u32, (int32_t)t) + R30) >> 30);
    t = c[2] + ((mul_i32(u32, (int32_t)t) + R30) >> 30);
    t = c[1] + ((mul_i32(u32, (int32_t)t) + R30) >> 30);
    return c[0] + ((mul_i32(u32, (int32_t)t) + R30) >> 30);
}

static int in_series(int32_t theta) { return -SERIES_LIMIT_Q24 < theta && theta < SERIES_LIMIT_Q24; }

/* theta 2^6 (Q30, below 2^29) and its square (Q30) for the series branch, |theta| < 0.5 */
static int64_t series_u(int32_t theta, int64_t *t)
{
    *t = (int64_t)theta * 64;
    return (mul_i32((int32_t)*t, (int32_t)*t) + R30) >> 30;
}

int32_t cc_f1_q30(int32_t theta, int32_t sin_q30, int32_t cos_q30)
{
    int64_t t;
    (void)sin_q30;
    if (in_series(theta)) {
        int64_t u = series_u(theta, &t);
        return (int32_t)((mul_i32((int32_t)t, (int32_t)poly4_q30(F1, u)) + R30) >> 30);
    }
    return div_q_i64((int64_t)Q30_ONE - cos_q30, theta, 24);
}

int32_t cc_f2_q30(int32_t theta, int32_t sin_q30, int32_t cos_q30)
{
    int64_t t;
    (void)cos_q30;
    if (in_series(theta)) {
        return (int32_t)poly4_q30(F2, series_u(theta, &t));
    }
    return div_q(sin_q30, theta, 24);
}

int32_t cc_f1p_q30(int32_t theta, int32_t sin_q30, int32_t f1_q30)
{
    int64_t t;
    if (in_series(theta)) {
        return (int32_t)poly4_q30(F1P, series_u(theta, &t));
    }
    return div_q_i64((int64_t)sin_q30 - f1_q30, theta, 24);
}

int32_t cc_f2p_q30(int32_t theta, int32_t cos_q30, int32_t f2_q30)
{
    int64_t t;
    if (in_series(theta)) {
        int64_t u = series_u(theta, &t);
        return (int32_t)((mul_i32((int32_t)t, (int32_t)poly4_q30(F2P, u)) + R30) >> 30);
    }
    return div_q_i64((int64_t)cos_q30 - f2_q30, theta, 24);
}

int32_t cc_theta_q24(int32_t k, int32_t s) { return sat32((mul_i32(k, s) + R24) >> 24); }

/* theta = k s and the sines and cosines of theta and phi (Q24, Q30), the terms that the tip,
 * the rotation and the solve share */
struct cc_angles {
    int32_t theta;
    int32_t st;
    int32_t ct;
    int32_t sn;
    int32_t c;
};

static void angles_at(int32_t k, int32_t phi, int32_t s, struct cc_angles *a)
{
    a->theta = cc_theta_q24(k, s);
    q24_sin_cos_q30(a->theta, &a->st, &a->ct);
    q24_sin_cos_q30(phi, &a->sn, &a->c);
}

static void tip_at(const struct cc_angles *a, int32_t s, int32_t out3[3])
{
    int64_t radial = (mul_i32(s, cc_f1_q30(a->theta, a->st, a->ct)) + R30) >> 30; /* Q24: s f1, |.| <= 2^32 */
    out3[0] = sat32((a->sn * radial + R30) >> 30);
    out3[1] = sat32(-((a->c * radial + R30) >> 30));
    out3[2] = sat32((mul_i32(s, cc_f2_q30(a->theta, a->st, a->ct)) + R30) >> 30);
}

static void rotation_at(const struct cc_angles *a, int32_t out9[9])
{
    /* products of two values within +-2^30: every entry within +-2^30 */
    out9[0] = a->c;
    out9[1] = (int32_t)(-((mul_i32(a->sn, a->ct) + R30) >> 30));
    out9[2] = (int32_t)((mul_i32(a->sn, a->st) + R30) >> 30);
    out9[3] = a->sn;
    out9[4] = (int32_t)((mul_i32(a->c, a->ct) + R30) >> 30);
    out9[5] = (int32_t)(-((mul_i32(a->c, a->st) + R30) >> 30));
    out9[6] = 0;
    out9[7] = a->st;
    out9[8] = a->ct;
}

void cc_tip_q24(int32_t k, int32_t phi, int32_t s, int32_t out3[3])
{
    struct cc_angles a;
    angles_at(k, phi, s, &a);
    tip_at(&a, s, out3);
}

void cc_rotation_q30(int32_t k, int32_t phi, int32_t s, int32_t out9[9])
{
    struct cc_angles a;
    angles_at(k, phi, s, &a);
    rotation_at(&a, out9);
}

void cc_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t out9[9])
{
    int32_t theta = cc_theta_q24(k, s);
    int32_t st;
    int32_t ct;
    int32_t sn;
    int32_t c;
    int32_t f1;
    int32_t f2;
    int32_t f1p;
    int32_t f2p;
    int64_t s2;
    int64_t ds2_f1p;
    int64_t radial;
    q24_sin_cos_q30(theta, &st, &ct);
    q24_sin_cos_q30(phi, &sn, &c);
    f1 = cc_f1_q30(theta, st, ct);
    f2 = cc_f2_q30(theta, st, ct);
    f1p = cc_f1p_q30(theta, st, f1);
    f2p = cc_f2p_q30(theta, ct, f2);
    s2 = (mul_i32(s, s) + R24) >> 24;   /* Q24, <= 2^38 */
    ds2_f1p = mul_shr(s2, f1p, 30);      /* Q24, <= 2^39 */
    radial = (mul_i32(s, f1) + R30) >> 30; /* Q24: s f1 */
    out9[0] = sat32(mul_shr(sn, ds2_f1p, 30));
    out9[1] = sat32((c * radial + R30) >> 30);
    out9[2] = sat32((mul_i32(sn, st) + R36) >> 36);
    out9[3] = sat32(-mul_shr(c, ds2_f1p, 30));
    out9[4] = sat32((sn * radial + R30) >> 30);
    out9[5] = sat32(-((mul_i32(c, st) + R36) >> 36));
    out9[6] = sat32(mul_shr(s2, f2p, 30));
    out9[7] = 0;
    out9[8] = sat32(((int64_t)ct + 32) >> 6);
}

/* Ranges for any int32 input: |f| <= 2^31, |v'x|, |v'y| <= 2^32 + 1, |b| <= 2^38, s2 <= 2^38,
 * s4 <= 2^52, m11 in [-2^31, 2^33 + 2^31], |m12| <= 2^32, m22 in [-2^31, 2^32], |r1| <= 2^34,
 * |r2| <= 2^33, |det| < 2^37, numerators < 2^37: every value fits int64, the products
 * b v'x, b^2, s2^2, m11 m22, m12^2, m r go through the exact wide forms. The two solves and
 * the 2x2 block are leaves of their own (dls_phi_rate, dls_ks_rates, dls_ks_block), so their
 * int64 and 128-bit temporaries are never under one another's calls. */

/* dls_phi_rate's quotient in 128 bits, for b or v'x beyond int32 (a frame of its own) */
static CC_NOINLINE int32_t dls_phi_rate_wide(int64_t b, int64_t vx, int32_t damp_phi_q30)
{
    return div_wide_q30_wide(wide_mul(b, vx),
                             wide_add(wide_mul(b, b), wide_mul(damp_phi_q30, Q30_ONE)));
}

/* the solve's terms at q, struct cc_dls's int32 array t that its two solves read: phi's
 * cosine and sine, s, f1, and the column-scaled block's f1', f2' (0 if k is frozen), st, ct
 * (0 if s is frozen) */
enum { DLS_C, DLS_SN, DLS_S, DLS_F1, DLS_F1P, DLS_F2P, DLS_ST, DLS_CT };

/* phi: scalar DLS phi_dot = b v'x / (b^2 + d_phi), b = s f1 in Q30 (0 if phi is frozen);
 * v'x of v' = Rz(-phi) v (Q24). With b and v'x within int32 (every configuration of the
 * box) b v'x < 2^62 and b^2 + d_phi 2^30 < 2^62 + 2^61 fit int64, where fixmath's
 * div_wide_q is the Python's; else the 128-bit form. */
static CC_NOINLINE int32_t dls_phi_rate(const int32_t t[CC_DLS_TERMS], const int32_t v3[3], int32_t damp_phi_q30, int32_t free_phi)
{
    int64_t vx = (mul_i32(t[DLS_C], v3[0]) + mul_i32(t[DLS_SN], v3[1]) + R30) >> 30;
    int64_t b = free_phi ? (mul_i32(t[DLS_S], t[DLS_F1]) + R24) >> 24 : 0;
    if (fits_bits(b, 31) && fits_bits(vx, 31)) {
        return div_wide_q(mul_i32((int32_t)b, (int32_t)vx),
                          mul_i32((int32_t)b, (int32_t)b) + (int64_t)damp_phi_q30 * Q30_ONE, 30);
    }
    return dls_phi_rate_wide(b, vx, damp_phi_q30);
}

/* (k, s): the 2x2 DLS's matrix on the column-scaled block, unknowns (s^2 k_dot, s_dot):
 * s^2, m11, m12, m22 and the determinant into dls (the products of two terms are int32
 * products, mul_i32) */
static CC_NOINLINE void dls_ks_block(struct cc_dls *dls, const int32_t damp3_q30[3])
{
    const int32_t *t = dls->t;
    int64_t s2 = (mul_i32(t[DLS_S], t[DLS_S]) + R24) >> 24;
    int64_t s4 = mul_shr(s2, s2, 24);
    int64_t m11 = (int64_t)(((uint64_t)mul_i32(t[DLS_F1P], t[DLS_F1P]) + (uint64_t)mul_i32(t[DLS_F2P], t[DLS_F2P])
                             + (uint64_t)R30) >> 30)
                  + div_q_i64(damp3_q30[0], s4, 24);
    int64_t m12 = (mul_i32(t[DLS_F1P], t[DLS_ST]) + mul_i32(t[DLS_F2P], t[DLS_CT]) + R30) >> 30;
    int64_t m22 = ((mul_i32(t[DLS_ST], t[DLS_ST]) + mul_i32(t[DLS_CT], t[DLS_CT]) + R30) >> 30) + damp3_q30[2];
    dls->s2 = s2;
    dls->m11 = m11;
    dls->m12 = m12;
    dls->m22 = m22;
    dls->det = dot2_shr(m11, m22, -m12, m12, 30);
}

/* (k, s): the 2x2 DLS's rates for v3 -> out3[0], out3[2]; v'y, v'z of v' = Rz(-phi) v */
static CC_NOINLINE void dls_ks_rates(const struct cc_dls *dls, const int32_t v3[3], int32_t out3[3])
{
    const int32_t *t = dls->t;
    int64_t vy = (mul_i32(t[DLS_C], v3[1]) - mul_i32(t[DLS_SN], v3[0]) + R30) >> 30;
    int64_t vz = v3[2];
    int64_t f1p = t[DLS_F1P];
    int64_t f2p = t[DLS_F2P];
    int64_t st_col = t[DLS_ST];
    int64_t r1 = dot2_shr(f2p, vz, -f1p, vy, 30);
    int64_t r2 = (mul_i32(t[DLS_CT], v3[2]) - st_col * vy + R30) >> 30;
    int32_t x1 = div_q_i64(dot2_shr(dls->m22, r1, -dls->m12, r2, 30), dls->det, 30);
    out3[2] = div_q_i64(dot2_shr(dls->m11, r2, -dls->m12, r1, 30), dls->det, 30);
    out3[0] = div_q_i64(x1, dls->s2, 24);
}

/* cc_dls_prepare from the angles at q */
static void dls_prepare_at(const struct cc_angles *a, int32_t s, const int32_t damp3_q30[3], const int32_t free3[3], struct cc_dls *dls)
{
    int32_t theta = a->theta;
    int32_t f2;
    int32_t *t = dls->t;
    t[DLS_ST] = a->st;
    t[DLS_CT] = a->ct;
    t[DLS_SN] = a->sn;
    t[DLS_C] = a->c;
    t[DLS_S] = s;
    t[DLS_F1] = cc_f1_q30(theta, t[DLS_ST], t[DLS_CT]);
    f2 = cc_f2_q30(theta, t[DLS_ST], t[DLS_CT]);
    t[DLS_F1P] = free3[0] ? cc_f1p_q30(theta, t[DLS_ST], t[DLS_F1]) : 0;
    t[DLS_F2P] = free3[0] ? cc_f2p_q30(theta, t[DLS_CT], f2) : 0;
    if (!free3[2]) {
        t[DLS_ST] = 0; /* st_col */
        t[DLS_CT] = 0; /* ct_col */
    }
    dls->damp_phi_q30 = damp3_q30[1];
    dls->free_phi = free3[1];
    dls_ks_block(dls, damp3_q30);
}

void cc_dls_prepare(int32_t k, int32_t phi, int32_t s, const int32_t damp3_q30[3], const int32_t free3[3], struct cc_dls *dls)
{
    struct cc_angles a;
    angles_at(k, phi, s, &a);
    dls_prepare_at(&a, s, damp3_q30, free3, dls);
}

void cc_frames_dls(int32_t k, int32_t phi, int32_t s, const int32_t damp3_q30[3], const int32_t free3[3], int32_t out3[3], int32_t out9[9], struct cc_dls *dls)
{
    struct cc_angles a;
    angles_at(k, phi, s, &a);
    tip_at(&a, s, out3);
    rotation_at(&a, out9);
    dls_prepare_at(&a, s, damp3_q30, free3, dls);
}

void cc_dls_apply(const struct cc_dls *dls, const int32_t v3[3], int32_t out3[3])
{
    out3[1] = dls_phi_rate(dls->t, v3, dls->damp_phi_q30, dls->free_phi);
    dls_ks_rates(dls, v3, out3);
}

void cc_dls_solve_q24(int32_t k, int32_t phi, int32_t s, const int32_t damp3_q30[3], const int32_t v3[3], int32_t out3[3], const int32_t free3[3])
{
    struct cc_dls dls;
    cc_dls_prepare(k, phi, s, damp3_q30, free3, &dls);
    cc_dls_apply(&dls, v3, out3);
}

/* 1 if the twin (-k, phi + pi) lies nearer the hint: |wrap(phi - hint)| > pi/2 */
static int far_from_hint(int32_t phi, int32_t phi_hint)
{
    int64_t delta = wrap_angle_i64((int64_t)phi - phi_hint);
    return delta > (PI_Q24 >> 1) || delta < -(PI_Q24 >> 1);
}

/* f2(half) = chord / arc (Q30) */
static CC_NOINLINE int32_t chord_per_arc_q30(int32_t half)
{
    int32_t sh;
    int32_t ch;
    q24_sin_cos_q30(half, &sh, &ch);
    return cc_f2_q30(half, sh, ch);
}

/* |p| (Q24), < 2^32 */
static CC_NOINLINE uint64_t chord_q24(const int32_t p3[3])
{
    return isqrt_u64((uint64_t)mul_i32(p3[0], p3[0]) + (uint64_t)mul_i32(p3[1], p3[1])
                     + (uint64_t)mul_i32(p3[2], p3[2]));
}

/* s from the chord |p| = s f2(theta / 2), then k = theta / s -> out3 (the chord and f2 in
 * leaf frames of their own: this frame, under which the division runs, stays small) */
static CC_INLINE void arc_from_chord(const int32_t p3[3], int32_t theta, int32_t phi, int32_t out3[3])
{
    int32_t g = chord_per_arc_q30(theta >> 1); /* chord / arc */
    uint64_t chord = chord_q24(p3);
    /* the Python's div_q(chord, g, 30): fixmath's int32 div_q (a smaller frame than
     * div_q_i64's, the same quotient) for every chord below 2^31 (128 m) */
    int32_t s = chord <= (uint64_t)INT32_MAX ? div_q((int32_t)chord, g, 30)
                                             : div_q_i64((int64_t)chord, g, 30);
    out3[0] = div_q(theta, s, 24);
    out3[1] = phi;
    out3[2] = s;
}

/* cc_ik_q24's angles from R's third column: theta -> angles2[0], phi -> angles2[1]; the
 * status (a frame of its own, not under arc_from_chord's division) */
static CC_NOINLINE int32_t ik_angles(const int32_t r9[9], int32_t phi_hint, int32_t angles2[2])
{
    int64_t a = r9[2];              /* sin(theta) sin(phi) */
    int64_t b = -(int64_t)r9[5];    /* sin(theta) cos(phi) */
    int64_t cz = r9[8];             /* cos(theta) */
    uint64_t sin_abs = isqrt_u64((uint64_t)mul_i32(r9[2], r9[2]) + (uint64_t)mul_i32(r9[5], r9[5])); /* Q30 */
    int32_t status = IK_OK;
    int32_t theta;
    int32_t phi;
    if (sin_abs < STRAIGHT_SIN_Q30) {
        int32_t sp;
        int32_t cp;
        phi = wrap_angle_q24(phi_hint);
        q24_sin_cos_q30(phi, &sp, &cp);
        theta = atan2_q24((mul_i32(r9[2], sp) - mul_i32(r9[5], cp) + R30) >> 30, cz); /* a sp + b cp */
        status = IK_STRAIGHT;
    } else {
        theta = atan2_q24((int64_t)sin_abs, cz);
        phi = atan2_q24(a, b);
        if (far_from_hint(phi, phi_hint)) {
            phi = wrap_angle_q24(phi + PI_Q24);
            theta = -theta;
        }
    }
    angles2[0] = theta;
    angles2[1] = phi;
    return status;
}

int32_t cc_ik_q24(const int32_t p3[3], const int32_t r9[9], int32_t phi_hint, int32_t out3[3])
{
    int32_t angles2[2]; /* theta, phi */
    int32_t status = ik_angles(r9, phi_hint, angles2);
    arc_from_chord(p3, angles2[0], angles2[1], out3);
    return status;
}

/* the straight test isqrt(p_x^2 + p_y^2) < STRAIGHT_RADIAL_Q24 on the square (no root) */
int32_t cc_ik_position_phi_q24(const int32_t p3[3], int32_t phi_hint)
{
    uint64_t radial_sq = (uint64_t)mul_i32(p3[0], p3[0]) + (uint64_t)mul_i32(p3[1], p3[1]);
    int32_t phi;
    if (radial_sq < STRAIGHT_RADIAL_Q24 * STRAIGHT_RADIAL_Q24) {
        return wrap_angle_q24(phi_hint);
    }
    phi = atan2_q24(p3[0], -(int64_t)p3[1]);
    return far_from_hint(phi, phi_hint) ? wrap_angle_q24(phi + PI_Q24) : phi;
}

int32_t cc_ik_position_q24(const int32_t p3[3], int32_t phi_hint, int32_t out3[3])
{
    uint64_t radial = isqrt_u64((uint64_t)mul_i32(p3[0], p3[0]) + (uint64_t)mul_i32(p3[1], p3[1]));
    int32_t theta = atan2_q24((int64_t)radial, p3[2]) * 2; /* |atan2| <= pi */
    int32_t status = IK_OK;
    int32_t phi;
    if (radial < STRAIGHT_RADIAL_Q24) {
        phi = wrap_angle_q24(phi_hint);
        status = IK_STRAIGHT;
    } else {
        phi = atan2_q24(p3[0], -(int64_t)p3[1]);
        if (far_from_hint(phi, phi_hint)) {
            phi = wrap_angle_q24(phi + PI_Q24);
            theta = -theta;
        }
    }
    arc_from_chord(p3, theta, phi, out3);
    return status;
}
