/* The kinematic-period part of the gravity-compensated law: see gravity_load.h and
 * firmware/gravity_load.py (the reference, line for line). */
#include "gravity_load.h"

#include "fixmath.h"
#include "wide.h"

#define ONE30 (INT64_C(1) << 30)
#define R17 INT64_C(131072)
#define R23 INT64_C(4194304)
#define R29 INT64_C(536870912)
#define SERIES_Q24 INT32_C(4194304) /* 0.25 rad: below it the arc functions are series */
/* the own rotation-vector components stay below 4 rad: theta < 2^26.5, the arc functions'
 * exact domain is theta < 2^27 */
#define OMEGA_LIMIT_Q24 (INT64_C(1) << 26)

/* series coefficients (Q30) in powers of t^2, the Python's _A.._DC */
static const int32_t SERIES[6][4] = {
    {1073741824, -178956971, 8947849, -213044}, /* sin t / t */
    {536870912, -44739243, 1491308, -26631},    /* (1 - cos t) / t^2 */
    {178956971, -8947849, 213044, -2959},       /* (t - sin t) / t^3 */
    {-357913941, 35791394, -1278264, 23672},    /* a' / t */
    {-89478485, 5965232, -159783, 2367},        /* b' / t */
    {-17895697, 852176, -17754, 215},           /* c' / t */
};

/* (a0 b0 + a1 b1 + a2 b2 + a3 b3 + 2^(n-1) + bias) >> n exactly (128-bit sum), n = 24 or
 * 30, for a result that fits int64 (the Python's unbounded ints): bias makes the Python's
 * rounding constant, BIAS24 for its R23 (2^22, not half an LSB) with n = 24, 0 for its R29
 * with n = 30 (a constant, not 2^(n-1) formed here: a variable 64-bit shift is a library
 * call on the M0+) */
#define BIAS24 (R23 - INT64_C(8388608))
static int64_t dot4_shr(int64_t a0, int64_t b0, int64_t a1, int64_t b1, int64_t a2, int64_t b2, int64_t a3, int64_t b3, int64_t bias, int n)
{
    wide_t sum = wide_add(wide_mul(a0, b0), wide_mul(a1, b1));
    sum = wide_add(sum, wide_mul(a2, b2));
    sum = wide_add(sum, wide_mul(a3, b3));
    sum = wide_add(sum, wide_mul(bias, 1));
    return wide_shr_round(sum, n);
}

/* 1 if -2^31 < v < 2^31: a product of two such values is below 2^62 */
static int fits31(int64_t v) { return v > -(INT64_C(1) << 31) && v < (INT64_C(1) << 31); }

/* (a b + R23) >> 24 exactly (the Python's Q24 product with its rounding constant) */
static int64_t mul_q24(int64_t a, int64_t b)
{
    if (fits31(a) && fits31(b)) {
        return (a * b + R23) >> 24;
    }
    return dot4_shr(a, b, 0, 0, 0, 0, 0, 0, BIAS24, 24);
}

/* (a b + R29) >> 30 exactly */
static int64_t mul_q30(int64_t a, int64_t b)
{
    if (fits31(a) && fits31(b)) {
        return (a * b + R29) >> 30;
    }
    return dot4_shr(a, b, 0, 0, 0, 0, 0, 0, 0, 30);
}

/* one product's part of an exact sum: p = 2^30 hi + lo, 0 <= lo < 2^30; adds hi to *hi and
 * returns lo */
static int64_t split30(int64_t p, int64_t *hi)
{
    int64_t h = p >> 30;
    *hi += h;
    return p - h * ONE30;
}

/* (a0 b0 + a1 b1 + a2 b2 + a3 b3 + R29) >> 30 exactly: in int64 when every factor is below
 * 2^31 (each product < 2^62, their sum split into the his and the los), else in 128 bits */
static int64_t dot4_q30(int64_t a0, int64_t b0, int64_t a1, int64_t b1, int64_t a2, int64_t b2, int64_t a3, int64_t b3)
{
    if (fits31(a0) && fits31(b0) && fits31(a1) && fits31(b1) && fits31(a2) && fits31(b2) && fits31(a3) && fits31(b3)) {
        int64_t hi = 0;
        int64_t lo = split30(a0 * b0, &hi) + split30(a1 * b1, &hi) + split30(a2 * b2, &hi) + split30(a3 * b3, &hi);
        return hi + ((lo + R29) >> 30); /* lo < 2^32 */
    }
    return dot4_shr(a0, b0, a1, b1, a2, b2, a3, b3, 0, 30);
}

/* (a0 b0 - a1 b1 + R23) >> 24 exactly: in int64 when the difference cannot overflow (every
 * factor below 2^31 and one product's magnitude below 2^61), else in 128 bits */
static int64_t cross_term(int64_t a0, int64_t b0, int64_t a1, int64_t b1)
{
    if (fits31(a0) && fits31(b0) && fits31(a1) && fits31(b1)) {
        int64_t p0 = a0 * b0;
        int64_t p1 = a1 * b1;
        if (p1 > -(INT64_C(1) << 61) && p1 < (INT64_C(1) << 61)) {
            return (p0 - p1 + R23) >> 24; /* |p0 - p1| < 2^62 + 2^61 */
        }
    }
    return dot4_shr(a0, b0, -a1, b1, 0, 0, 0, 0, BIAS24, 24);
}

/* the Python's div_q(a, b, 24) for int64 a, b: fixmath's step division (div_sat_u64_u32,
 * no 64-bit library division on the M0+) when |b| <= 2^31 and |a| < 2^39, else div_q_i64 */
static int32_t div_q24_i64(int64_t a, int64_t b)
{
    uint64_t ua = mag_u64(a);
    uint64_t ub = mag_u64(b);
    if (ub != 0u && ub <= (UINT64_C(1) << 31) && ua < (UINT64_C(1) << 39)) {
        return div_sat_u64_u32((ua << 24) + (ub >> 1), (uint32_t)ub, (a < 0) != (b < 0));
    }
    return div_q_i64(a, b, 24);
}

/* the same for div_q(a, b, 30), |a| < 2^33 */
static int32_t div_q30_i64(int64_t a, int64_t b)
{
    uint64_t ua = mag_u64(a);
    uint64_t ub = mag_u64(b);
    if (ub != 0u && ub <= (UINT64_C(1) << 31) && ua < (UINT64_C(1) << 33)) {
        return div_sat_u64_u32((ua << 30) + (ub >> 1), (uint32_t)ub, (a < 0) != (b < 0));
    }
    return div_q_i64(a, b, 30);
}

/* c0 + c1 t^2 + c2 t^4 + c3 t^6 (Q30) by Horner: |v| < 2^30 and t2 < 2^26, each product
 * fits int64 */
static int32_t series(const int32_t coef[4], int64_t t2_q30)
{
    int64_t v = coef[3];
    v = coef[2] + ((v * t2_q30 + R29) >> 30);
    v = coef[1] + ((v * t2_q30 + R29) >> 30);
    return (int32_t)(coef[0] + ((v * t2_q30 + R29) >> 30)); /* |value| < 2^30 */
}

/* st->arc_q30 = (a, b, c, a'/t, b'/t, c'/t) of theta (Q24 rad, 0 <= theta < 2^27: every
 * bound below), st->sc_q30 = (sin t, cos t). t2 <= 2^30, t3 < 2^33, t4 <= 2^36, t5 < 2^39;
 * the dividends are below 2^36: div_q24_i64 is the Python's div_q. */
void arc_functions_q30(int32_t theta_q24, struct gravity_load_state *st)
{
    int32_t *out = st->arc_q30;
    int64_t theta = theta_q24;
    int64_t sn;
    int64_t cs;
    int64_t t30;
    int64_t t2;
    int64_t t3;
    int64_t t4;
    int64_t t5;
    int64_t one_cos;
    int64_t t_minus_sin;
    int k;
    q24_sin_cos_q30(theta_q24, &st->sc_q30[0], &st->sc_q30[1]);
    if (theta_q24 < SERIES_Q24) {
        int64_t t2_q30 = (theta * theta + R17) >> 18; /* Q30 */
        for (k = 0; k < 6; k++) {
            out[k] = series(SERIES[k], t2_q30);
        }
        return;
    }
    sn = st->sc_q30[0];
    cs = st->sc_q30[1];
    t30 = theta * 64; /* theta << 6 */
    t2 = (theta * theta + R23) >> 24;
    t3 = (t2 * theta + R23) >> 24;
    t4 = (t2 * t2 + R23) >> 24;
    t5 = (t4 * theta + R23) >> 24;
    one_cos = ONE30 - cs;
    t_minus_sin = t30 - sn;
    out[0] = div_q(st->sc_q30[0], theta_q24, 24);
    out[1] = div_q24_i64(one_cos, t2);
    out[2] = div_q24_i64(t_minus_sin, t3);
    out[3] = div_q24_i64(((t30 * cs + R29) >> 30) - sn, t3);
    out[4] = div_q24_i64(((t30 * sn + R29) >> 30) - 2 * one_cos, t4);
    /* (one_cos t30 + 2^29) >> 30 = (one_cos theta + 2^23) >> 24 exactly (t30 = 64 theta):
     * one_cos t30 can reach 2^64, one_cos theta < 2^58 */
    out[5] = div_q24_i64(((one_cos * theta + 2 * R23) >> 24) - 3 * t_minus_sin, t5);
}

/* Module j's (0-based) flange rotation st->rot_q30 and arc centroid st->cen_q24 from its
 * local tip tips_q24[3j..3j+2] alone (any int32 tip but those refused, GRAV_LOAD_BAD_TIP,
 * untouched: gravity_load.h): theta = 2 atan2(|p_xy|, p_z) in
 * [0, 2 pi], the plane n = (-p_y, p_x) / |p_xy|, s from the chord. |n_x|, |n_y| <= 2^30
 * (|p_x|, |p_y| <= |p_xy|), v = 1 - cos in [0, 2^31]: every rotation entry within
 * [-2^31, 2^31] (r[1] reaches 2^31, hence int64), s theta < 2^33.7 (its product with n is
 * formed in 128 bits). */
int32_t tip_geometry(const int32_t *tips_q24, int32_t j, struct gravity_load_state *st)
{
    int64_t px = tips_q24[3 * j];
    int64_t py = tips_q24[3 * j + 1];
    int64_t pz = tips_q24[3 * j + 2];
    uint64_t xy2 = (uint64_t)(px * px) + (uint64_t)(py * py); /* <= 2^63 */
    int64_t radial = (int64_t)isqrt_u64(xy2);
    int32_t theta = 2 * atan2_q24(radial, pz); /* radial >= 0: [0, 2 pi] */
    int32_t s;
    int64_t nx;
    int64_t ny;
    int64_t sn;
    int64_t v;
    int64_t nxy;
    int64_t st_theta;
    int64_t c_fn;
    int64_t *r = st->rot_q30;
    if (theta < 0) {
        return GRAV_LOAD_BAD_TIP; /* atan2_q24 gave -pi for y > 0 (gravity_load.h) */
    }
    arc_functions_q30(theta >> 1, st);
    s = div_q30_i64((int64_t)isqrt_u64(xy2 + (uint64_t)(pz * pz)), st->arc_q30[0]); /* Q24 */
    nx = radial > 0 ? div_q30_i64(-py, radial) : ONE30;
    ny = radial > 0 ? div_q30_i64(px, radial) : 0;
    arc_functions_q30(theta, st);
    sn = st->sc_q30[0];
    v = ONE30 - st->sc_q30[1];
    nxy = (nx * ny + R29) >> 30;
    r[0] = ONE30 + ((v * (((nx * nx + R29) >> 30) - ONE30) + R29) >> 30);
    r[1] = (v * nxy + R29) >> 30;
    r[2] = (sn * ny + R29) >> 30;
    r[3] = r[1];
    r[4] = ONE30 + ((v * (((ny * ny + R29) >> 30) - ONE30) + R29) >> 30);
    r[5] = -((sn * nx + R29) >> 30);
    r[6] = -r[2];
    r[7] = -r[5];
    r[8] = ONE30 - v;
    st_theta = ((int64_t)s * theta + R23) >> 24; /* s theta, Q24 m rad */
    c_fn = st->arc_q30[2];
    st->cen_q24[0] = mul_q30(mul_q30(st_theta, ny), c_fn);
    st->cen_q24[1] = -mul_q30(mul_q30(st_theta, nx), c_fn);
    st->cen_q24[2] = ((int64_t)s * st->arc_q30[1] + R29) >> 30;
    return GRAV_LOAD_OK;
}

/* out = a x b, Q24 x Q24 -> Q24, exact (out must not be a or b) */
static void cross(const int64_t a[3], const int64_t b[3], int64_t out[3])
{
    out[0] = cross_term(a[1], b[2], a[2], b[1]);
    out[1] = cross_term(a[2], b[0], a[0], b[2]);
    out[2] = cross_term(a[0], b[1], a[1], b[0]);
}

/* Component k of e_j x v (j = 0: x, 1: y) */
static int64_t e_cross(int j, const int64_t v[3], int k)
{
    if (j == 0) { /* e_x x v = (0, -v_z, v_y) */
        return k == 0 ? 0 : (k == 1 ? -v[2] : v[1]);
    }
    return k == 0 ? v[2] : (k == 1 ? 0 : -v[0]); /* e_y x v = (v_z, 0, -v_x) */
}

/* Component k of b (omega x (e_j x H)), omega = (ox, oy, 0) Q24 (|o| < 2^26), b Q30 -> Q24:
 * |w| < 2^58 */
static int64_t w_cross_e_cross(int j, int64_t ox, int64_t oy, const int64_t h[3], int64_t b, int k)
{
    int64_t w;
    if (k == 0) {
        w = oy * e_cross(j, h, 2);
    } else if (k == 1) {
        w = -ox * e_cross(j, h, 2);
    } else {
        w = ox * e_cross(j, h, 1) - oy * e_cross(j, h, 0);
    }
    return (((w + R23) >> 24) * b + R29) >> 30;
}

/* G_i from the own planned strain (its s, ox, oy: |s| < 2^31, |ox|, |oy| < 2^26), the
 * distal moment st->h_q24 and mass mass_d (< 2^37) */
static void own_rows(const struct gravity_load_config *cfg, struct gravity_load_state *st, int64_t s, int64_t ox, int64_t oy, int64_t mass_d)
{
    int64_t m = cfg->mass_q24;
    int64_t a;
    int64_t b;
    int64_t c;
    int64_t da;
    int64_t db;
    int64_t dc;
    int64_t v0;
    int64_t v1;
    int64_t v2;
    int64_t h[3];
    int32_t *gm = st->gmat_q16;
    int64_t *wxh = st->wxh_q24;
    int64_t *tmp = st->tmp_q24;
    int64_t *omega = st->cen_q24; /* scratch: (ox, oy, 0) */
    int row;
    int k;
    arc_functions_q30((int32_t)isqrt_u64((uint64_t)(ox * ox + oy * oy)), st); /* < 2^26.5 */
    a = st->arc_q30[0];
    b = st->arc_q30[1];
    c = st->arc_q30[2];
    da = st->arc_q30[3];
    db = st->arc_q30[4];
    dc = st->arc_q30[5];
    /* row 2 (eps): -(m C + M P), C = (oy c, -ox c, b), P = (oy b, -ox b, a) */
    v0 = dot4_q30(m, (oy * c + R23) >> 24, mass_d, (oy * b + R23) >> 24, 0, 0, 0, 0);
    v1 = dot4_q30(m, (ox * c + R23) >> 24, mass_d, (ox * b + R23) >> 24, 0, 0, 0, 0);
    v2 = dot4_q30(m, b, mass_d, a, 0, 0, 0, 0);
    gm[6] = sat32(-((v0 + 128) >> 8));
    gm[7] = sat32((v1 + 128) >> 8);
    gm[8] = sat32(-((v2 + 128) >> 8));
    for (k = 0; k < 3; k++) {
        h[k] = st->h_q24[k];
    }
    omega[0] = ox;
    omega[1] = oy;
    omega[2] = 0;
    cross(omega, h, wxh); /* omega x H */
    for (row = 0; row < 2; row++) {
        int64_t o_j = row == 0 ? ox : oy;
        int64_t a_j = (da * o_j + R23) >> 24; /* d a / d omega_j, Q30 */
        int64_t b_j = (db * o_j + R23) >> 24;
        int64_t c_j = (dc * o_j + R23) >> 24;
        int64_t dp0 = ((oy * b_j + R23) >> 24) + (row == 1 ? b : 0);
        int64_t dp1 = -((ox * b_j + R23) >> 24) - (row == 0 ? b : 0);
        int64_t dc0 = ((oy * c_j + R23) >> 24) + (row == 1 ? c : 0);
        int64_t dc1 = -((ox * c_j + R23) >> 24) - (row == 0 ? c : 0);
        int64_t ms = (m * s + R23) >> 24;   /* Q24 kg m; |m s| < 2^62 */
        int64_t mds = mul_q24(mass_d, s);
        cross(omega, wxh, tmp); /* omega x (omega x H) */
        for (k = 0; k < 3; k++) {
            int64_t ejh = e_cross(row, h, k);
            int64_t ejwh = e_cross(row, wxh, k);
            int64_t dcen = k == 0 ? dc0 : (k == 1 ? dc1 : b_j);
            int64_t dpos = k == 0 ? dp0 : (k == 1 ? dp1 : a_j);
            int64_t drh = dot4_q30(a_j, wxh[k], a, ejh, b_j, tmp[k], b, ejwh) + w_cross_e_cross(row, ox, oy, h, b, k);
            int64_t total = dot4_q30(ms, dcen, mds, dpos, 0, 0, 0, 0) + drh; /* Q24 kg m */
            gm[3 * row + k] = sat32(-((total + 128) >> 8));
        }
    }
}

int32_t gravity_feedforward(const struct gravity_load_config *cfg, struct gravity_load_state *st, const int32_t *tips_q24, const int32_t u_own_q24[3], const int32_t g0_q24[3])
{
    int32_t n = cfg->modules;
    int32_t i = cfg->index - 1;
    int64_t m = cfg->mass_q24;
    int32_t *h = st->h_q24;
    int64_t *tmp = st->tmp_q24;
    int32_t *g = st->g_plan_q24;
    int64_t mass_d = 0;
    int64_t s;
    int64_t ox;
    int64_t oy;
    int32_t j;
    int k;
    if (n < 1 || n > GRAV_LOAD_MAX_MODULES || i < 0 || i >= n) {
        return GRAV_LOAD_BAD_CONFIG;
    }
    /* the own rows' s and rotation vector (the Python's _own_rows, checked first) */
    s = cfg->length_q24 + (((int64_t)cfg->length_q24 * u_own_q24[2] + R23) >> 24); /* Q24 m */
    if (s <= -(INT64_C(1) << 31) || s >= (INT64_C(1) << 31)) {
        return GRAV_LOAD_BAD_STRAIN;
    }
    ox = (u_own_q24[0] * s + R23) >> 24; /* Q24 rad; |u s| < 2^62 */
    oy = (u_own_q24[1] * s + R23) >> 24;
    if (ox <= -OMEGA_LIMIT_Q24 || ox >= OMEGA_LIMIT_Q24 || oy <= -OMEGA_LIMIT_Q24 || oy >= OMEGA_LIMIT_Q24) {
        return GRAV_LOAD_BAD_STRAIN;
    }
    h[0] = 0;
    h[1] = 0;
    h[2] = 0;
    for (j = n - 1; j > i; j--) { /* distal recursion H = m c + M p + R H */
        const int64_t *r;
        if (tip_geometry(tips_q24, j, st) != GRAV_LOAD_OK) {
            return GRAV_LOAD_BAD_TIP;
        }
        r = st->rot_q30;
        for (k = 0; k < 3; k++) {
            tmp[k] = dot4_q30(r[3 * k], h[0], r[3 * k + 1], h[1], r[3 * k + 2], h[2], 0, 0);
        }
        for (k = 0; k < 3; k++) {
            h[k] = sat32(tmp[k] + mul_q24(m, st->cen_q24[k]) + mul_q24(mass_d, tips_q24[3 * j + k]));
        }
        mass_d += m;
    }
    g[0] = g0_q24[0];
    g[1] = g0_q24[1];
    g[2] = g0_q24[2];
    for (j = 0; j < i; j++) { /* planned gravity chain g <- R^T g */
        const int64_t *r;
        if (tip_geometry(tips_q24, j, st) != GRAV_LOAD_OK) {
            return GRAV_LOAD_BAD_TIP;
        }
        r = st->rot_q30;
        for (k = 0; k < 3; k++) {
            tmp[k] = dot4_q30(r[k], g[0], r[3 + k], g[1], r[6 + k], g[2], 0, 0);
            if (tmp[k] < INT32_MIN || tmp[k] > INT32_MAX) {
                return GRAV_LOAD_BAD_GRAVITY;
            }
        }
        g[0] = (int32_t)tmp[0];
        g[1] = (int32_t)tmp[1];
        g[2] = (int32_t)tmp[2];
    }
    own_rows(cfg, st, s, ox, oy, mass_d);
    return GRAV_LOAD_OK;
}

/* gravity_load.py, plan_chain_tip: out_q24 = the tip (Q24 m, in {S_0}) of the chain of every
 * module's broadcast local tip at its flange, P <- p_j + R_j P from module N down to 1;
 * GRAV_LOAD_BAD_TIP (out_q24 partial) where tip_geometry refuses a tip (gravity_load.h) */
int32_t plan_chain_tip(const int32_t *tips_q24, int32_t modules, struct gravity_load_state *st, int32_t out_q24[3])
{
    int64_t *tmp = st->tmp_q24;
    int32_t j;
    int k;
    out_q24[0] = 0;
    out_q24[1] = 0;
    out_q24[2] = 0;
    for (j = modules - 1; j >= 0; j--) {
        const int64_t *r;
        if (tip_geometry(tips_q24, j, st) != GRAV_LOAD_OK) {
            return GRAV_LOAD_BAD_TIP;
        }
        r = st->rot_q30;
        for (k = 0; k < 3; k++) {
            tmp[k] = dot4_q30(r[3 * k], out_q24[0], r[3 * k + 1], out_q24[1], r[3 * k + 2], out_q24[2], 0, 0);
        }
        for (k = 0; k < 3; k++) {
            out_q24[k] = sat32(tmp[k] + tips_q24[3 * j + k]);
        }
    }
    return GRAV_LOAD_OK;
}
