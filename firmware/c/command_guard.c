/* Two-frame confirmation and plausibility of the host's commands: see command_guard.h and
 * firmware/command_guard.py (the reference). */
#include "command_guard.h"

#include "fixmath.h"

#define LOW32 UINT64_C(0xFFFFFFFF)

int32_t confirm_raw(const int32_t *raw, int32_t first, int32_t n, int32_t *state)
{
    int32_t i;
    int32_t same = state[n] != 0;
    int32_t pending;
    for (i = 0; i < n && same; i++) {
        if (raw[first + i] != state[i]) {
            same = 0;
        }
    }
    if (same) {
        state[2 * n + 1] = 0; /* the adopted values again: a pending value is dropped */
        return 0;
    }
    pending = state[2 * n + 1] != 0;
    for (i = 0; i < n && pending; i++) {
        if (raw[first + i] != state[n + 1 + i]) {
            pending = 0;
        }
    }
    if (pending) {
        return 1; /* the pending values seen again: confirmed */
    }
    for (i = 0; i < n; i++) {
        state[n + 1 + i] = raw[first + i];
    }
    state[2 * n + 1] = 1;
    return 0;
}

int32_t matches_adopted(const int32_t *raw, int32_t first, int32_t n, const int32_t *state)
{
    int32_t i;
    if (state[n] == 0) {
        return 0;
    }
    for (i = 0; i < n; i++) {
        if (raw[first + i] != state[i]) {
            return 0;
        }
    }
    return 1;
}

void adopt_pending(int32_t *state, int32_t n)
{
    int32_t i;
    for (i = 0; i < n; i++) {
        state[i] = state[n + 1 + i];
    }
    state[n] = 1;
    state[2 * n + 1] = 0;
}

void drop_pending(int32_t *state, int32_t n) { state[2 * n + 1] = 0; }

/* a b of two uint64 as hi:lo (schoolbook on 32-bit halves) */
static void mul_u128(uint64_t a, uint64_t b, uint64_t *hi, uint64_t *lo)
{
    uint64_t a0 = a & LOW32;
    uint64_t a1 = a >> 32;
    uint64_t b0 = b & LOW32;
    uint64_t b1 = b >> 32;
    uint64_t p00 = a0 * b0;
    uint64_t p01 = a0 * b1;
    uint64_t p10 = a1 * b0;
    uint64_t mid = (p00 >> 32) + (p01 & LOW32) + (p10 & LOW32);
    *lo = (mid << 32) | (p00 & LOW32);
    *hi = a1 * b1 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
}

/* floor(sqrt(hi:lo)) for hi:lo < 2^66 (the Python's isqrt_u64 is exact for any int): below
 * 2^64 isqrt_u64 itself, above it the root (2^32 .. 2^33) bit by bit, exact squares in
 * 128 bits */
static uint64_t isqrt_u128(uint64_t hi, uint64_t lo)
{
    uint64_t root = 0u;
    int bit;
    if (hi == 0u) {
        return isqrt_u64(lo);
    }
    for (bit = 33; bit >= 0; bit--) {
        uint64_t c = root | (UINT64_C(1) << bit);
        uint64_t c_hi;
        uint64_t c_lo;
        mul_u128(c, c, &c_hi, &c_lo);
        if (c_hi < hi || (c_hi == hi && c_lo <= lo)) {
            root = c;
        }
    }
    return root;
}

/* |a - b|^2 of two int32 vectors as hi:lo: each square < 2^64, their sum < 3 2^64 */
static void dist3_squared(const int32_t a[3], const int32_t b[3], uint64_t *hi, uint64_t *lo)
{
    int i;
    *hi = 0u;
    *lo = 0u;
    for (i = 0; i < 3; i++) {
        int64_t d = (int64_t)a[i] - b[i];
        uint64_t m = d < 0 ? (uint64_t)0 - (uint64_t)d : (uint64_t)d; /* < 2^32 */
        uint64_t sq = m * m;
        *lo += sq;
        if (*lo < sq) {
            (*hi)++;
        }
    }
}

int64_t dist3_q24(const int32_t a[3], const int32_t b[3])
{
    uint64_t hi;
    uint64_t lo;
    dist3_squared(a, b, &hi, &lo);
    return (int64_t)isqrt_u128(hi, lo); /* < 2^33 */
}

int32_t target_plausible_q24(const int32_t target[3], int64_t reach_q24, const int32_t previous[3], int32_t had, int64_t step_max_q24)
{
    /* each square <= 2^62, the sum < 3 2^62 < 2^64 */
    uint64_t norm2 = (uint64_t)((int64_t)target[0] * target[0])
                     + (uint64_t)((int64_t)target[1] * target[1])
                     + (uint64_t)((int64_t)target[2] * target[2]);
    if ((int64_t)isqrt_u64(norm2) > reach_q24) {
        return 0;
    }
    if (had != 0 && dist3_q24(target, previous) > step_max_q24) {
        return 0;
    }
    return 1;
}
