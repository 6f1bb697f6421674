/* Every function of firmware/c/gravity_load.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_gravity_load.py, and tests/test_c_fixmath.py,
 * which runs every tests/c/sanitize_*.c): any overflow, shift out of range or bad access
 * aborts with the sanitizer's report. Each round: one arc_functions_q30 on its domain
 * (0 <= theta < 2^27), one tip_geometry of any int32 tip, and one gravity_feedforward of an
 * arm of 1..64 modules (any index) with mass, length, every tip, the own strain and the base
 * gravity int32 values of every magnitude (uniform bits shifted right by 0..31). Prints a
 * checksum of the results (modulo 2^64: the return codes, and where they are GRAV_LOAD_OK the
 * tip's rotation and centroid, the outputs h, g_plan and G); tests/test_c_gravity_load.py draws the same stream in Python and
 * checks that the Python firmware gives the same sum. The first argument is the number of
 * rounds (default 2000). */
#include <stdio.h>
#include <stdlib.h>

#include "gravity_load.h"
#include "stream.h"

static uint64_t sum_arc(const struct gravity_load_state *st)
{
    return sum_of(st->arc_q30, 6) + sum_of(st->sc_q30, 2);
}

static uint64_t sum_i64(const int64_t *v, int n)
{
    uint64_t sum = 0;
    int i;
    for (i = 0; i < n; i++) {
        sum += (uint64_t)v[i];
    }
    return sum;
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 2000L;
    long n;
    uint64_t sum = 0;
    struct gravity_load_config cfg;
    struct gravity_load_state st;
    int32_t tips[3 * GRAV_LOAD_MAX_MODULES];
    int32_t u[3];
    int32_t g0[3];
    int32_t rc;
    for (n = 0; n < rounds; n++) {
        arc_functions_q30((int32_t)(next_u64() % (UINT64_C(1) << 27)), &st);
        sum += sum_arc(&st);
        fill(tips, 3);
        rc = tip_geometry(tips, 0, &st);
        sum += rc == GRAV_LOAD_OK ? sum_arc(&st) + sum_i64(st.rot_q30, 9) + sum_i64(st.cen_q24, 3) : (uint64_t)rc;
        cfg.modules = (int32_t)(1u + next_u64() % 64u);
        cfg.index = (int32_t)(1u + next_u64() % (uint64_t)cfg.modules);
        cfg.mass_q24 = next_value();
        cfg.length_q24 = next_value();
        fill(tips, 3 * cfg.modules);
        fill(u, 3);
        fill(g0, 3);
        rc = gravity_feedforward(&cfg, &st, tips, u, g0);
        sum += (uint64_t)rc;
        if (rc == GRAV_LOAD_OK) {
            sum += sum_of(st.h_q24, 3) + sum_of(st.g_plan_q24, 3) + sum_of(st.gmat_q16, 9);
        }
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
