/* The closed loop's arm-bus deliveries to the C firmware in one call per frame (the fast path
 * of hil_sim/closed_loop.py, hil_sim/arm_fanout.py): the simulated bus decides who receives a
 * frame (its route, each port's power state, its counters), and the frame goes to those
 * modules' node_on_arm_frame in port order, each at its own clock, as the Python callbacks
 * would hand it over one by one (tests/test_arm_fanout.py). Part of the simulator, not of the
 * firmware: built into the host extension only (hil_sim/cfirmware.py). */
#ifndef SOFTARM_ARM_FANOUT_H
#define SOFTARM_ARM_FANOUT_H

#include <stdint.h>

#include "node.h"
#include "node_clock.h"

/* the frame (can_id, dlc, data[0 .. data_len)) into node_on_arm_frame of every node k < n with
 * pending[k] set, in k order, at its clock's microsecond (node_clock_us of offset_ns[k],
 * drift_ppb[k]); each pending[k] is cleared */
void arm_fanout_deliver(struct module_node *const *nodes, uint8_t *pending, int32_t n,
                        const int64_t *offset_ns, const int64_t *drift_ppb, int64_t now_ns,
                        uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len);

#endif
