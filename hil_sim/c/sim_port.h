/* The simulator's transmit port for the C firmware (firmware/c/port.h): every frame the node
 * sends is appended to an outbox that the Python binding (hil_sim/cnode.py) drains after each
 * call into the firmware and hands, in order, to the bus port of the simulation. Not part of
 * the firmware: a microcontroller port writes the CAN peripheral instead. */
#ifndef SOFTARM_SIM_PORT_H
#define SOFTARM_SIM_PORT_H

#include <stdint.h>

#define SIM_OUTBOX_FRAMES 4 /* frames one call can send (each task sends at most one) */
#define SIM_FRAME_BYTES 64 /* the longest CAN FD payload */

struct sim_outbox {
    int32_t count;
    int32_t overflow;
    uint32_t can_id[SIM_OUTBOX_FRAMES];
    int32_t length[SIM_OUTBOX_FRAMES];
    uint8_t data[SIM_OUTBOX_FRAMES][SIM_FRAME_BYTES];
};

int32_t sim_outbox_send(void *ctx, uint32_t can_id, const uint8_t *data, int32_t length);

#endif
