/* Fixed-point primitives of the module firmware: the C99 twin of firmware/fixmath.py.
 *
 * Flat functions, one job each, the number format in the name, no hidden state (reentrant:
 * safe from any task or interrupt). Values are int32_t; products and shifted dividends use
 * int64_t intermediates; every result saturates to int32 (nothing wraps). Right shifts of
 * negative numbers are arithmetic (GCC and Clang; C23 defines it). Bit-exact with the Python
 * on the whole int32 domain (tests/test_c_fixmath.py).
 */
#ifndef SOFTARM_FIXMATH_H
#define SOFTARM_FIXMATH_H

#include <stdint.h>

#define Q24_ONE (INT32_C(1) << 24)
#define Q30_ONE (INT32_C(1) << 30)
#define PI_Q29 INT32_C(1686629713)      /* pi * 2^29 */
#define HALF_PI_Q29 INT32_C(843314857)
#define PI_Q24 INT32_C(52707179)        /* pi * 2^24 */
#define HALF_PI_Q40 INT64_C(1727108826179)

int32_t sat32(int64_t x);
int64_t mul_i32_halves(int32_t a, int32_t b);
int64_t mul_i32(int32_t a, int32_t b);
int32_t add_sat(int32_t a, int32_t b);
int32_t sub_sat(int32_t a, int32_t b);
int32_t neg_sat(int32_t a);
int32_t abs_sat(int32_t a);
int32_t clamp(int32_t x, int32_t lo, int32_t hi);
int64_t shr_round(int64_t x, int n);
int32_t shr_round_sat(int64_t x, int n);
int32_t shl_sat(int32_t x, int n);
int32_t mul_q(int32_t a, int32_t b, int n);
int32_t q24_mul(int32_t a, int32_t b);
int32_t q30_mul(int32_t a, int32_t b);
uint32_t div_u64_u32_steps(uint64_t num, uint32_t den);
uint32_t div_u64_u32_long(uint64_t num, uint32_t den);
int32_t div_sat_u64_u32(uint64_t num, uint32_t den, int neg);
int32_t div_q(int32_t a, int32_t b, int n);
int32_t div_wide_q(int64_t num, int64_t den, int n);
int32_t q24_div(int32_t a, int32_t b);
uint64_t isqrt_u64(uint64_t x);
int32_t q24_sqrt(int32_t x);
int32_t q30_sqrt(int32_t x);
int32_t q24_sin_q30(int32_t angle_q24);
int32_t q24_cos_q30(int32_t angle_q24);
void q24_sin_cos_q30(int32_t angle_q24, int32_t *sin_q30, int32_t *cos_q30);
int32_t atan2_q29(int64_t y, int64_t x);
int32_t atan2_q24(int64_t y, int64_t x);
int32_t q30_hypot(int32_t x, int32_t y);
int32_t wrap_angle_q24(int32_t angle_q24);

#endif
