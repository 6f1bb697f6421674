/* The closed loop's HIL channel as direct C calls: see hil_link.h. */
#include "hil_link.h"

/* one packed frame into a node's receive path (its code is the node's own business, as on
 * the bus: the receiver's return value is not the sender's) */
static void deliver(const struct tx_frame *f, struct module_node *node, uint32_t now_us)
{
    int32_t length = f->codec->length;
    (void)node_on_hil_frame(node, (uint32_t)f->can_id, length, f->buf, length, now_us);
}

int hil_link_pose_to_nodes(struct plant_io *io, const double *pos, const double *rot,
                           struct module_node *const *nodes, const uint32_t *now_us)
{
    int32_t i;
    int status = plant_io_pose_frames(io, pos, rot);
    if (status != 0) {
        return status;
    }
    for (i = 0; i < io->modules; i++) {
        deliver(&io->pos[i], nodes[i], now_us[i]);
        deliver(&io->rot[i], nodes[i], now_us[i]);
    }
    return 0;
}

int hil_link_gravity_to_nodes(struct plant_io *io, const double *gravity,
                              struct module_node *const *nodes, const uint32_t *now_us)
{
    int32_t i;
    int status = plant_io_gravity_frames(io, gravity);
    if (status != 0) {
        return status;
    }
    for (i = 0; i < io->modules; i++) {
        deliver(&io->grav[i], nodes[i], now_us[i]);
    }
    return 0;
}

int32_t hil_link_dynamic_to_plant(struct module_node *node, struct sim_outbox *box,
                                  uint32_t now_us, struct plant_io *io, uint32_t plant_now_us)
{
    int32_t k;
    int32_t count;
    node_dynamic_task(node, now_us);
    count = box->count;
    for (k = 0; k < count; k++) {
        (void)plant_io_on_frame(io, box->can_id[k], box->length[k], box->data[k], box->length[k],
                                plant_now_us);
    }
    box->count = 0;
    return count;
}
