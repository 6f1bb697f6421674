/* The closed loop's HIL channel as direct C calls (hil_sim/closed_loop.py's fast path with the
 * C firmware): where the channel is ideal (no fault, latency, tap or echo can act on a
 * frame), the plant's sensor frames go straight from plant_io's buffers into each module's
 * node_on_hil_frame, and a module's pressure command straight from its dynamic task's outbox
 * into plant_io_on_frame, in the order and with the bytes the simulated bus would carry
 * (tests/test_hil_link.py). Part of the simulator, not of the firmware: built into the host
 * extension only (hil_sim/cfirmware.py). */
#ifndef SOFTARM_HIL_LINK_H
#define SOFTARM_HIL_LINK_H

#include <stdint.h>

#include "node.h"
#include "node_clock.h"
#include "plant_io.h"
#include "sim_port.h"

/* the modules' clocks (node_clock.h): module i's offset_ns[i] and drift_ppb[i] */
struct hil_clocks {
    const int64_t *offset_ns;
    const int64_t *drift_ppb;
};

/* pack every module's position and orientation frames (plant_io_pose_frames: pos[3 i ..] m,
 * rot[9 i ..] row-major) and hand module i's two frames, position first, to nodes[i] at its
 * clock at global time now_ns (node_clock_us), module by module; returns
 * plant_io_pose_frames's status (nothing is delivered unless 0) */
int hil_link_pose_to_nodes(struct plant_io *io, const double *pos, const double *rot,
                           struct module_node *const *nodes, const struct hil_clocks *clocks,
                           int64_t now_ns);
/* the same for the gravity frames (plant_io_gravity_frames: gravity[3 i ..] m/s^2) */
int hil_link_gravity_to_nodes(struct plant_io *io, const double *gravity,
                              struct module_node *const *nodes, const struct hil_clocks *clocks,
                              int64_t now_ns);
/* module i's dynamic task (nodes[i]) at its clock at global time now_ns, then every frame it
 * sent (its HIL port's outbox, emptied) into plant_io_on_frame at the plant's clock, global
 * time (us, modulo 2^32); the number of frames handed over */
int32_t hil_link_dynamic_to_plant(struct module_node *node, struct sim_outbox *box,
                                  const struct hil_clocks *clocks, int32_t i, int64_t now_ns,
                                  struct plant_io *io);

#endif
