/* Every function of firmware/c/command_guard.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_command_guard.py, and tests/test_c_fixmath.py,
 * which runs every tests/c/sanitize_*.c): any overflow, shift out of range or bad access
 * aborts with the sanitizer's report. Each round feeds a frame of n = 0..8 values at
 * raw[first ..] (first 0..2; three values in four from {-1, 0, 1}, so that frames repeat and
 * confirm, the others of every magnitude) to the persistent guard state of that n, adopts or
 * drops what it confirms, then takes dist3_q24 and target_plausible_q24 of int32 vectors of
 * every magnitude with int64 bounds of every magnitude and sign. Prints a checksum of all
 * results (modulo 2^64); tests/test_c_command_guard.py draws the same stream in Python and
 * checks that the Python firmware gives the same sum. The first argument is the number of
 * rounds (default 100000). */
#include <stdio.h>
#include <stdlib.h>

#include "command_guard.h"
#include "stream.h"

#define MAX_VALUES 8

/* an int64 of every magnitude and either sign */
static int64_t next_i64(void)
{
    uint64_t v = next_u64();
    v >>= 1u + next_u64() % 63u;
    return (next_u64() & 1u) != 0u ? -(int64_t)v : (int64_t)v;
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 100000L;
    long k;
    uint64_t sum = 0;
    int32_t states[MAX_VALUES + 1][GUARD_STATE_LEN(MAX_VALUES)] = {{0}};
    int32_t raw[MAX_VALUES + 3] = {0};
    int32_t a[3];
    int32_t b[3];
    for (k = 0; k < rounds; k++) {
        int32_t n = (int32_t)(next_u64() % (MAX_VALUES + 1u));
        int32_t first = (int32_t)(next_u64() % 3u);
        int32_t *st = states[n];
        int32_t ret;
        int32_t i;
        int64_t reach;
        int32_t had;
        int64_t step;
        for (i = 0; i < first + n; i++) {
            if (next_u64() % 4u != 0u) {
                raw[i] = (int32_t)(next_u64() % 3u) - 1;
            } else {
                raw[i] = next_value();
            }
        }
        sum += (uint64_t)matches_adopted(raw, first, n, st);
        ret = confirm_raw(raw, first, n, st);
        sum += (uint64_t)ret;
        if (ret != 0) {
            if (next_u64() % 2u != 0u) {
                adopt_pending(st, n);
            } else {
                drop_pending(st, n);
            }
        } else if (next_u64() % 16u == 0u) {
            drop_pending(st, n);
        }
        sum += sum_of(st, GUARD_STATE_LEN(n));
        fill(a, 3);
        fill(b, 3);
        sum += (uint64_t)dist3_q24(a, b);
        reach = next_i64();
        had = next_value();
        step = next_i64();
        sum += (uint64_t)target_plausible_q24(a, reach, b, had, step);
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
