/* The simulated nodes' clocks: see node_clock.h. */
#include "node_clock.h"

#define CLOCK_PPB INT64_C(1000000000)

/* floor(a / b) for b > 0 (Python's //) */
static int64_t floor_div(int64_t a, int64_t b)
{
    int64_t q = a / b;
    if (a % b != 0 && a < 0) {
        q -= 1;
    }
    return q;
}

int64_t node_clock_local_ns(int64_t now_ns, int64_t offset_ns, int64_t drift_ppb)
{
    /* d (10^9 + r) / 10^9 = d + q r + m r / 10^9 with d = q 10^9 + m, 0 <= m < 10^9: the
     * products stay within int64 (|m r| < 10^17) */
    int64_t d = now_ns - offset_ns;
    int64_t q = floor_div(d, CLOCK_PPB);
    int64_t m = d - q * CLOCK_PPB;
    return d + q * drift_ppb + floor_div(m * drift_ppb, CLOCK_PPB);
}

uint32_t node_clock_us(int64_t now_ns, int64_t offset_ns, int64_t drift_ppb)
{
    int64_t us = floor_div(node_clock_local_ns(now_ns, offset_ns, drift_ppb), INT64_C(1000));
    return (uint32_t)((uint64_t)us & UINT32_C(0xFFFFFFFF));
}
