/* The pseudo-random stream of the sanitizer drivers (tests/c/sanitize_*.c): xorshift64 from a
 * fixed seed, so that a test can draw the same values in Python (tests/test_c_kinematics.py,
 * tests/test_c_family_jacobian.py) and compare the driver's checksum with the Python
 * firmware's. Values of every magnitude: 32 uniform bits shifted right by 0..31. */
#ifndef SOFTARM_TEST_STREAM_H
#define SOFTARM_TEST_STREAM_H

#include <stdint.h>

static uint64_t state = UINT64_C(0x2545F4914F6CDD1D);

static uint64_t next_u64(void)
{
    state ^= state << 13;
    state ^= state >> 7;
    state ^= state << 17;
    return state;
}

/* an int32 of any magnitude: 32 uniform bits, then an arithmetic shift right by 0..31 */
static int32_t next_value(void)
{
    int32_t v = (int32_t)(uint32_t)next_u64();
    int shift = (int)(next_u64() % 32u);
    return v >> shift;
}

static void fill(int32_t *v, int n)
{
    int i;
    for (i = 0; i < n; i++) {
        v[i] = next_value();
    }
}

static uint64_t sum_of(const int32_t *v, int n)
{
    uint64_t sum = 0;
    int i;
    for (i = 0; i < n; i++) {
        sum += (uint64_t)v[i];
    }
    return sum;
}

#endif
