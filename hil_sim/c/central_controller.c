/* The centralized baseline controller: see central_controller.h (the law, the formats). */
#include "central_controller.h"

#include <string.h>

#if defined(__has_include)
#if __has_include("fixmath.h")
#include "cc_kinematics.h"
#include "fixmath.h"
#include "linalg3.h"
#include "wide.h"
#else
#include "../../firmware/c/cc_kinematics.h"
#include "../../firmware/c/fixmath.h"
#include "../../firmware/c/linalg3.h"
#include "../../firmware/c/wide.h"
#endif
#else
#include "cc_kinematics.h"
#include "fixmath.h"
#include "linalg3.h"
#include "wide.h"
#endif

#define R17 INT64_C(131072)
#define R24 INT64_C(8388608)
#define R30 INT64_C(536870912)
#define PIVOT_MAX (INT64_C(1) << 31)
#define Y_LIMIT (INT64_C(1) << 60) /* |y| bound: 6.9e10 in Q24, far beyond any arm */

static int valid(int32_t modules) { return modules >= 1 && modules <= CENTRAL_N_MAX; }

/* --- forward kinematics and the tip Jacobian ---------------------------------------------- */

/* column block i of J (module i + 1): R_{i} (J_p(q) + [s u, e_z x rho, k u]), u = w x rho,
 * w = (cos phi, sin phi, 0), rho = R_{i}^T (tip - x_{i+1}) (0-based slots) */
static void jacobian_block(struct central_kinematic_state *st, int32_t i)
{
    const int32_t *q = st->q + 3 * i;
    const int32_t *rot = st->rot + 9 * i;
    int32_t d[3];
    int32_t rho[3];
    int32_t u[3];
    int32_t loc[9];
    int32_t blk[9];
    int32_t sn;
    int32_t cs;
    int r;
    for (r = 0; r < 3; r++) {
        d[r] = sub_sat(st->tip[r], st->origin[3 * i + r]);
    }
    mat3t_vec_q30_q24(rot, d, rho);
    cc_jacobian_q24(q[0], q[1], q[2], loc);
    q24_sin_cos_q30(q[1], &sn, &cs);
    /* |sn|, |cs| <= 2^30: the products and their difference fit int64 */
    u[0] = q30_mul(sn, rho[2]);
    u[1] = q30_mul(-cs, rho[2]);
    u[2] = sat32(((int64_t)cs * rho[1] - (int64_t)sn * rho[0] + R30) >> 30);
    for (r = 0; r < 3; r++) {
        loc[3 * r] = add_sat(loc[3 * r], q24_mul(q[2], u[r]));         /* d/dk: s u */
        loc[3 * r + 2] = add_sat(loc[3 * r + 2], q24_mul(q[0], u[r])); /* d/ds: k u */
    }
    loc[1] = sub_sat(loc[1], rho[1]); /* d/dphi: e_z x rho = (-rho_y, rho_x, 0) */
    loc[4] = add_sat(loc[4], rho[0]);
    mat3_mul_q30_qn(rot, loc, blk);
    for (r = 0; r < 3; r++) {
        st->jac[3 * i][r] = blk[3 * r];
        st->jac[3 * i + 1][r] = blk[3 * r + 1];
        st->jac[3 * i + 2][r] = blk[3 * r + 2];
    }
}

int32_t central_forward(const struct central_kinematic_config *cfg, struct central_kinematic_state *st)
{
    int32_t n = cfg->modules;
    int32_t i;
    int32_t p[3];
    int32_t step[3];
    int32_t rot_q[9];
    int r;
    if (!valid(n)) {
        return CENTRAL_BAD_MODULES;
    }
    memset(st->rot, 0, 9 * sizeof(st->rot[0]));
    st->rot[0] = Q30_ONE;
    st->rot[4] = Q30_ONE;
    st->rot[8] = Q30_ONE;
    for (i = 0; i < n; i++) {
        const int32_t *q = st->q + 3 * i;
        cc_tip_q24(q[0], q[1], q[2], p);
        mat3_vec_q30_q24(st->rot + 9 * i, p, step);
        for (r = 0; r < 3; r++) {
            st->origin[3 * i + r] = i > 0 ? add_sat(st->origin[3 * (i - 1) + r], step[r]) : step[r];
        }
        if (i + 1 < n) {
            cc_rotation_q30(q[0], q[1], q[2], rot_q);
            mat3_mul_q30_qn(st->rot + 9 * i, rot_q, st->rot + 9 * (i + 1));
        }
    }
    memcpy(st->tip, st->origin + 3 * (n - 1), sizeof(st->tip));
    for (i = 0; i < n; i++) {
        jacobian_block(st, i);
    }
    return CENTRAL_OK;
}

/* --- the damped pseudo-inverse ------------------------------------------------------------ */

/* A = J J^T + lambda^2 I over the first cols columns, Q30 (each Q48 product rounded to Q30:
 * |term| <= 2^44, so the sum of 192 stays below 2^52) */
static void normal_matrix(const struct central_kinematic_state *st, int32_t cols, int32_t lam_sq,
                          int64_t a[3][3])
{
    int r;
    int s;
    int32_t c;
    for (r = 0; r < 3; r++) {
        for (s = 0; s <= r; s++) {
            int64_t sum = 0;
            for (c = 0; c < cols; c++) {
                sum += ((int64_t)st->jac[c][r] * st->jac[c][s] + R17) >> 18;
            }
            a[r][s] = sum;
            a[s][r] = sum;
        }
        a[r][r] += lam_sq;
    }
}

/* round(c 2^(30 - e) / d) for 1 <= d <= 2^31, |c| < 2^35, 0 <= e <= 30, within +-Y_LIMIT:
 * the Q24 quotient of a Q24 c by the Q30 pivot d 2^e */
static int64_t quotient(int64_t c, int64_t d, int e)
{
    int sh = 30 - e;
    int64_t whole = c / d;
    int64_t rest = c - whole * d; /* |rest| < d, the sign of c */
    int64_t half = rest < 0 ? -(d / 2) : d / 2;
    if (whole >= (Y_LIMIT >> sh) || whole <= -(Y_LIMIT >> sh)) {
        return whole > 0 ? Y_LIMIT : -Y_LIMIT;
    }
    return whole * (INT64_C(1) << sh) + (rest * (INT64_C(1) << sh) + half) / d;
}

static int64_t clamp_y(int64_t v) { return v > Y_LIMIT ? Y_LIMIT : (v < -Y_LIMIT ? -Y_LIMIT : v); }

static int64_t pivot(int64_t v, int64_t floor_d) { return v < floor_d ? floor_d : (v > PIVOT_MAX ? PIVOT_MAX : v); }

/* y = A^-1 b (b Q24, y Q24) for the symmetric positive definite A (Q30): A = 2^e A' with
 * max diag A' <= 2^30, then P A' P^T = L D L^T with diagonal pivoting (the largest remaining
 * diagonal first), so every multiplier |l| <= 1 (Q30). A pivot is kept >= lambda^2 / 2^e
 * (>= 1), its exact value's lower bound. Multiplier products go through mul_shr (exact). */
static void solve3(int64_t a[3][3], int32_t lam_sq, const int32_t b[3], int64_t y[3])
{
    int64_t big = a[0][0];
    int64_t floor_d;
    int64_t d0;
    int64_t d1;
    int64_t d2;
    int64_t s11;
    int64_t s22;
    int64_t s21;
    int64_t c1;
    int64_t c2;
    int64_t y0;
    int64_t y1;
    int64_t y2;
    int32_t l10;
    int32_t l20;
    int32_t l21;
    int32_t tmp;
    int p0 = 0;
    int p1;
    int p2;
    int e = 0;
    int r;
    int s;
    for (r = 1; r < 3; r++) {
        if (a[r][r] > big) {
            big = a[r][r];
            p0 = r;
        }
    }
    while (big >= (INT64_C(1) << 30)) {
        big >>= 1;
        e++;
    }
    if (e > 0) {
        for (r = 0; r < 3; r++) {
            for (s = 0; s < 3; s++) {
                a[r][s] = (a[r][s] + (INT64_C(1) << (e - 1))) >> e;
            }
        }
    }
    floor_d = lam_sq >> e;
    if (floor_d < 1) {
        floor_d = 1;
    }
    p1 = p0 == 2 ? 0 : p0 + 1;
    p2 = p1 == 2 ? 0 : p1 + 1;
    d0 = pivot(a[p0][p0], floor_d);
    l10 = div_wide_q(a[p1][p0], d0, 30);
    l20 = div_wide_q(a[p2][p0], d0, 30);
    s11 = a[p1][p1] - mul_shr(l10, a[p1][p0], 30);
    s22 = a[p2][p2] - mul_shr(l20, a[p2][p0], 30);
    s21 = a[p2][p1] - mul_shr(l20, a[p1][p0], 30);
    if (s22 > s11) { /* second pivot: the larger Schur diagonal */
        int64_t t = s11;
        s11 = s22;
        s22 = t;
        tmp = l10;
        l10 = l20;
        l20 = tmp;
        r = p1;
        p1 = p2;
        p2 = r;
    }
    d1 = pivot(s11, floor_d);
    l21 = div_wide_q(s21, d1, 30);
    d2 = pivot(s22 - mul_shr(l21, s21, 30), floor_d);
    /* L c = P b, D z = c, L^T (P y) = z */
    c1 = b[p1] - mul_shr(l10, b[p0], 30);
    c2 = b[p2] - mul_shr(l20, b[p0], 30) - mul_shr(l21, c1, 30);
    y2 = quotient(c2, d2, e);
    y1 = clamp_y(quotient(c1, d1, e) - mul_shr(l21, y2, 30));
    y0 = clamp_y(quotient(b[p0], d0, e) - mul_shr(l10, y1, 30) - mul_shr(l20, y2, 30));
    y[p0] = y0;
    y[p1] = y1;
    y[p2] = y2;
}

/* round(j ym 2^g / 2^24) within +-2^61, |j| <= 2^31, |ym| <= 2^30, 0 <= g <= 31 */
static int64_t scaled_term(int32_t j, int32_t ym, int g)
{
    int64_t p = (int64_t)j * ym; /* |p| <= 2^61 */
    int64_t limit;
    if (g < 24) {
        return (p + (INT64_C(1) << (23 - g))) >> (24 - g);
    }
    limit = INT64_C(1) << (61 - (g - 24));
    if (p >= limit || p <= -limit) {
        return p > 0 ? INT64_C(1) << 61 : -(INT64_C(1) << 61);
    }
    return p * (INT64_C(1) << (g - 24));
}

/* q_dot = J^T y over the first cols columns, each y_r as Y_r 2^g_r with |Y_r| <= 2^30 (a
 * mantissa of 30 bits per row: a large y along a rank gap of J costs the other rows
 * nothing) */
static void transpose_times(struct central_kinematic_state *st, int32_t cols)
{
    int32_t ym[3];
    int g[3];
    int32_t c;
    int r;
    for (r = 0; r < 3; r++) {
        int64_t m = st->y[r] < 0 ? -st->y[r] : st->y[r]; /* |y| <= 2^60 */
        g[r] = 0;
        while ((m >> g[r]) >= (INT64_C(1) << 30)) {
            g[r]++;
        }
        ym[r] = (int32_t)(g[r] > 0 ? (st->y[r] + (INT64_C(1) << (g[r] - 1))) >> g[r] : st->y[r]);
    }
    for (c = 0; c < cols; c++) {
        st->q_dot[c] = sat32(scaled_term(st->jac[c][0], ym[0], g[0])
                             + scaled_term(st->jac[c][1], ym[1], g[1])
                             + scaled_term(st->jac[c][2], ym[2], g[2]));
    }
}

static void damped_rates(const struct central_kinematic_config *cfg, struct central_kinematic_state *st, const int32_t b[3])
{
    int64_t a[3][3];
    int32_t cols = 3 * cfg->modules;
    normal_matrix(st, cols, cfg->lam_sq_q30, a);
    solve3(a, cfg->lam_sq_q30, b, st->y);
    transpose_times(st, cols);
}

/* --- active set, rate limit, integration -------------------------------------------------- */

static void zero_column(struct central_kinematic_state *st, int32_t c)
{
    memset(st->jac[c], 0, sizeof(st->jac[c]));
}

/* freeze every k or s at its box limit that q_dot pushes further out; the count */
static int32_t freeze(const struct central_kinematic_config *cfg, struct central_kinematic_state *st)
{
    int32_t k_min = neg_sat(cfg->k_max_q24);
    int32_t frozen = 0;
    int32_t i;
    for (i = 0; i < 3 * cfg->modules; i += 3) {
        const int32_t *q = st->q + i;
        const int32_t *qd = st->q_dot + i;
        if ((q[0] >= cfg->k_max_q24 && qd[0] > 0) || (q[0] <= k_min && qd[0] < 0)) {
            zero_column(st, i);
            frozen++;
        }
        if ((q[2] >= cfg->s_max_q24 && qd[2] > 0) || (q[2] <= cfg->s_min_q24 && qd[2] < 0)) {
            zero_column(st, i + 2);
            frozen++;
        }
    }
    return frozen;
}

/* q_dot scaled uniformly so that every |q_dot_i[c]| <= rate_max[c] (ratios cross-multiplied) */
static void limit_all_rates(const struct central_kinematic_config *cfg, struct central_kinematic_state *st)
{
    int32_t cols = 3 * cfg->modules;
    int32_t worst = -1; /* the column of the largest |q_dot| / rate_max */
    int32_t worst_max = 0;  /* its rate_max */
    int32_t i;
    int c;
    for (i = 0; i < cols; i += 3) {
        for (c = 0; c < 3; c++) {
            int32_t mag = abs_sat(st->q_dot[i + c]);
            int32_t lim = cfg->rate_max_q24[c];
            if (mag > lim && (worst < 0 || (int64_t)mag * worst_max
                                               > (int64_t)abs_sat(st->q_dot[worst]) * lim)) {
                worst = i + c;
                worst_max = lim;
            }
        }
    }
    st->saturated = 0;
    if (worst >= 0) {
        int32_t factor = div_q(worst_max, abs_sat(st->q_dot[worst]), 30);
        for (i = 0; i < cols; i++) {
            st->q_dot[i] = sat32(((int64_t)st->q_dot[i] * factor + R30) >> 30);
        }
        st->saturated = 1;
    }
}

static void integrate_all(const struct central_kinematic_config *cfg, struct central_kinematic_state *st)
{
    int32_t k_min = neg_sat(cfg->k_max_q24);
    int32_t i;
    int32_t inc[3];
    int c;
    for (i = 0; i < 3 * cfg->modules; i += 3) {
        int32_t *q = st->q + i;
        for (c = 0; c < 3; c++) {
            inc[c] = sat32(((int64_t)cfg->dt_q24 * st->q_dot[i + c] + R24) >> 24);
        }
        q[0] = clamp(add_sat(q[0], inc[0]), k_min, cfg->k_max_q24);
        q[1] = wrap_angle_q24(add_sat(q[1], inc[1]));
        q[2] = clamp(add_sat(q[2], inc[2]), cfg->s_min_q24, cfg->s_max_q24);
    }
}

int32_t central_kinematic_step(const struct central_kinematic_config *cfg, struct central_kinematic_state *st)
{
    int32_t b[3];
    int r;
    if (central_forward(cfg, st) != CENTRAL_OK) {
        return CENTRAL_BAD_MODULES;
    }
    for (r = 0; r < 3; r++) {
        st->err[r] = sat32((int64_t)st->target[r] - st->tip[r]);
        b[r] = q24_mul(cfg->gain_q24, st->err[r]);
    }
    damped_rates(cfg, st, b);
    st->frozen = freeze(cfg, st);
    if (st->frozen > 0) {
        damped_rates(cfg, st, b);
    }
    limit_all_rates(cfg, st);
    integrate_all(cfg, st);
    return CENTRAL_OK;
}

/* --- the dynamic layer -------------------------------------------------------------------- */

int32_t central_dynamic_step(const struct central_dynamic_config *cfg, struct central_dynamic_state *st, const int32_t *q_cmd_q24, const int32_t *u_meas_q24, const int32_t *g_base_q24)
{
    int32_t i;
    if (!valid(cfg->modules)) {
        return CENTRAL_BAD_MODULES;
    }
    for (i = 0; i < cfg->modules; i++) {
        const int32_t *q = q_cmd_q24 + 3 * i;
        int32_t *u_ref = st->u_ref_q24 + 3 * i;
        cc_strain_q24(q[0], q[1], q[2], cfg->module[i].inv_length_q24, u_ref);
        dyn_step(&cfg->module[i], &st->module[i], u_ref, u_meas_q24 + 3 * i, g_base_q24 + 3 * i);
    }
    return CENTRAL_OK;
}
