/* One module's firmware: the C99 twin of firmware/node.py (receive checks, the kinematic
 * agent, the dynamic controller, frames), bit-exact with it.
 *
 * Driven from outside as an MCU's interrupts and timers drive it (firmware/c/port.h):
 *
 *     node_on_arm_frame(node, can_id, dlc, data, now_us);   CAN receive interrupt, arm bus
 *     node_on_hil_frame(node, can_id, dlc, data, now_us);   sensor ADC / HIL channel
 *     node_kinematic_task(node, now_us);                     100 Hz timer
 *     node_dynamic_task(node, now_us);                       1 kHz timer (preempts the 100 Hz)
 *     node_status_task(node, now_us);                        10 Hz, at the 100 Hz priority
 *     node_note_overrun(node);                               a task started after its deadline
 *
 * data holds data_len bytes (at least dlc for a frame to pass). now_us is the node's
 * free-running 32-bit microsecond clock: every age is computed as (uint32_t)(now - then), so
 * its wrap after 71.6 min is harmless; the Python's clock is an unbounded int, and the two
 * agree while every age stays below 2^31 us.
 *
 * Memory: static only (sized by NODE_N_MAX = 64 modules; no malloc, no float), state and
 * const data apart. struct module_node is the whole RAM of a module, everything that
 * changes at run time: 7,576 bytes on a Cortex-M0+ at N_MAX = 64 (7,624 on a 64-bit host),
 * of which the receive store 3,192 (every slot of both buses: rx_check.h), the agent's state
 * 2,136, the formation references 1,408, the frame buffers and per-context scratch 340, the
 * rest 500 (measured at this branch: 8,128 bytes on the M0+ without SOFTARM_GRAVITY_LAW;
 * with it, the gravity law's struct gravity_feed and refusal code add 1,112: 9,240). It
 * points to const structs an MCU keeps in flash: struct node_config (NodeConfig's fields,
 * the gravity law's configs and g0 included: 456 bytes on the M0+), struct node_slots (the receive slots the node reads,
 * ModuleNode's slot_* attributes, int16_t, 270 bytes), each bus's struct rx_tables and the
 * node's struct rx_slot_tables (rx_check.h), and one struct frame_codec per frame layout
 * (codec.h, the tx frames' included): 3.0 KB for the largest node of a 64-module arm (the FD
 * leader: 2,994 bytes with its 8 codecs). The binding (hil_sim/cnode.py, hil_sim/cimage.py)
 * allocates each once, fills it from a Python node at boot and lists them all
 * (CModuleNode.c_objects), as a generator of the MCU's initialisers would; every pointer
 * points to the start of one of them (or is a port's, or NULL).
 *
 * The fields of struct module_node are ModuleNode's attributes with the same names (and
 * struct node_config NodeConfig's), compared by name, but for these, which the binding
 * converts: the ports (struct node_port arm_port, hil_port); pose_measured_valid (the
 * Python's pose_measured_us = -1); the receive store (the Python's RxChecker slots, each
 * frame as its bytes: rx_check.h); and the references: the Python's guard state ref_guard[j]
 * (command_guard.h: adopted values, flag, pending values, flag) and the adopted values' fixed
 * point ref_q24[3 j ..] are here ref_adopted[j] and ref_pending[j], the FormationRef frames
 * that carried the adopted and the pending values (8 bytes each), with ref_valid[j] and
 * ref_pending_flag[j]; the receive interrupt unpacks them for command_guard.c and stores back
 * what it changed, the kinematic task takes ref_adopted[j] under ref_seq[j] and converts it
 * (node.c on_reference, take_reference).
 *
 * With SOFTARM_TOPOLOGY (below) the configuration may be one of several: cfg->topologies
 * lists a const entry (node_config, node_slots, the arm bus's rx_tables) per arm size N the
 * module may take part in, and a confirmed HostCommand announcing another N switches the
 * node's pointers to its entry and carries the state (node.c, change_topology; the Python's
 * _change_topology; docs/porting.md, "Topologies").
 *
 * The dynamic law is NodeConfig's (cfg->gravity_law): eq. (14) (dynamic_control.h) or the
 * gravity-compensated law (SOFTARM_GRAVITY_LAW builds: every module's tip gathered into
 * grav.tips_q24, gravity_load.h's feed-forward with each new plan, gravity_control.h's step
 * in the dynamic task); the dynamic state is union node_dyn's member of that law. Where the
 * feed-forward refuses a plan (its codes), the last good g_plan and G are published again
 * and grav_refused raises FAULT_CONFIG in the status frame until one succeeds.
 *
 * Which context owns what, and the one critical section, are the Python module's docstring:
 * the receive interrupt preempts both tasks, the dynamic task preempts the kinematic task.
 */
#ifndef SOFTARM_NODE_H
#define SOFTARM_NODE_H

#include <stdint.h>

#include "agent.h"
#include "codec.h"
#include "dynamic_control.h"
#include "frames.h"
#include "gravity_control.h"
#include "gravity_load.h"
#include "port.h"
#include "rx_check.h"

/* The build option of the run-time topology change (issue 19): 1 builds it in (the host
 * binding does, hil_sim/cfirmware.py): HostCommand's TopologyVersion is confirmed and the node
 * re-forms to the announced N from its image's struct node_topologies (node.c,
 * change_topology); 0 leaves it out (the Python before issue 19: an announced N other than the
 * node's raises FAULT_CONFIG) and the image must hold no topologies (the binding refuses
 * them). The 64-module leader's Cortex-M0+ image with it does not fit issue 16's 32 KiB of
 * flash (docs/porting.md, "Topologies"); the hot join (NodeConfig.hot_join) is built either
 * way. */
#ifndef SOFTARM_TOPOLOGY
#define SOFTARM_TOPOLOGY 0
#endif

#define NODE_N_MAX 64 /* modules of an arm */
#define NODE_FX_MAX 9 /* signals of the longest frame (ModuleStatus) */
#define NODE_GUARD_VALUES 3 /* values of a guarded frame (target, reference tip) */
#define NODE_GUARD_STATE 8 /* 2 * NODE_GUARD_VALUES + 2 (firmware/command_guard.py) */
#define NODE_REF_BYTES 8 /* a FormationRef frame (classic on either bus profile) */
#define NODE_TOPOLOGIES_MAX 8 /* arm sizes one image holds (struct node_topologies) */

#define FAULT_NEIGHBOUR_STALE 0x01
#define FAULT_TRACKER_STALE 0x02
#define FAULT_COMMAND_STALE 0x04
#define FAULT_LOOP_OVERRUN 0x08
#define FAULT_PRESSURE_SATURATED 0x10
#define FAULT_TIP_SATURATED 0x20
#define FAULT_SENSOR 0x40
#define FAULT_CONFIG 0x80

struct node_topologies;

/* const: NodeConfig's fields */
struct node_config {
    int32_t planned;
    int32_t resync_after_us;
    int32_t target_step_max_q24;
    struct agent_config agent;
    struct dynamic_config dynamic;
    int32_t modules;
    int32_t index;
    int32_t fd;
    int64_t chord_max_q24; /* 2 s_max: beyond int32 under the paper law's safety box */
    int64_t reach_q24; /* N s_max: likewise */
    int32_t boot_count; /* power-ons, from non-volatile memory (ModuleStatus.BootCount) */
    int32_t gravity_law; /* 1: the gravity-compensated law (SOFTARM_GRAVITY_LAW builds), 0: eq. (14) */
    struct gravity_config grav;           /* its 1 kHz step (gravity_law 1; zero otherwise) */
    struct gravity_load_config grav_load; /* its kinematic-period feed-forward */
    int32_t g0_q24[3]; /* the mounting's gravity in {S_0} [Q24 m/s^2] the law chains */
    int32_t hot_join; /* 1: powered on into a running arm, no pressure command before it runs */
#if SOFTARM_TOPOLOGY
    const struct node_topologies *topologies; /* the other arm sizes it may re-form to, or NULL */
#endif
};

/* const: the node's receive slots (ModuleNode's slot_* attributes; -1: not received) */
struct node_slots {
    int16_t slot_command;                /* arm bus */
    int16_t slot_target;
    int16_t slot_tracker_pos;
    int16_t slot_tracker_rot;
    int16_t slot_tip[NODE_N_MAX];        /* ModuleTip_{j + 1} */
    int16_t slot_ref[NODE_N_MAX];        /* FormationRef_{j + 1} */
    int16_t slot_pose_pos;               /* HIL bus */
    int16_t slot_pose_rot;
    int16_t slot_gravity;
};

/* const: one arm size the module may take part in (a run-time topology change switches the
 * node to it): its configuration (NodeConfig.for_modules(N)), receive slots and arm-bus
 * receive tables (whose slot tables hold the sensor slots as every entry's: first) */
struct node_topology {
    const struct node_config *cfg;
    const struct node_slots *slots;
    const struct rx_tables *arm_tables;
};

/* const: the topologies of a node's image, the boot one among them */
struct node_topologies {
    int32_t count;
    struct node_topology entry[NODE_TOPOLOGIES_MAX];
};

/* The gravity law's kinematic-period data (the Python's GravityFeed): every module's local
 * tip as last received (3 N, Q24 m, module order; straight modules until the first frames;
 * the own entry unread), the feed-forward's state, and its outputs g_plan (Q24 m/s^2) and G
 * (row-major, Q16 kg m / kg) double-buffered with u_ref under the same u_ref_front. */
struct gravity_feed {
    int32_t tips_q24[3 * NODE_N_MAX];
    struct gravity_load_state load;
    int32_t g_plan_buf[2][3];
    int32_t gmat_buf[2][9];
};

/* The dynamic law's state: eq. (14)'s or the gravity law's (the Python's dyn, a
 * DynamicState or a GravityState: cfg->gravity_law says which member) */
union node_dyn {
    struct dynamic_state eq14;
    struct gravity_state grav;
};

/* RAM: one module's whole state */
struct module_node {
    const struct node_config *cfg;       /* const */
    const struct node_slots *slots;      /* const */
    struct node_port arm_port;
    struct node_port hil_port;
    struct rx_checker arm_rx;            /* -> const rx_tables */
    struct rx_checker hil_rx;
    struct rx_store rx_store;            /* both checkers' slots, the sensors' 3 first */
    struct tx_frame tx_tip;              /* -> const frame_codec */
    struct tx_frame tx_status;
    struct tx_frame tx_pressure;
    int32_t tip_fx[NODE_FX_MAX];
    int32_t status_raw[NODE_FX_MAX];
    int32_t pressure_fx[NODE_FX_MAX];
    int32_t fx_rx[NODE_FX_MAX];
    int32_t fx_kin[NODE_FX_MAX];
    int32_t fx_dyn[NODE_FX_MAX];
    int32_t raw_kin[NODE_FX_MAX];
    int32_t raw_dyn[NODE_FX_MAX];
    /* the arm bus's receive interrupt's scratch (only that interrupt uses them): the
     * accepted frame's raw values (the Python's arm_rx.raw[slot]), a reference's guard state
     * (the Python's ref_guard[j]) and the frames it is unpacked from */
    int32_t raw_rx[NODE_FX_MAX];
    int32_t guard_rx[NODE_GUARD_STATE];
    int32_t raw_ref_rx[NODE_FX_MAX];
    struct agent_state agent;
    union node_dyn dyn;
    int32_t state;
    int32_t mode;
    int32_t cmd_strategy;
    int32_t cmd_graph;
    uint32_t cmd_seq;
    int32_t flags_rx;
    int32_t flags_meas;
    int32_t flags_kin;
    uint32_t sensor_rejected;
    uint32_t overruns;
    uint32_t overruns_seen;
    int32_t saturated_seen;
    int32_t stale_neighbours;
    int32_t phi_hint;
    int32_t pose_p[3];
    int32_t tip_p[3];
    int32_t pose_rot[9];
    int32_t pose_counter;
    int32_t pose_measured_valid;
    uint32_t pose_measured_us;
    uint32_t fault_since_us;
    int32_t gravity[3];
    int32_t q_meas[3];
    int32_t u_meas[3];
    int32_t kin_pose_p[3];
    int32_t kin_q_meas[3];
    int32_t u_ref_buf[2][3];
    int32_t u_ref_front;
    int32_t dyn_reset_request;
    int32_t tracker_counter;
    int32_t synced;
    int32_t target_guard[NODE_GUARD_STATE];
    int32_t target_q24[3];
    int32_t target_valid;
    uint32_t target_seq;
    int32_t target_unseen;
    int32_t candidate_q24[3];
    uint8_t ref_adopted[NODE_N_MAX][NODE_REF_BYTES]; /* FormationRef_{j + 1} adopted */
    uint8_t ref_pending[NODE_N_MAX][NODE_REF_BYTES]; /* ... waiting for confirmation */
    uint8_t ref_valid[NODE_N_MAX];                   /* 1 once one was adopted */
    uint8_t ref_pending_flag[NODE_N_MAX];            /* 1 while one is pending */
    uint32_t ref_seq[NODE_N_MAX];                    /* odd while receive adopts one */
    uint32_t command_rejected;
#if SOFTARM_TOPOLOGY
    /* the topology (HostCommand ModuleCount, TopologyVersion): the adopted version, the
     * pair seen once (receive), the request the kinematic task carries out */
    uint32_t topo_changes;               /* topology changes carried out since boot */
    uint8_t topo_version;                /* the signals' raw values (7 and 8 bits) */
    uint8_t topo_pending_n;
    uint8_t topo_pending_version;
    uint8_t topo_pending;
    uint8_t topo_request;
#endif
    uint8_t has_run;                     /* 1 once a kinematic period ran the laws (hot_join) */
#if SOFTARM_GRAVITY_LAW
    struct gravity_feed grav;            /* the gravity law's (zero with eq. (14)) */
    int32_t grav_refused;                /* gravity_feedforward's last code (GRAV_LOAD_OK: none) */
#endif
};

int32_t node_on_arm_frame(struct module_node *node, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us);
int32_t node_on_hil_frame(struct module_node *node, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us);
void node_kinematic_task(struct module_node *node, uint32_t now_us);
void node_dynamic_task(struct module_node *node, uint32_t now_us);
void node_status_task(struct module_node *node, uint32_t now_us);
void node_note_overrun(struct module_node *node);
int32_t node_fault_flags(const struct module_node *node);

#endif
