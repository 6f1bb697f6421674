/* Every function of firmware/c/dynamic_control.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_dynamic_control.py, and tests/test_c_fixmath.py,
 * which runs every tests/c/sanitize_*.c): any overflow, shift out of range or bad access
 * aborts with the sanitizer's report. Each round takes a config of int32 values of every
 * magnitude (uniform bits shifted right by 0..31; integral limits other than INT32_MIN, see
 * dynamic_control.h) or the default config of module 1 of 3, a state of such values
 * (saturated_steps halved: it stays below INT32_MAX), runs four consecutive dyn_step on
 * it, one cc_strain_q24 and a reset. Prints a checksum of all results (modulo 2^64);
 * tests/test_c_dynamic_control.py draws the same stream in Python and checks that the Python
 * firmware gives the same sum. The first argument is the number of rounds (default 20000). */
#include <stdio.h>
#include <stdlib.h>

#include "dynamic_control.h"
#include "stream.h"

static int32_t next_not_min(void)
{
    int32_t v = next_value();
    return v == INT32_MIN ? v + 1 : v;
}

/* DynamicConfig(modules=3, index=1) */
static const struct dynamic_config default_config = {
    81840078, 3439329, 26058, 115811672, {5212, 5212, 23162334}, {756, 756, 231623},
    {1303, 1303, 5790584}, 2, 16777, 4523092, {2136746230, 2136746230, 94939622}, 8696684,
    5348461, 0, 524288000, 262144000, 48545, -5711198, 2855599, 4946043,
};

/* every field from the stream, in the struct's (the Python's __slots__) order */
static void random_config(struct dynamic_config *c)
{
    c->inv_length_q24 = next_value();
    c->length_q24 = next_value();
    c->ei_q12 = next_value();
    c->ea_q12 = next_value();
    fill(c->kp_q12, 3);
    fill(c->kd_q12, 3);
    fill(c->gamma_ki_q8, 3);
    c->gamma = next_value();
    c->dt_q24 = next_value();
    c->deriv_alpha_q24 = next_value();
    c->integral_limit_q30[0] = next_not_min();
    c->integral_limit_q30[1] = next_not_min();
    c->integral_limit_q30[2] = next_not_min();
    c->mgs_6l_q24 = next_value();
    c->mg_half_q24 = next_value();
    c->p_min_q16 = next_value();
    c->p_max_q16 = next_value();
    c->p_bias_q16 = next_value();
    c->a_inv_f_q16 = next_value();
    c->a_inv_my1_q16 = next_value();
    c->a_inv_my23_q16 = next_value();
    c->a_inv_mx_q16 = next_value();
}

static uint64_t sum_state(const struct dynamic_state *st)
{
    return sum_of(st->integral_q30, 3) + sum_of(st->deriv_q24, 3) + sum_of(st->prev_u_q24, 3)
           + (uint64_t)st->primed + sum_of(st->pressure_kpa_q16, 3) + sum_of(st->load_q12, 3)
           + (uint64_t)st->saturated_steps;
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 20000L;
    long n;
    int k;
    uint64_t sum = 0;
    struct dynamic_config cfg;
    struct dynamic_state st;
    int32_t u_ref[3];
    int32_t u_meas[3];
    int32_t g[3];
    int32_t args[4];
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
        st.primed = next_value();
        fill(st.pressure_kpa_q16, 3);
        fill(st.load_q12, 3);
        st.saturated_steps = next_value() >> 1;
        for (k = 0; k < 4; k++) {
            fill(u_ref, 3);
            fill(u_meas, 3);
            fill(g, 3);
            dyn_step(&cfg, &st, u_ref, u_meas, g);
            sum += sum_state(&st);
        }
        fill(args, 4);
        cc_strain_q24(args[0], args[1], args[2], args[3], out3);
        sum += sum_of(out3, 3);
        dynamic_state_reset(&st);
        sum += sum_of(st.integral_q30, 3) + sum_of(st.deriv_q24, 3) + sum_of(st.prev_u_q24, 3)
               + (uint64_t)st.primed;
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
