/* The emulator's side of the port: the mask flag, the two outboxes the node's ports send to
 * (hil_sim/c/sim_port.c's outbox, drained by the harness after each call) and the receive
 * buffer a frame is written to before node_on_arm_frame / node_on_hil_frame is called. */
#include "emu_port.h"
#include "sim_port.h"

volatile int32_t emu_dynamic_masked;
struct sim_outbox emu_arm_box;
struct sim_outbox emu_hil_box;
uint8_t emu_frame[SIM_FRAME_BYTES];
