/* Every function of firmware/c/gravity_control.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_gravity_control.py, and tests/test_c_fixmath.py,
 * which runs every tests/c/sanitize_*.c): any overflow, shift out of range or bad access
 * aborts with the sanitizer's report. Each round takes a config of int32 values of every
 * magnitude (uniform bits shifted right by 0..31; integral limits other than INT32_MIN, see
 * gravity_control.h) or the default GravityConfig(), a state of such values (saturated_steps
 * halved: it stays below INT32_MAX), runs four consecutive grav_step on it with such inputs,
 * one chamber_pressures of such loads and constants, and a reset. Prints a checksum of all
 * results (modulo 2^64); tests/test_c_gravity_control.py draws the same stream in Python and
 * checks that the Python firmware gives the same sum. The first argument is the number of
 * rounds (default 20000). */
#include <stdio.h>
#include <stdlib.h>

#include "gravity_control.h"
#include "stream.h"

static int32_t next_not_min(void)
{
    int32_t v = next_value();
    return v == INT32_MIN ? v + 1 : v;
}

/* GravityConfig() */
static const struct gravity_config default_config = {
    26058, 115811672, {5212, 5212, 23162334}, {521, 521, 231623}, {782, 782, 3474350},
    4523092, 209510, 12711, 0, 11157371, 16777, {2136746230, 2136746230, 2136746230}, 0,
    524288000, 262144000, 48545, -5711198, 2855599, 4946043,
};

/* every field from the stream, in the struct's (the Python's __slots__) order */
static void random_config(struct gravity_config *c)
{
    c->ei_q12 = next_value();
    c->ea_q12 = next_value();
    fill(c->kp_q12, 3);
    fill(c->kd_q12, 3);
    fill(c->ki_q12, 3);
    c->deriv_alpha_q24 = next_value();
    c->sky_alpha_q24 = next_value();
    c->sky_c_over_l_q12 = next_value();
    c->sky_own_l_q24 = next_value();
    c->inv_g2_q30 = next_value();
    c->dt_q24 = next_value();
    c->integral_limit_q30[0] = next_not_min();
    c->integral_limit_q30[1] = next_not_min();
    c->integral_limit_q30[2] = next_not_min();
    c->p_min_q16 = next_value();
    c->p_max_q16 = next_value();
    c->p_bias_q16 = next_value();
    c->a_inv_f_q16 = next_value();
    c->a_inv_my1_q16 = next_value();
    c->a_inv_my23_q16 = next_value();
    c->a_inv_mx_q16 = next_value();
}

static uint64_t sum_state(const struct gravity_state *st)
{
    return sum_of(st->integral_q30, 3) + sum_of(st->deriv_q24, 3) + sum_of(st->prev_u_q24, 3)
           + sum_of(st->tilt_rate_q24, 2) + sum_of(st->prev_tilt_q24, 2)
           + sum_of(st->tilt_q24, 2) + (uint64_t)st->primed + sum_of(st->pressure_kpa_q16, 3)
           + sum_of(st->load_q12, 3) + (uint64_t)st->saturated_steps;
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 20000L;
    long n;
    int k;
    uint64_t sum = 0;
    struct gravity_config cfg;
    struct gravity_state st;
    int32_t u_ref[3];
    int32_t u_meas[3];
    int32_t g_imu[3];
    int32_t g_plan[3];
    int32_t gmat[9];
    int32_t load[3];
    int32_t consts[7];
    int32_t out3[3];
    for (n = 0; n < rounds; n++) {
        if (next_u64() % 2u == 0u) {
            random_config(&cfg);
        } else {
            cfg = default_config;
        }
        fill(st.integral_q30, 3);
        fill(st.deriv_q24, 3);
        fill(st.prev_u_q24, 3);
        fill(st.tilt_rate_q24, 2);
        fill(st.prev_tilt_q24, 2);
        fill(st.tilt_q24, 2);
        st.primed = next_value();
        fill(st.pressure_kpa_q16, 3);
        fill(st.load_q12, 3);
        st.saturated_steps = next_value() >> 1;
        for (k = 0; k < 4; k++) {
            fill(u_ref, 3);
            fill(u_meas, 3);
            fill(g_imu, 3);
            fill(g_plan, 3);
            fill(gmat, 9);
            grav_step(&cfg, &st, u_ref, u_meas, g_imu, g_plan, gmat);
            sum += sum_state(&st);
        }
        fill(load, 3);
        fill(consts, 7);
        sum += (uint64_t)chamber_pressures(load, out3, consts[0], consts[1], consts[2], consts[3], consts[4], consts[5], consts[6]);
        sum += sum_of(out3, 3);
        gravity_state_reset(&st);
        sum += sum_state(&st);
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
