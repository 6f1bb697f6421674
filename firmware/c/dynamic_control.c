/* Decentralized dynamic controller of one module: see dynamic_control.h and
 * firmware/dynamic_control.py (the reference, with the derivation). */
#include "dynamic_control.h"

#include "fixmath.h"
#include "gravity_control.h"
#include "wide.h"

#define R18 INT64_C(131072)
#define R24 INT64_C(8388608)
#define R26 INT64_C(33554432)
#define R30 INT64_C(536870912)
#define R36 INT64_C(34359738368)

#if defined(__GNUC__)
#define DYN_NOINLINE __attribute__((noinline))
#else
#define DYN_NOINLINE
#endif

/* --- exact wide arithmetic ---------------------------------------------------------------
 * The Python's ints are unbounded. Every intermediate of dyn_step fits int64 for any int32
 * input (the bounds are at each use) but the reference arc s_ref = L (1 + eps_ref), up to
 * 2^39, whose square and the weight terms built on it pass 64 bits for lengths and strains
 * far outside a module (|s_ref| beyond 2^31, 128 m). Those products are formed in 128 bits
 * with wide.h's helpers (C99 has no wider type), so the result is the Python's; a module's
 * s_ref (about 2^22) takes the int64 fast path. */
/* fixmath's div_q(x - y, b, 24) for int32 x, y (the Python's div_q takes any int, here a
 * difference |a| < 2^32): |a| 2^24 + |b| / 2 < 2^58 and |b| <= 2^31, fixmath's
 * div_sat_u64_u32's domain; a frame of its own (the difference formed in it), so that
 * filter_derivative's loop is not under the division */
static DYN_NOINLINE int32_t div_q24_diff(int32_t x, int32_t y, int32_t b)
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

/* --- the controller --------------------------------------------------------------------- */

void cc_strain_q24(int32_t k, int32_t phi, int32_t s, int32_t inv_length_q24, int32_t out3[3])
{
    int32_t sin_q30;
    int32_t cos_q30;
    q24_sin_cos_q30(phi, &sin_q30, &cos_q30); /* = q24_sin_q30, q24_cos_q30 (one reduction) */
    out3[0] = sat32((mul_i32(k, cos_q30) + R30) >> 30);
    out3[1] = sat32((mul_i32(k, sin_q30) + R30) >> 30);
    out3[2] = sat32(((mul_i32(s, inv_length_q24) + R24) >> 24) - Q24_ONE);
}

void dynamic_state_reset(struct dynamic_state *st)
{
    int i;
    for (i = 0; i < DYN_AXES; i++) {
        st->integral_q30[i] = 0;
        st->deriv_q24[i] = 0;
        st->prev_u_q24[i] = 0;
    }
    st->primed = 0;
}

/* dyn_step's sections, one leaf frame each (their int64 values are many and the M0+ spills
 * them; one frame holding them all sat under every call of the step) */

/* One axis of the filtered derivative: deriv + alpha (raw_rate - deriv) (Q24 per second);
 * alpha times a difference of two int32 fits int64 (< 2^63 - 2^31), formed as the
 * difference of the two int32 products (mul_i32: no 64-bit multiply on the M0+). A leaf, so
 * that its int64 values are not in filter_derivative's frame under the division. */
static DYN_NOINLINE int32_t filtered_rate(const struct dynamic_config *cfg, int32_t deriv_q24, int32_t raw_rate)
{
    int64_t step = (mul_i32(cfg->deriv_alpha_q24, raw_rate) - mul_i32(cfg->deriv_alpha_q24, deriv_q24)
                    + R24) >> 24;
    return sat32(deriv_q24 + step);
}

/* Derivative of the measurement, first-order filtered (Q24 per second). */
static DYN_NOINLINE void filter_derivative(const struct dynamic_config *cfg, struct dynamic_state *st, const int32_t u_meas_q24[3])
{
    int i;
    for (i = 0; i < DYN_AXES; i++) {
        if (st->primed != 0) {
            int32_t raw_rate = div_q24_diff(u_meas_q24[i], st->prev_u_q24[i], cfg->dt_q24);
            st->deriv_q24[i] = filtered_rate(cfg, st->deriv_q24[i], raw_rate);
        }
        st->prev_u_q24[i] = u_meas_q24[i];
    }
    st->primed = 1;
}

/* Feed-forward K(q_bar) + G(q_bar) (Q12 N m, N m, N) -> load3, unsaturated as in the Python:
 * |s_ref| < 2^39, s2 < 2^53, |g_coef| < 2^60, each weight term < 2^55. */
static DYN_NOINLINE void feed_forward(const struct dynamic_config *cfg, const int32_t u_ref_q24[3], const int32_t g_base_q24[3], int64_t load3[3])
{
    int64_t s_ref = cfg->length_q24 + ((mul_i32(cfg->length_q24, u_ref_q24[2]) + R24) >> 24); /* Q24 m */
    int64_t s2 = mul_shr(s_ref, s_ref, 24);              /* Q24 m^2 */
    int64_t g_coef = mul_shr(cfg->mgs_6l_q24, s2, 24);   /* Q24 kg m */
    load3[0] = ((mul_i32(cfg->ei_q12, u_ref_q24[0]) + R24) >> 24) + mul_shr(g_coef, g_base_q24[1], 36);
    load3[1] = ((mul_i32(cfg->ei_q12, u_ref_q24[1]) + R24) >> 24) - mul_shr(g_coef, g_base_q24[0], 36);
    load3[2] = ((mul_i32(cfg->ea_q12, u_ref_q24[2]) + R24) >> 24) - ((mul_i32(cfg->mg_half_q24, g_base_q24[2]) + R36) >> 36);
}

/* PID per axis on top of the feed-forward load3 -> st->load_q12: P and I on the error, D on
 * the measurement (|K_P err| < 2^63 - 2^31, as K_P u_ref - K_P u_meas: int32 products). */
static DYN_NOINLINE void pid_loads(const struct dynamic_config *cfg, struct dynamic_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3], const int64_t load3[3])
{
    int i;
    for (i = 0; i < DYN_AXES; i++) {
        int64_t p_term = (mul_i32(cfg->kp_q12[i], u_ref_q24[i]) - mul_i32(cfg->kp_q12[i], u_meas_q24[i])
                          + R24) >> 24;
        int64_t d_term = (mul_i32(cfg->kd_q12[i], st->deriv_q24[i]) + R24) >> 24;
        int64_t i_term = (mul_i32(cfg->gamma_ki_q8[i], st->integral_q30[i]) + R26) >> 26;
        st->load_q12[i] = sat32(load3[i] + p_term - d_term + i_term);
    }
}

/* Integral of the error (Q30 strain s), clamped to +-integral_limit (|err dt| < 2^63 - 2^31;
 * -limit in int64: the Python's 2^31 for limit = INT32_MIN saturates to INT32_MAX). */
static DYN_NOINLINE void integrate_error(const struct dynamic_config *cfg, struct dynamic_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3])
{
    int i;
    for (i = 0; i < DYN_AXES; i++) {
        int64_t x = st->integral_q30[i] + ((mul_i32(u_ref_q24[i], cfg->dt_q24) - mul_i32(u_meas_q24[i], cfg->dt_q24)
                                            + R18) >> 18);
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

void dyn_step(const struct dynamic_config *cfg, struct dynamic_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3], const int32_t g_base_q24[3])
{
    int64_t load[DYN_AXES];
    int32_t saturated;
    filter_derivative(cfg, st, u_meas_q24);
    feed_forward(cfg, u_ref_q24, g_base_q24, load);
    pid_loads(cfg, st, u_ref_q24, u_meas_q24, load);
    saturated = chamber_pressures(st->load_q12, st->pressure_kpa_q16, cfg->p_min_q16, cfg->p_max_q16, cfg->p_bias_q16, cfg->a_inv_f_q16, cfg->a_inv_my1_q16, cfg->a_inv_my23_q16, cfg->a_inv_mx_q16);
    if (saturated != 0 && st->saturated_steps < INT32_MAX) {
        st->saturated_steps++; /* the Python's count passes int32 after 2^31 steps */
    }
    /* the integral is frozen while any chamber saturates (conditional anti-windup) */
    if (cfg->gamma > 0 && saturated == 0) {
        integrate_error(cfg, st, u_ref_q24, u_meas_q24);
    }
}
