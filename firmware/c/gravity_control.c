/* The 1 kHz step of the gravity-compensated dynamic controller: see gravity_control.h and
 * firmware/gravity_control.py (the reference, line for line). */
#include "gravity_control.h"

#include "fixmath.h"
#include "wide.h"

#define R12 INT64_C(2048)
#define R18 INT64_C(131072)
#define R24 INT64_C(8388608)
#define R29 INT64_C(536870912)

/* grav_step's sections, one leaf frame each (as dyn_step's: their int64 values are many and
 * the M0+ spills them; one frame holding them all sits under every call of the step) */
#if defined(__GNUC__)
#define GRAV_NOINLINE __attribute__((noinline))
#else
#define GRAV_NOINLINE
#endif

/* (p0 + p1 + p2 + 2^(n-1)) >> n exactly for any int64 p0..p2 (their sum can pass 64 bits:
 * three products of int32 values reach 3 2^62), 1 <= n <= 30: each p = 2^n hi + lo with
 * 0 <= lo < 2^n, the his summed apart from the los */
static int64_t sum3_shr(int64_t p0, int64_t p1, int64_t p2, int n)
{
    int64_t one = INT64_C(1) << n;
    int64_t h0 = p0 >> n;
    int64_t h1 = p1 >> n;
    int64_t h2 = p2 >> n;
    int64_t lo = (p0 - h0 * one) + (p1 - h1 * one) + (p2 - h2 * one) + (one >> 1); /* < 2^(n+2) */
    return h0 + h1 + h2 + (lo >> n);
}

/* fixmath's div_q(x - y, b, 24) for int32 x, y (the Python's div_q on their difference,
 * |a| < 2^32): |a| 2^24 + |b| / 2 < 2^58 and |b| <= 2^31, div_sat_u64_u32's domain (the
 * same as dynamic_control.c's div_q24_diff, static there) */
static GRAV_NOINLINE int32_t div_q24_diff(int32_t x, int32_t y, int32_t b)
{
    int64_t a = (int64_t)x - y;
    int neg = (a < 0) != (b < 0);
    uint64_t ua = mag_u64(a);
    uint64_t ub = mag_u64(b);
    if (ub == 0u) {
        if (ua == 0u) {
            return 0;
        }
        return neg ? INT32_MIN : INT32_MAX;
    }
    return div_sat_u64_u32((ua << 24) + (ub >> 1), (uint32_t)ub, neg); /* ub <= 2^31 */
}

/* One first-order filter step: y + alpha (raw - y) (Q24); alpha times a difference of two
 * int32 fits int64 */
static GRAV_NOINLINE int32_t filtered(int32_t alpha_q24, int32_t y, int32_t raw)
{
    int64_t step = ((int64_t)alpha_q24 * ((int64_t)raw - y) + R24) >> 24;
    return sat32(y + step);
}

/* Store bias + dp clamped to the limits; 1 if it had to clamp (the Python's _write_pressure;
 * |dp| < 2^52) */
static int32_t write_pressure(int32_t *pressure_kpa_q16, int32_t p_min_q16, int32_t p_max_q16, int32_t p_bias_q16, int64_t dp_q16)
{
    int64_t p = (int64_t)p_bias_q16 + dp_q16;
    if (p > p_max_q16) {
        *pressure_kpa_q16 = p_max_q16;
        return 1;
    }
    if (p < p_min_q16) {
        *pressure_kpa_q16 = p_min_q16;
        return 1;
    }
    *pressure_kpa_q16 = (int32_t)p; /* p_min <= p <= p_max */
    return 0;
}

int32_t chamber_pressures(const int32_t load_q12[3], int32_t pressure_kpa_q16[3], int32_t p_min_q16, int32_t p_max_q16, int32_t p_bias_q16, int32_t a_inv_f_q16, int32_t a_inv_my1_q16, int32_t a_inv_my23_q16, int32_t a_inv_mx_q16)
{
    int64_t common = ((int64_t)a_inv_f_q16 * load_q12[2] + R12) >> 12;
    int64_t bend_y = ((int64_t)a_inv_my23_q16 * load_q12[1] + R12) >> 12;
    int64_t bend_x = ((int64_t)a_inv_mx_q16 * load_q12[0] + R12) >> 12;
    int64_t dp1 = common + (((int64_t)a_inv_my1_q16 * load_q12[1] + R12) >> 12);
    int32_t saturated = write_pressure(&pressure_kpa_q16[0], p_min_q16, p_max_q16, p_bias_q16, dp1);
    saturated |= write_pressure(&pressure_kpa_q16[1], p_min_q16, p_max_q16, p_bias_q16, common + bend_y + bend_x);
    saturated |= write_pressure(&pressure_kpa_q16[2], p_min_q16, p_max_q16, p_bias_q16, common + bend_y - bend_x);
    return saturated;
}

void gravity_state_reset(struct gravity_state *st)
{
    int i;
    st->primed = 0;
    st->tilt_rate_q24[0] = 0;
    st->tilt_rate_q24[1] = 0;
    for (i = 0; i < 3; i++) {
        st->integral_q30[i] = 0;
        st->deriv_q24[i] = 0;
        st->prev_u_q24[i] = 0;
    }
}

/* theta = -(g_plan x g_imu) / |g|^2 + sky_own L (kappa - kappa_bar), x and y, Q24 rad: the
 * cross product's terms reach 2^62 each (exact split), |cx| < 2^40 (its product with 1/|g|^2
 * in 128 bits when it passes int32), |sky_own L dkappa| < 2^63 */
static GRAV_NOINLINE void tilt(const struct gravity_config *cfg, struct gravity_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3], const int32_t g_imu_q24[3], const int32_t g_plan_q24[3])
{
    int64_t gx = g_plan_q24[0];
    int64_t gy = g_plan_q24[1];
    int64_t gz = g_plan_q24[2];
    int64_t cx = sum3_shr(gy * g_imu_q24[2], -(gz * g_imu_q24[1]), 0, 24);
    int64_t cy = sum3_shr(gz * g_imu_q24[0], -(gx * g_imu_q24[2]), 0, 24);
    st->tilt_q24[0] = sat32(-mul_shr(cx, cfg->inv_g2_q30, 30) + (((int64_t)cfg->sky_own_l_q24 * ((int64_t)u_meas_q24[0] - u_ref_q24[0]) + R24) >> 24));
    st->tilt_q24[1] = sat32(-mul_shr(cy, cfg->inv_g2_q30, 30) + (((int64_t)cfg->sky_own_l_q24 * ((int64_t)u_meas_q24[1] - u_ref_q24[1]) + R24) >> 24));
}

/* The measurement's and the tilt's rates, first-order filtered (Q24 per second). */
static GRAV_NOINLINE void filter_rates(const struct gravity_config *cfg, struct gravity_state *st, const int32_t u_meas_q24[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        if (st->primed != 0) {
            int32_t raw = div_q24_diff(u_meas_q24[i], st->prev_u_q24[i], cfg->dt_q24);
            st->deriv_q24[i] = filtered(cfg->deriv_alpha_q24, st->deriv_q24[i], raw);
        }
        st->prev_u_q24[i] = u_meas_q24[i];
    }
    for (i = 0; i < 2; i++) {
        if (st->primed != 0) {
            int32_t raw = div_q24_diff(st->tilt_q24[i], st->prev_tilt_q24[i], cfg->dt_q24);
            st->tilt_rate_q24[i] = filtered(cfg->sky_alpha_q24, st->tilt_rate_q24[i], raw);
        }
        st->prev_tilt_q24[i] = st->tilt_q24[i];
    }
    st->primed = 1;
}

/* K(u_bar) + G g_plan + PID (P, I on the error, D on the measurement) - swing damping ->
 * st->load_q12: the G g terms (Q16 x Q24) reach 2^62 each (exact split), every other
 * product of two int32 values or of one and a difference of two (< 2^63) */
static GRAV_NOINLINE void loads(const struct gravity_config *cfg, struct gravity_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3], const int32_t g_plan_q24[3], const int32_t gmat_q16[9])
{
    int i;
    for (i = 0; i < 3; i++) {
        int64_t stiff = i < 2 ? cfg->ei_q12 : cfg->ea_q12;
        int64_t err = (int64_t)u_ref_q24[i] - u_meas_q24[i];
        int64_t load = (stiff * u_ref_q24[i] + R24) >> 24;
        load += sum3_shr((int64_t)gmat_q16[3 * i] * g_plan_q24[0], (int64_t)gmat_q16[3 * i + 1] * g_plan_q24[1], (int64_t)gmat_q16[3 * i + 2] * g_plan_q24[2], 28);
        load += (cfg->kp_q12[i] * err + R24) >> 24;
        load -= ((int64_t)cfg->kd_q12[i] * st->deriv_q24[i] + R24) >> 24;
        load += ((int64_t)cfg->ki_q12[i] * st->integral_q30[i] + R29) >> 30;
        if (i < 2) {
            load -= ((int64_t)cfg->sky_c_over_l_q12 * st->tilt_rate_q24[i] + R24) >> 24;
        }
        st->load_q12[i] = sat32(load);
    }
}

/* Integral of the error (Q30 strain s), clamped to +-integral_limit (|err dt| < 2^63; -limit
 * in int64: the Python's 2^31 for limit = INT32_MIN saturates to INT32_MAX) */
static GRAV_NOINLINE void integrate_error(const struct gravity_config *cfg, struct gravity_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3])
{
    int i;
    for (i = 0; i < 3; i++) {
        int64_t err = (int64_t)u_ref_q24[i] - u_meas_q24[i];
        int64_t x = st->integral_q30[i] + ((err * cfg->dt_q24 + R18) >> 18);
        int64_t lo = -(int64_t)cfg->integral_limit_q30[i];
        int64_t hi = cfg->integral_limit_q30[i];
        if (x < lo) {
            x = lo;
        } else if (x > hi) {
            x = hi;
        }
        st->integral_q30[i] = sat32(x);
    }
}

void grav_step(const struct gravity_config *cfg, struct gravity_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3], const int32_t g_imu_q24[3], const int32_t g_plan_q24[3], const int32_t gmat_q16[9])
{
    int32_t saturated;
    tilt(cfg, st, u_ref_q24, u_meas_q24, g_imu_q24, g_plan_q24);
    filter_rates(cfg, st, u_meas_q24);
    loads(cfg, st, u_ref_q24, u_meas_q24, g_plan_q24, gmat_q16);
    saturated = chamber_pressures(st->load_q12, st->pressure_kpa_q16, cfg->p_min_q16, cfg->p_max_q16, cfg->p_bias_q16, cfg->a_inv_f_q16, cfg->a_inv_my1_q16, cfg->a_inv_my23_q16, cfg->a_inv_mx_q16);
    if (saturated != 0) {
        if (st->saturated_steps < INT32_MAX) {
            st->saturated_steps++; /* the Python's count passes int32 after 2^31 steps */
        }
        return; /* the integral is frozen in a step where a chamber saturates */
    }
    integrate_error(cfg, st, u_ref_q24, u_meas_q24);
}
