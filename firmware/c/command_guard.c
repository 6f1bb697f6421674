/* Two-frame confirmation and plausibility of the host's commands: see command_guard.h and
 * firmware/command_guard.py (the reference). */
#include "command_guard.h"

#include "fixmath.h"
#include "wide.h"

#if defined(__GNUC__)
#define GUARD_NOINLINE __attribute__((noinline))
#else
#define GUARD_NOINLINE
#endif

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

/* dist3_q24 for differences beyond int32: each has 33 bits, the sum of squares up to 3 2^64,
 * exact in 128 bits, its root < 2^33 (the Python's isqrt_u64 is exact for any int); a frame
 * of its own */
static GUARD_NOINLINE int64_t dist3_wide(int64_t dx, int64_t dy, int64_t dz)
{
    return (int64_t)isqrt_wide(sum_sq3(dx, dy, dz));
}

int64_t dist3_q24(const int32_t a[3], const int32_t b[3])
{
    int64_t dx = (int64_t)a[0] - b[0];
    int64_t dy = (int64_t)a[1] - b[1];
    int64_t dz = (int64_t)a[2] - b[2];
    if (fits_bits(dx, 31) && fits_bits(dy, 31) && fits_bits(dz, 31)) {
        /* each square < 2^62, the sum < 3 2^62 < 2^64 */
        return (int64_t)isqrt_u64((uint64_t)mul_i32((int32_t)dx, (int32_t)dx)
                                  + (uint64_t)mul_i32((int32_t)dy, (int32_t)dy)
                                  + (uint64_t)mul_i32((int32_t)dz, (int32_t)dz));
    }
    return dist3_wide(dx, dy, dz);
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
