/* Exact integer arithmetic beyond 64 bits, for the few places where the Python firmware's
 * unbounded ints pass int64 and C99 has no wider type: 128-bit values as two 64-bit halves
 * (two's complement; unsigned where the name says u). Shared by cc_kinematics.c, agent.c,
 * dynamic_control.c and command_guard.c, each of which says where it needs them; inside the
 * configuration box the callers' int64 fast paths take almost every call.
 *
 * No Python twin: each function equals Python's int arithmetic on its stated domain
 * (tests/test_c_wide.py); none allocates, none has a float. */
#ifndef SOFTARM_WIDE_H
#define SOFTARM_WIDE_H

#include <stdint.h>

struct wide {
    uint64_t hi;
    uint64_t lo;
};
typedef struct wide wide_t;

uint64_t mag_u64(int64_t v);
int64_t i64_of_bits(uint64_t u);
int fits_bits(int64_t v, int bits);
int wide_is_neg(wide_t x);
wide_t wide_neg(wide_t x);
wide_t wide_add(wide_t x, wide_t y);
wide_t wide_mul_u64(uint64_t ua, uint64_t ub);
wide_t wide_mul(int64_t a, int64_t b);
int uwide_le(wide_t x, wide_t y);
int64_t wide_shr_round(wide_t x, int n);
int64_t mul_shr(int64_t a, int64_t b, int n);
wide_t sum_sq3(int64_t x, int64_t y, int64_t z);
uint64_t isqrt_wide(wide_t x);
int32_t signed_sat(uint64_t q, int neg);
int32_t div_q_i64(int64_t a, int64_t b, int n);

#endif
