/* The centralized baseline controller (hil_sim/c/central_controller.c) on a pseudo-random
 * stream, for a build under -fsanitize=address,undefined (tests/test_central_controller.py,
 * and tests/test_c_fixmath.py, which runs every tests/c/sanitize_*.c): every config, state
 * and input field an int32 of any magnitude (uniform bits shifted right by 0..31), the module
 * count mostly in 1..CENTRAL_N_MAX and sometimes any int32, so that the wide paths, the
 * saturations and the refusal all run; any overflow, shift out of range or bad access aborts
 * with the sanitizer's report. Prints a checksum of the results (modulo 2^64). The first
 * argument is the number of rounds (default 300). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../../hil_sim/c/central_controller.h"
#include "stream.h"

static struct central_kinematic_config kcfg;
static struct central_kinematic_state kst;
static struct central_dynamic_config dcfg;
static struct central_dynamic_state dst;
static int32_t q_cmd[3 * CENTRAL_N_MAX];
static int32_t u_meas[3 * CENTRAL_N_MAX];
static int32_t g_base[3 * CENTRAL_N_MAX];

static int32_t module_count(void)
{
    uint64_t u = next_u64();
    if (u % 16u == 0u) {
        return next_value(); /* mostly refused */
    }
    return (int32_t)(1u + (uint32_t)((u >> 8) % CENTRAL_N_MAX));
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 300L;
    long n;
    uint64_t sum = 0;
    for (n = 0; n < rounds; n++) {
        int32_t i;
        fill(&kcfg.dt_q24, 1);
        fill(&kcfg.gain_q24, 1);
        fill(&kcfg.lam_sq_q30, 1);
        fill(kcfg.rate_max_q24, 3);
        fill(&kcfg.k_max_q24, 1);
        fill(&kcfg.s_min_q24, 1);
        fill(&kcfg.s_max_q24, 1);
        kcfg.modules = module_count();
        fill(kst.q, 3 * CENTRAL_N_MAX);
        fill(kst.target, 3);
        sum += (uint64_t)(int64_t)central_kinematic_step(&kcfg, &kst);
        sum += sum_of(kst.q, 3 * CENTRAL_N_MAX) + sum_of(kst.tip, 3) + sum_of(kst.err, 3);
        sum += sum_of(kst.q_dot, 3 * CENTRAL_N_MAX);
        sum += (uint64_t)kst.y[0] + (uint64_t)kst.y[1] + (uint64_t)kst.y[2];
        sum += (uint64_t)(int64_t)(kst.frozen + kst.saturated);
        sum += (uint64_t)(int64_t)central_forward(&kcfg, &kst);
        sum += sum_of(&kst.jac[0][0], 9 * CENTRAL_N_MAX);
        dcfg.modules = module_count();
        for (i = 0; i < CENTRAL_N_MAX; i++) {
            struct dynamic_config *c = &dcfg.module[i];
            fill((int32_t *)c, (int)(sizeof(*c) / sizeof(int32_t)));
            if (c->integral_limit_q30[0] < 0 || c->integral_limit_q30[1] < 0
                || c->integral_limit_q30[2] < 0) {
                memset(c->integral_limit_q30, 0, sizeof(c->integral_limit_q30));
            }
        }
        fill(q_cmd, 3 * CENTRAL_N_MAX);
        fill(u_meas, 3 * CENTRAL_N_MAX);
        fill(g_base, 3 * CENTRAL_N_MAX);
        sum += (uint64_t)(int64_t)central_dynamic_step(&dcfg, &dst, q_cmd, u_meas, g_base);
        sum += sum_of(dst.u_ref_q24, 3 * CENTRAL_N_MAX);
        for (i = 0; i < CENTRAL_N_MAX; i++) {
            sum += sum_of(dst.module[i].pressure_kpa_q16, 3) + sum_of(dst.module[i].integral_q30, 3);
        }
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
