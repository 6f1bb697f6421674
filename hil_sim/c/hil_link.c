/* The closed loop's HIL channel as direct C calls: see hil_link.h. */
#include "hil_link.h"

/* one packed frame into a node's receive path (its code is the node's own business, as on
 * the bus: the receiver's return value is not the sender's) */
static void deliver(const struct tx_frame *f, struct module_node *node, uint32_t now_us)
{
    int32_t length = f->codec->length;
    (void)node_on_hil_frame(node, (uint32_t)f->can_id, length, f->buf, length, now_us);
}

static uint32_t clock_us(const struct hil_clocks *clocks, int32_t i, int64_t now_ns)
{
    return node_clock_us(now_ns, clocks->offset_ns[i], clocks->drift_ppb[i]);
}

int hil_link_pose_to_nodes(struct plant_io *io, const double *pos, const double *rot,
                           struct module_node *const *nodes, const struct hil_clocks *clocks,
                           int64_t now_ns)
{
    int32_t i;
    int status = plant_io_pose_frames(io, pos, rot);
    if (status != 0) {
        return status;
    }
    for (i = 0; i < io->modules; i++) {
        uint32_t now_us = clock_us(clocks, i, now_ns);
        deliver(&io->pos[i], nodes[i], now_us);
        deliver(&io->rot[i], nodes[i], now_us);
    }
    return 0;
}

int hil_link_gravity_to_nodes(struct plant_io *io, const double *gravity,
                              struct module_node *const *nodes, const struct hil_clocks *clocks,
                              int64_t now_ns)
{
    int32_t i;
    int status = plant_io_gravity_frames(io, gravity);
    if (status != 0) {
        return status;
    }
    for (i = 0; i < io->modules; i++) {
        deliver(&io->grav[i], nodes[i], clock_us(clocks, i, now_ns));
    }
    return 0;
}

int32_t hil_link_dynamic_to_plant(struct module_node *node, struct sim_outbox *box,
                                  const struct hil_clocks *clocks, int32_t i, int64_t now_ns,
                                  struct plant_io *io)
{
    int32_t k;
    int32_t count;
    uint32_t plant_now_us = (uint32_t)((uint64_t)(now_ns / 1000) & UINT32_C(0xFFFFFFFF));
    node_dynamic_task(node, clock_us(clocks, i, now_ns));
    count = box->count;
    for (k = 0; k < count; k++) {
        (void)plant_io_on_frame(io, box->can_id[k], box->length[k], box->data[k], box->length[k],
                                plant_now_us);
    }
    box->count = 0;
    return count;
}
