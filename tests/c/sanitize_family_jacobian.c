/* Every function of firmware/c/family_jacobian.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_family_jacobian.py, and tests/test_c_fixmath.py,
 * which runs every tests/c/sanitize_*.c): any overflow, shift out of range or bad access
 * aborts with the sanitizer's report. The values span every magnitude (uniform bits shifted
 * right by 0..31); arms of -2..64 modules (none for modules < 1), any alternating flag.
 * k and phi skip INT32_MIN (there the Python's mirrored member leaves int32, see
 * family_jacobian.h). Prints a checksum of all results (modulo 2^64);
 * tests/test_c_family_jacobian.py draws the same stream in Python and checks that the Python
 * firmware gives the same sum. The first argument is the number of rounds (default 10000). */
#include <stdio.h>
#include <stdlib.h>

#include "family_jacobian.h"
#include "stream.h"

static int32_t next_not_min(void)
{
    int32_t v = next_value();
    return v == INT32_MIN ? v + 1 : v;
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 10000L;
    long n;
    uint64_t sum = 0;
    int32_t p_ref[3 * FAMILY_N_MAX];
    int32_t damp3[3];
    int32_t in3[3];
    int32_t out3[3];
    int32_t out9[9];
    int32_t tip3[3];
    struct family_scratch family;
    struct formation_scratch formation;
    for (n = 0; n < rounds; n++) {
        int32_t k = next_not_min();
        int32_t phi = next_not_min();
        int32_t s = next_value();
        int32_t modules = (int32_t)(next_u64() % 67u) - 2;
        int32_t alternating = next_value();
        int32_t j;
        family_jacobian_q24(k, phi, s, modules, alternating, &family, out9, tip3);
        sum += sum_of(out9, 9) + sum_of(tip3, 3);
        fill(p_ref, 3 * FAMILY_N_MAX);
        j = (int32_t)(next_u64() % FAMILY_N_MAX);
        sum += (uint64_t)branch_hint_q24(p_ref, j, in3, out3);
        sum += sum_of(in3, 3) + sum_of(out3, 3);
        fill(damp3, 3);
        modules = (int32_t)(next_u64() % 18u) - 1;
        if (next_u64() % 8u == 0) {
            modules = FAMILY_N_MAX;
        }
        formation_family_jacobian_q24(k, phi, s, modules, p_ref, damp3, &formation, out9, tip3);
        sum += sum_of(out9, 9) + sum_of(tip3, 3);
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
