/* The firmware's only view of its hardware: the C twin of firmware/port.py (the narrow waist).
 *
 * Transmit: a node holds one struct node_port per bus (arm bus, sensor/valve channel) and
 * calls can_send(ctx, can_id, data, length) to queue a classic or FD data frame with an 11-bit
 * ID; it returns 1 if queued, 0 if the transmit queue is full (the frame is dropped, as the
 * Python's TxPort.send returns False). On a microcontroller can_send writes the CAN
 * peripheral's mailbox (or a software queue its TX interrupt drains) and ctx is the driver's
 * handle; in the simulator it is hil_sim/c/sim_port.c's outbox, which the binding drains after
 * each call into the firmware.
 *
 * Receive goes the other way: the port's CAN receive interrupt calls node_on_arm_frame /
 * node_on_hil_frame (firmware/c/node.h), its timers call the tasks, and it passes its own
 * microsecond clock (a free-running 32-bit counter) as now_us.
 *
 * Critical section: the measurement (node.c's measure) runs with the 1 kHz dynamic task
 * masked. A port defines NODE_MASK_DYNAMIC() and NODE_UNMASK_DYNAMIC() (e.g. with -D, or in a
 * header included before this one) to mask and unmask that timer's interrupt only (NVIC
 * disable/enable of the timer IRQ on Cortex-M0+, BASEPRI at the timer's priority on M4), so
 * the receive interrupt still runs. Without a definition they do nothing (one thread drives
 * every context, as in the simulator). A run-time topology change (node.c, change_topology)
 * re-lays out the receive store and switches the node's const tables: it runs with both
 * receive interrupts and the dynamic task masked, NODE_MASK_ALL() / NODE_UNMASK_ALL() (e.g.
 * __disable_irq() / __enable_irq(); likewise nothing without a definition).
 */
#ifndef SOFTARM_PORT_H
#define SOFTARM_PORT_H

#include <stdint.h>

#ifndef NODE_MASK_DYNAMIC
#define NODE_MASK_DYNAMIC() ((void)0)
#endif
#ifndef NODE_UNMASK_DYNAMIC
#define NODE_UNMASK_DYNAMIC() ((void)0)
#endif
#ifndef NODE_MASK_ALL
#define NODE_MASK_ALL() ((void)0)
#endif
#ifndef NODE_UNMASK_ALL
#define NODE_UNMASK_ALL() ((void)0)
#endif

struct node_port {
    int32_t (*can_send)(void *ctx, uint32_t can_id, const uint8_t *data, int32_t length);
    void *ctx;
};

#endif
