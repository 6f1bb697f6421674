/* The closed loop's arm-bus deliveries to the C firmware: see arm_fanout.h. */
#include "arm_fanout.h"

#define FANOUT_PPB INT64_C(1000000000)

/* floor(a / b) for b > 0 (Python's //) */
static int64_t floor_div(int64_t a, int64_t b)
{
    int64_t q = a / b;
    if (a % b != 0 && a < 0) {
        q -= 1;
    }
    return q;
}

int64_t arm_fanout_local_ns(int64_t now_ns, int64_t offset_ns, int64_t drift_ppb)
{
    /* d (10^9 + r) / 10^9 = d + q r + m r / 10^9 with d = q 10^9 + m, 0 <= m < 10^9: the
     * products stay within int64 (|m r| < 10^17) */
    int64_t d = now_ns - offset_ns;
    int64_t q = floor_div(d, FANOUT_PPB);
    int64_t m = d - q * FANOUT_PPB;
    return d + q * drift_ppb + floor_div(m * drift_ppb, FANOUT_PPB);
}

void arm_fanout_deliver(struct module_node *const *nodes, uint8_t *pending, int32_t n,
                        const int64_t *offset_ns, const int64_t *drift_ppb, int64_t now_ns,
                        uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len)
{
    int32_t k;
    for (k = 0; k < n; k++) {
        if (pending[k]) {
            int64_t local_us = floor_div(arm_fanout_local_ns(now_ns, offset_ns[k], drift_ppb[k]),
                                         INT64_C(1000));
            pending[k] = 0;
            (void)node_on_arm_frame(nodes[k], can_id, dlc, data, data_len,
                                    (uint32_t)((uint64_t)local_us & UINT32_C(0xFFFFFFFF)));
        }
    }
}
