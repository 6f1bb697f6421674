/* The simulator's outbox port: see sim_port.h. */
#include "sim_port.h"

#include <string.h>

int32_t sim_outbox_send(void *ctx, uint32_t can_id, const uint8_t *data, int32_t length)
{
    struct sim_outbox *box = (struct sim_outbox *)ctx;
    int32_t k = box->count;
    if (k >= SIM_OUTBOX_FRAMES || length < 0 || length > SIM_FRAME_BYTES) {
        box->overflow += 1;
        return 0;
    }
    box->can_id[k] = can_id;
    box->length[k] = length;
    memcpy(box->data[k], data, (size_t)length);
    box->count = k + 1;
    return 1;
}
