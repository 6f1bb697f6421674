/* Every primitive of firmware/c/fixmath.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_fixmath.py): any overflow, shift out of range
 * or bad access aborts with the sanitizer's report. Prints a checksum of all results. */
#include <stdio.h>

#include "fixmath.h"
#include "stream.h"

static int32_t next_i32(void) { return (int32_t)(uint32_t)next_u64(); }

static int64_t next_i62(void) { return (int64_t)(next_u64() >> 2) - (INT64_C(1) << 61); }

int main(void)
{
    uint64_t sum = 0;
    int32_t s;
    int32_t c;
    long k;
    for (k = 0; k < 200000; k++) {
        int32_t a = next_i32();
        int32_t b = next_i32();
        int n = (int)(next_u64() % 31u) + 1;
        int64_t w = next_i62();
        int64_t v = next_i62();
        sum += (uint64_t)sat32(w) + (uint64_t)add_sat(a, b) + (uint64_t)sub_sat(a, b);
        sum += (uint64_t)neg_sat(a) + (uint64_t)abs_sat(b) + (uint64_t)clamp(a, -5, 5);
        sum += (uint64_t)shr_round(w, n) + (uint64_t)shr_round_sat(w, n);
        sum += (uint64_t)shl_sat(a, n) + (uint64_t)mul_q(a, b, n) + (uint64_t)q24_mul(a, b);
        sum += (uint64_t)q30_mul(a, b) + (uint64_t)div_q(a, b, n) + (uint64_t)q24_div(a, b);
        sum += (uint64_t)div_wide_q(w, v, n) + isqrt_u64(next_u64());
        sum += (uint64_t)q24_sqrt(a) + (uint64_t)q30_sqrt(b);
        q24_sin_cos_q30(a, &s, &c);
        sum += (uint64_t)s + (uint64_t)c + (uint64_t)q24_sin_q30(b) + (uint64_t)q24_cos_q30(b);
        sum += (uint64_t)atan2_q29(w, v) + (uint64_t)atan2_q24(a, b);
        sum += (uint64_t)q30_hypot(a, b) + (uint64_t)wrap_angle_q24(a);
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
