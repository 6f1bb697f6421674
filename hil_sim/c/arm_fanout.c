/* The closed loop's arm-bus deliveries to the C firmware: see arm_fanout.h. */
#include "arm_fanout.h"

void arm_fanout_deliver(struct module_node *const *nodes, uint8_t *pending, int32_t n,
                        const int64_t *offset_ns, const int64_t *drift_ppb, int64_t now_ns,
                        uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len)
{
    int32_t k;
    for (k = 0; k < n; k++) {
        if (pending[k]) {
            pending[k] = 0;
            (void)node_on_arm_frame(nodes[k], can_id, dlc, data, data_len,
                                    node_clock_us(now_ns, offset_ns[k], drift_ppb[k]));
        }
    }
}
