/* One module's firmware: the C twin of firmware/node.py (see node.h). */
#include "node.h"

#include <stddef.h>
#include <string.h>

#include "cc_kinematics.h"
#include "command_guard.h"
#include "commands.h"
#include "e2e.h"
#include "fixmath.h"
#include "linalg3.h"

/* the handlers' and the measurement's work stays in their own frames, out of the tasks'
 * frames under which the agent's deep calls run and the interrupts nest */
#if defined(__GNUC__)
#define NODE_NOINLINE __attribute__((noinline))
#else
#define NODE_NOINLINE
#endif

static uint64_t norm_sq_u64(int32_t x, int32_t y, int32_t z)
{
    return (uint64_t)mul_i32(x, x) + (uint64_t)mul_i32(y, y) + (uint64_t)mul_i32(z, z);
}

/* isqrt_u64(|v|^2) > (uint64_t)limit (the Python's isqrt(...) > limit), without the root
 * for 0 <= limit < 2^31: isqrt(n2) >= limit + 1 exactly when n2 >= (limit + 1)^2, i.e.
 * n2 > limit^2 + 2 limit (< 2^63); a negative limit (2^64 + limit as uint64) is above every
 * root (< 2^32); a larger limit takes the root */
static int norm_exceeds(int32_t x, int32_t y, int32_t z, int64_t limit)
{
    uint64_t n2 = norm_sq_u64(x, y, z);
    if (limit < 0) {
        return 0;
    }
    if (limit > INT32_MAX) {
        return isqrt_u64(n2) > (uint64_t)limit;
    }
    return n2 > (uint64_t)mul_i32((int32_t)limit, (int32_t)limit) + 2u * (uint64_t)limit;
}

/* --- receive ------------------------------------------------------------------------------ */
static NODE_NOINLINE void on_command(struct module_node *node, const int32_t *raw)
{
    int32_t can_id = rx_checker_slot_id(&node->arm_rx, node->slots->slot_command);
    if (raw[7] != command_check(raw[2], raw[3], raw[4], raw[5], can_id)) {
        node->command_rejected += 1u;
        return;
    }
    node->cmd_seq += 1u;
    node->mode = raw[2];
    node->cmd_strategy = raw[3];
    node->cmd_graph = raw[4];
    node->cmd_seq += 1u;
#if SOFTARM_TOPOLOGY
    if (raw[6] == node->topo_version) {
        node->topo_pending = 0u;
        node->flags_rx = raw[5] != node->cfg->modules ? FAULT_CONFIG : 0;
        return;
    }
    /* a new topology: carried out once two consecutive commands announce the same pair (the
     * version is outside CommandCheck; the confirmation guards it instead) */
    node->flags_rx = 0;
    if (node->topo_pending && node->topo_pending_n == raw[5] &&
        node->topo_pending_version == raw[6]) {
        node->topo_pending = 0u;
        node->topo_request = 1u;
        return;
    }
    node->topo_pending_n = (uint8_t)raw[5];
    node->topo_pending_version = (uint8_t)raw[6];
    node->topo_pending = 1u;
#else
    node->flags_rx = raw[5] != node->cfg->modules ? FAULT_CONFIG : 0;
#endif
}

static NODE_NOINLINE void on_target(struct module_node *node, const int32_t *raw)
{
    int32_t *guard = node->target_guard;
    int32_t *fx = node->fx_rx;
    int32_t *cand = node->candidate_q24;
    int64_t step;
    if (matches_adopted(raw, 2, 3, guard)) {
        node->target_unseen = 0;
    } else {
        node->target_unseen += 1;
    }
    if (!confirm_raw(raw, 2, 3, guard)) {
        return;
    }
    frame_codec_to_fixed(rx_checker_codec(&node->arm_rx, node->slots->slot_target), raw, fx);
    cand[0] = fx[2];
    cand[1] = fx[3];
    cand[2] = fx[4];
    /* one step per host period since the adopted target was last seen (int64: many periods) */
    step = (int64_t)node->cfg->target_step_max_q24 * node->target_unseen;
    if (!target_plausible_q24(cand, node->cfg->reach_q24, node->target_q24, node->target_valid,
                              step)) {
        drop_pending(guard, 3);
        node->command_rejected += 1u;
        return;
    }
    adopt_pending(guard, 3);
    node->target_unseen = 0;
    node->target_seq += 1u;
    node->target_q24[0] = cand[0];
    node->target_q24[1] = cand[1];
    node->target_q24[2] = cand[2];
    node->target_valid = 1;
    node->target_seq += 1u;
}

/* command_guard.c's state of module j + 1's reference (the adopted values, 1 once adopted,
 * the pending values, 1 while pending: firmware/command_guard.py), which the node keeps as
 * the two frames that carried the values and the two flags */
static NODE_NOINLINE void ref_guard_of(struct module_node *node, int32_t j, const struct frame_codec *codec, int32_t *guard)
{
    int32_t *raw = node->raw_ref_rx;
    int32_t k;
    frame_codec_unpack(codec, node->ref_adopted[j], raw);
    for (k = 0; k < NODE_GUARD_VALUES; k++) {
        guard[k] = raw[2 + k];
    }
    guard[NODE_GUARD_VALUES] = node->ref_valid[j];
    frame_codec_unpack(codec, node->ref_pending[j], raw);
    for (k = 0; k < NODE_GUARD_VALUES; k++) {
        guard[NODE_GUARD_VALUES + 1 + k] = raw[2 + k];
    }
    guard[2 * NODE_GUARD_VALUES + 1] = node->ref_pending_flag[j];
}

/* A valid FormationRef_j frame (its bytes and raw values): confirmed reference tips no
 * further from the module's base than its longest arc (s_max) are adopted. The guard works
 * on its state unpacked into node->guard_rx; what it changes goes back into the frames: a
 * value that becomes pending is this frame's (confirm_raw), an adopted one the pending one,
 * which confirm_raw has just found equal to this frame's. */
static NODE_NOINLINE void on_reference(struct module_node *node, int32_t slot, const uint8_t *frame, const int32_t *raw)
{
    const struct frame_codec *codec = rx_checker_codec(&node->arm_rx, slot);
    int32_t j = rx_checker_slot_module(&node->arm_rx, slot) - 1;
    int32_t *guard = node->guard_rx;
    int32_t *fx = node->fx_rx;
    ref_guard_of(node, j, codec, guard);
    if (!confirm_raw(raw, 2, 3, guard)) {
        if (guard[2 * NODE_GUARD_VALUES + 1] != 0) {
            memcpy(node->ref_pending[j], frame, NODE_REF_BYTES);
        }
        node->ref_pending_flag[j] = (uint8_t)guard[2 * NODE_GUARD_VALUES + 1];
        return;
    }
    frame_codec_to_fixed(codec, raw, fx);
    if (norm_exceeds(fx[2], fx[3], fx[4], node->cfg->agent.s_max_q24)) {
        drop_pending(guard, 3);
        node->ref_pending_flag[j] = (uint8_t)guard[2 * NODE_GUARD_VALUES + 1];
        node->command_rejected += 1u;
        return;
    }
    adopt_pending(guard, 3);
    node->ref_pending_flag[j] = (uint8_t)guard[2 * NODE_GUARD_VALUES + 1];
    node->ref_seq[j] += 1u;
    memcpy(node->ref_adopted[j], frame, NODE_REF_BYTES);
    node->ref_valid[j] = (uint8_t)guard[NODE_GUARD_VALUES];
    node->ref_seq[j] += 1u;
}

int32_t node_on_arm_frame(struct module_node *node, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us)
{
    struct rx_checker *rx = &node->arm_rx;
    int32_t *raw = node->raw_rx; /* the accepted frame's raw values */
    int32_t code = rx_checker_receive(rx, &node->rx_store, can_id, dlc, data, data_len, now_us);
    if (code == KIND_HOST_COMMAND || code == KIND_HOST_TARGET || code == KIND_FORMATION_REF) {
        (void)rx_checker_copy_slot(rx, &node->rx_store, rx->last_slot, raw);
    }
    if (code == KIND_HOST_COMMAND) {
        on_command(node, raw);
    } else if (code == KIND_HOST_TARGET) {
        on_target(node, raw);
    } else if (code == KIND_FORMATION_REF) {
        on_reference(node, rx->last_slot, data, raw);
    }
    return code;
}

int32_t node_on_hil_frame(struct module_node *node, uint32_t can_id, int32_t dlc, const uint8_t *data, int32_t data_len, uint32_t now_us)
{
    return rx_checker_receive(&node->hil_rx, &node->rx_store, can_id, dlc, data, data_len, now_us);
}

/* --- measurement -------------------------------------------------------------------------- */
/* 1 if the node runs the gravity-compensated law (a constant 0 where the build leaves it
 * out: the calls below are then dead code and not linked) */
static int32_t gravity_law(const struct module_node *node)
{
    return SOFTARM_GRAVITY_LAW && node->cfg->gravity_law;
}

/* the dynamic state's reset and saturated-step count, of the law's member */
static void dyn_reset(struct module_node *node)
{
#if SOFTARM_GRAVITY_LAW
    if (gravity_law(node)) {
        gravity_state_reset(&node->dyn.grav);
        return;
    }
#endif
    dynamic_state_reset(&node->dyn.eq14);
}

static int32_t dyn_saturated_steps(const struct module_node *node)
{
    return gravity_law(node) ? node->dyn.grav.saturated_steps : node->dyn.eq14.saturated_steps;
}

#if SOFTARM_GRAVITY_LAW
/* The gravity law's feed-forward at the new plan u_ref_buf[back] from the last tips received
 * (O(N)), into g_plan_buf[back] and gmat_buf[back]. gravity_feedforward refuses (its codes,
 * gravity_load.h) only inputs the Python's unbounded ints go on with and an arm never gives
 * (a module count beyond 64, an own arc of 128 m, a bend of 4 rad in one component, a tip
 * 32 m below its base); then the back buffers take the published (front) g_plan and G, the
 * dynamic task keeps compensating with the last good ones, and grav_refused holds the code,
 * which raises FAULT_CONFIG in the status frame until a feed-forward succeeds again. */
static NODE_NOINLINE void gravity_reference(struct module_node *node, int32_t back)
{
    struct gravity_feed *grav = &node->grav;
    int32_t front = node->u_ref_front;
    const int32_t *g = grav->load.g_plan_q24;
    const int32_t *gm = grav->load.gmat_q16;
    int32_t j;
    node->grav_refused = gravity_feedforward(&node->cfg->grav_load, &grav->load, grav->tips_q24,
                                             node->u_ref_buf[back], node->cfg->g0_q24);
    if (node->grav_refused != GRAV_LOAD_OK) {
        g = grav->g_plan_buf[front];
        gm = grav->gmat_buf[front];
    }
    for (j = 0; j < 3; j++) {
        grav->g_plan_buf[back][j] = g[j];
    }
    for (j = 0; j < 9; j++) {
        grav->gmat_buf[back][j] = gm[j];
    }
}
#endif

/* u_ref of q_cmd into the back buffer (with the gravity law its g_plan and G too), then
 * published (one word) */
static void update_reference(struct module_node *node)
{
    const int32_t *q = node->agent.q_cmd;
    int32_t back = 1 - node->u_ref_front;
    cc_strain_q24(q[0], q[1], q[2], node->cfg->dynamic.inv_length_q24, node->u_ref_buf[back]);
#if SOFTARM_GRAVITY_LAW
    if (gravity_law(node)) {
        gravity_reference(node, back);
    }
#endif
    node->u_ref_front = back;
}

static void resync(struct module_node *node)
{
    struct agent_state *st = &node->agent;
    st->q_cmd[0] = node->q_meas[0];
    st->q_cmd[1] = node->q_meas[1];
    st->q_cmd[2] = node->q_meas[2];
    update_reference(node);
    node->dyn_reset_request = 1;
    node->synced = 1;
}

/* measure's copy of the two halves (node.py, _measure: to the second to_fixed): the
 * sample's counter (>= 0, a 4-bit alive counter) with fx the rotation half's values if a new
 * paired sample is to be checked, else MEASURE_NOW (-1: 1 without a new sample) or
 * MEASURE_NONE (-2: 0). A frame of its own: measure's result decides nothing under it. */
#define MEASURE_NOW (-1)
#define MEASURE_NONE (-2)
static NODE_NOINLINE int32_t measure_pair(struct module_node *node, uint32_t now_us, int32_t *fx, int32_t *raw)
{
    const struct rx_checker *rx = &node->hil_rx;
    const struct rx_store *store = &node->rx_store;
    int32_t pos = node->slots->slot_pose_pos;
    int32_t rot = node->slots->slot_pose_rot;
    int32_t counter;
    int32_t x;
    int32_t y;
    int32_t z;
    int32_t *p = node->pose_p;
    if (!(rx_checker_fresh(rx, store, pos, now_us) && rx_checker_fresh(rx, store, rot, now_us))) {
        node->flags_meas = FAULT_SENSOR;
        return MEASURE_NONE;
    }
    /* both halves are copied before anything is decided or stored (a frame the receive
     * interrupt lands between the copies makes their counters differ, as if it had come
     * before this call; no half of a sample reaches the state) */
    counter = rx_checker_copy_slot(rx, store, pos, raw);
    frame_codec_to_fixed(rx_checker_codec(rx, pos), raw, fx);
    x = fx[2];
    y = fx[3];
    z = fx[4];
    if (rx_checker_copy_slot(rx, store, rot, raw) != counter) {
        /* halves of different samples: the last paired sample stands while it is no older
         * than the pose frames' timeout */
        if (node->pose_measured_valid &&
            (uint32_t)(now_us - node->pose_measured_us) <= rx_checker_timeout_us(rx, pos)) {
            return MEASURE_NOW;
        }
        return MEASURE_NONE;
    }
    if (counter == node->pose_counter) {
        return MEASURE_NOW; /* already measured this sample */
    }
    p[0] = x;
    p[1] = y;
    p[2] = z;
    frame_codec_to_fixed(rx_checker_codec(rx, rot), raw, fx);
    return counter;
}

/* 1 if the pose sample (the rotation half's values fx, node->pose_p) is implausible; the
 * rotation into node->pose_rot (node.py, _measure: bad and the chord test) */
static NODE_NOINLINE int32_t pose_rejected(struct module_node *node, const int32_t *fx)
{
    const int32_t *p = node->pose_p;
    int32_t bad = quat_xyz_to_rot_q30(fx[2], fx[3], fx[4], node->pose_rot);
    return bad || norm_exceeds(p[0], p[1], p[2], node->cfg->chord_max_q24) ||
           p[2] <= 0;
}

/* Fresh, paired, plausible pose sample -> q_meas and u_meas; 1 if measured now. The caller
 * holds the dynamic task masked; fx and raw are the calling context's scratch. */
static NODE_NOINLINE int32_t measure(struct module_node *node, uint32_t now_us, int32_t *fx, int32_t *raw)
{
    int32_t counter = measure_pair(node, now_us, fx, raw);
    int32_t hint;
    if (counter < 0) {
        return counter == MEASURE_NOW ? 1 : 0;
    }
    if (pose_rejected(node, fx)) {
        node->sensor_rejected += 1u;
        node->pose_counter = counter;
        node->flags_meas = FAULT_SENSOR;
        return 0;
    }
    hint = node->synced ? node->agent.q_cmd[1] : node->phi_hint;
    (void)cc_ik_q24(node->pose_p, node->pose_rot, hint, node->q_meas);
    node->phi_hint = node->q_meas[1];
    cc_strain_q24(node->q_meas[0], node->q_meas[1], node->q_meas[2],
                  node->cfg->dynamic.inv_length_q24, node->u_meas);
    node->pose_counter = counter;
    node->pose_measured_us = now_us;
    node->pose_measured_valid = 1;
    node->flags_meas = 0;
    if (!node->synced) {
        resync(node);
    }
    return 1;
}

int32_t node_fault_flags(const struct module_node *node)
{
    int32_t flags = node->flags_rx | node->flags_meas | node->flags_kin;
#if SOFTARM_GRAVITY_LAW
    if (node->grav_refused != GRAV_LOAD_OK) {
        flags |= FAULT_CONFIG; /* the gravity feed-forward refused the last plan */
    }
#endif
    if (dyn_saturated_steps(node) != node->saturated_seen) {
        flags |= FAULT_PRESSURE_SATURATED;
    }
    if (node->overruns != node->overruns_seen) {
        flags |= FAULT_LOOP_OVERRUN;
    }
    return flags;
}

/* --- tasks -------------------------------------------------------------------------------- */
static NODE_NOINLINE int32_t take_command(struct module_node *node)
{
    /* volatile reads: the receive interrupt may rewrite the command between them, and the
     * compiler must neither merge the two reads of cmd_seq nor move the others out */
    const volatile uint32_t *cmd_seq = &node->cmd_seq;
    uint32_t seq;
    int32_t mode;
    int32_t strategy;
    int32_t graph;
    do {
        seq = *cmd_seq;
        mode = *(const volatile int32_t *)&node->mode;
        strategy = *(const volatile int32_t *)&node->cmd_strategy;
        graph = *(const volatile int32_t *)&node->cmd_graph;
    } while ((seq & 1u) != 0u || seq != *cmd_seq);
    node->agent.strategy = strategy;
    node->agent.graph = graph;
    return mode;
}

static NODE_NOINLINE int32_t take_target(struct module_node *node)
{
    struct agent_state *st = &node->agent;
    const volatile uint32_t *target_seq = &node->target_seq;
    const volatile int32_t *target = node->target_q24;
    uint32_t seq;
    int32_t valid;
    do { /* volatile reads, as in take_command */
        seq = *target_seq;
        valid = *(const volatile int32_t *)&node->target_valid;
        st->target[0] = target[0];
        st->target[1] = target[1];
        st->target[2] = target[2];
    } while ((seq & 1u) != 0u || seq != *target_seq);
    return valid;
}

static NODE_NOINLINE int32_t take_reference(struct module_node *node, int32_t j)
{
    struct agent_state *st = &node->agent;
    const struct frame_codec *codec = rx_checker_codec(&node->arm_rx, node->slots->slot_ref[j]);
    const volatile uint32_t *seq = &node->ref_seq[j];
    const volatile uint8_t *adopted = node->ref_adopted[j];
    uint8_t frame[NODE_REF_BYTES];
    int32_t raw[CODEC_SIGNALS_MAX];
    int32_t fx[CODEC_SIGNALS_MAX];
    uint32_t begin;
    int32_t valid;
    int32_t k;
    do {
        begin = *seq;
        valid = *(const volatile uint8_t *)&node->ref_valid[j];
        for (k = 0; k < NODE_REF_BYTES; k++) {
            frame[k] = adopted[k];
        }
    } while ((begin & 1u) != 0u || begin != *seq);
    frame_codec_unpack(codec, frame, raw);
    frame_codec_to_fixed(codec, raw, fx);
    st->p_ref[3 * j] = fx[2];
    st->p_ref[3 * j + 1] = fx[3];
    st->p_ref[3 * j + 2] = fx[4];
    return valid;
}

/* Module j + 1's adopted reference into the agent if its frame is fresh and valid. */
static void gather_reference(struct module_node *node, int32_t j, uint32_t now_us)
{
    int32_t slot = node->slots->slot_ref[j];
    if (slot >= 0 && rx_checker_fresh(&node->arm_rx, &node->rx_store, slot, now_us)
        && node->ref_valid[j]) {
        if (take_reference(node, j)) {
            node->agent.p_ref_fresh[j] = 1u;
        }
    }
}

#if SOFTARM_GRAVITY_LAW
/* The gravity law: every other module's fresh tip into grav.tips_q24 (a late one keeps its
 * last value). Every module receives every ModuleTip frame already. */
static NODE_NOINLINE void gather_all_tips(struct module_node *node, uint32_t now_us)
{
    const struct rx_checker *rx = &node->arm_rx;
    const struct rx_store *store = &node->rx_store;
    int32_t *tips = node->grav.tips_q24;
    int32_t *fx = node->fx_kin;
    int32_t *raw = node->raw_kin;
    int32_t own = node->cfg->index - 1;
    int32_t j;
    for (j = 0; j < node->cfg->modules; j++) {
        int32_t slot = node->slots->slot_tip[j];
        if (j != own && slot >= 0 && rx_checker_fresh(rx, store, slot, now_us)) {
            (void)rx_checker_copy_slot(rx, store, slot, raw);
            frame_codec_to_fixed(rx_checker_codec(rx, slot), raw, fx);
            tips[3 * j] = fx[2];
            tips[3 * j + 1] = fx[3];
            tips[3 * j + 2] = fx[4];
        }
    }
}
#endif

/* Fresh neighbour tips, references, tracker and target into the agent (and, with the
 * gravity law, every module's tip into grav.tips_q24). */
static NODE_NOINLINE void gather(struct module_node *node, uint32_t now_us)
{
    const struct rx_checker *rx = &node->arm_rx;
    const struct rx_store *store = &node->rx_store;
    struct agent_state *st = &node->agent;
    const struct node_config *cfg = node->cfg;
    int32_t *fx = node->fx_kin;
    int32_t *raw = node->raw_kin;
    int32_t stale = 0;
    int32_t j;
    int32_t pos;
    int32_t rot;
    int32_t k;
    /* the neighbours only (the graph's degree, not N): no law reads another module's tip */
    for (k = next_neighbour(&cfg->agent, st->graph, 0); k <= cfg->modules;
         k = next_neighbour(&cfg->agent, st->graph, k)) {
        int32_t slot;
        int32_t fresh = 0;
        j = k - 1;
        slot = node->slots->slot_tip[j];
        if (slot >= 0 && rx_checker_fresh(rx, store, slot, now_us)) {
            (void)rx_checker_copy_slot(rx, store, slot, raw);
            frame_codec_to_fixed(rx_checker_codec(rx, slot), raw, fx);
            st->nbr_p[3 * j] = fx[2];
            st->nbr_p[3 * j + 1] = fx[3];
            st->nbr_p[3 * j + 2] = fx[4];
            fresh = 1;
        } else if (slot >= 0) {
            stale += 1;
        }
        st->nbr_fresh[j] = (uint8_t)fresh;
        gather_reference(node, j, now_us);
    }
    /* references: the leader's family model reads every module's, a follower its own */
    if (cfg->agent.is_leader) {
        for (j = 0; j < cfg->modules - 1; j++) {
            if (edge_weight_q24(&cfg->agent, st->graph, j + 1) == 0) {
                gather_reference(node, j, now_us);
            }
        }
    }
    gather_reference(node, cfg->agent.index - 1, now_us);
#if SOFTARM_GRAVITY_LAW
    if (gravity_law(node)) {
        gather_all_tips(node, now_us);
        if (cfg->agent.is_leader && cfg->agent.bias_w_q24 != 0) {
            /* the arm its plans describe, the own plan's tip included (agent: the bias); a
             * tip tip_geometry refuses (unreachable: the receive check bounds every tip by
             * s_max) leaves the bias held */
            int32_t *own = node->grav.tips_q24 + 3 * (cfg->modules - 1);
            cc_tip_q24(st->q_cmd[0], st->q_cmd[1], st->q_cmd[2], node->tip_p);
            own[0] = node->tip_p[0];
            own[1] = node->tip_p[1];
            own[2] = node->tip_p[2];
            st->plan_tip_fresh = plan_chain_tip(node->grav.tips_q24, cfg->modules,
                                                &node->grav.load, st->plan_tip) == GRAV_LOAD_OK;
        }
    }
#endif
    node->stale_neighbours = stale;
    if (stale) {
        node->flags_kin |= FAULT_NEIGHBOUR_STALE;
    } else {
        node->flags_kin &= ~FAULT_NEIGHBOUR_STALE;
    }
    if (!cfg->agent.is_leader) {
        return;
    }
    st->target_fresh = 0;
    if (node->slots->slot_target >= 0 && rx_checker_fresh(rx, store, node->slots->slot_target, now_us) &&
        node->target_valid) {
        st->target_fresh = take_target(node);
    }
    pos = node->slots->slot_tracker_pos;
    rot = node->slots->slot_tracker_rot;
    st->tip_fresh = 0;
    if (rx_checker_fresh(rx, store, pos, now_us) && rx_checker_fresh(rx, store, rot, now_us)) {
        /* both halves copied before anything is decided or stored (see measure) */
        int32_t counter = rx_checker_copy_slot(rx, store, pos, raw);
        int32_t x;
        int32_t y;
        int32_t z;
        frame_codec_to_fixed(rx_checker_codec(rx, pos), raw, fx);
        x = fx[2];
        y = fx[3];
        z = fx[4];
        if (rx_checker_copy_slot(rx, store, rot, raw) == counter) {
            node->tracker_counter = counter;
            st->tip[0] = x;
            st->tip[1] = y;
            st->tip[2] = z;
            frame_codec_to_fixed(rx_checker_codec(rx, rot), raw, fx);
            if (quat_xyz_to_rot_q30(fx[2], fx[3], fx[4], st->tip_rot) == 0) {
                st->tip_fresh = 1;
            }
        } else if (node->tracker_counter >= 0) {
            st->tip_fresh = 1; /* halves of different samples: the last matched pair holds */
        }
    }
    if (st->tip_fresh) {
        node->flags_kin &= ~FAULT_TRACKER_STALE;
    } else {
        node->flags_kin |= FAULT_TRACKER_STALE;
    }
}

#if SOFTARM_TOPOLOGY
/* int(e) dt per axis scaled by Gamma K_I old / new, rounded half away from zero and clamped
 * to the new bound, so that the integral load Gamma_i K_I int(e) dt carries across a change
 * of Gamma_i; a module that becomes the leader (Gamma K_I = 0) drops it (node.py,
 * _rescale_integrals; the configs' gamma_ki_q8 are >= 0, as DynamicConfig makes them) */
static void rescale_integrals(struct dynamic_state *st, const struct dynamic_config *old,
                              const struct dynamic_config *cfg)
{
    int32_t c;
    for (c = 0; c < DYN_AXES; c++) {
        int64_t num = mul_i32(st->integral_q30[c], old->gamma_ki_q8[c]);
        uint32_t den = (uint32_t)cfg->gamma_ki_q8[c];
        int32_t q = 0;
        if (den != 0u) {
            uint64_t mag = num < 0 ? 0u - (uint64_t)num : (uint64_t)num; /* < 2^62 */
            q = clamp(div_sat_u64_u32(mag + den / 2u, den, num < 0),
                      -cfg->integral_limit_q30[c], cfg->integral_limit_q30[c]);
        }
        st->integral_q30[c] = q;
    }
}

/* Carry out the announced topology (node.py, _change_topology: between two periods, with the
 * receive interrupts and the dynamic task masked): the node takes the image's entry for the
 * announced N (its configuration, slots and arm receive tables: Gamma_i = N - i, the role),
 * the receive store is re-laid out slot by slot (rx_checker_retable), the agent keeps what
 * the Python's _agent_for carries (the per-module data of the modules both arms have; the
 * step's intermediates start as at boot), the references of added modules start empty, and
 * the integrals are rescaled (eq. (14)) or, with the gravity law, its feed's tips of the
 * modules both arms have are kept (an added one straight) and its chain state restarts. A
 * module whose index is beyond N is not part of that arm: FAULT_CONFIG, topology kept; and
 * so is one whose image holds no entry for N (the binding builds an entry for every N the
 * run reaches, where the Python would re-form: docs/porting.md, "Topologies"). The table
 * holds the node's own N too (then the boot entry: a change back to it finds its tables). */
static NODE_NOINLINE void change_topology(struct module_node *node)
{
    const struct node_topologies *table = node->cfg->topologies;
    const struct node_config *old = node->cfg;
    const struct node_topology *to = NULL;
    struct agent_state *st = &node->agent;
    int32_t n = node->topo_pending_n;
    int32_t keep;
    int32_t k;
    node->topo_request = 0u;
    for (k = 0; table != NULL && k < table->count; k++) {
        if (table->entry[k].cfg->modules == n) {
            to = &table->entry[k];
        }
    }
    if (old->index > n || (to == NULL && n != old->modules)) {
        node->flags_rx = FAULT_CONFIG;
        return;
    }
    node->topo_version = node->topo_pending_version;
    if (to == NULL || n == old->modules) {
        return;
    }
    NODE_MASK_ALL();
    rx_checker_retable(&node->arm_rx, &node->rx_store, to->arm_tables);
    node->cfg = to->cfg;
    node->slots = to->slots;
    keep = n < old->modules ? n : old->modules;
    /* the step's intermediates as AgentState(N) has them, by agent.h's field order: p_own,
     * v, q_dot, q_dot_lead before free (1); err .. ik_out before q_star; q_iter; the step's
     * counts (tests/test_c_topology.py compares every field after each change) */
    memset(st->p_own, 0, offsetof(struct agent_state, free) - offsetof(struct agent_state, p_own));
    st->free[0] = 1;
    st->free[1] = 1;
    st->free[2] = 1;
    memset(st->err, 0, offsetof(struct agent_state, q_star) - offsetof(struct agent_state, err));
    memset(st->q_iter, 0, sizeof st->q_iter);
    st->used_neighbours = 0;
    st->leader_active = 0;
    st->saturated = 0;
#if SOFTARM_GRAVITY_LAW
    memset(st->plan_tip, 0, sizeof st->plan_tip);
    st->plan_tip_fresh = 0;
#endif
    for (k = keep; k < n; k++) { /* the added modules: no data yet */
        memset(&st->nbr_p[3 * k], 0, 3 * sizeof st->nbr_p[0]);
        memset(&st->p_ref[3 * k], 0, 3 * sizeof st->p_ref[0]);
        st->nbr_fresh[k] = 0u;
        st->p_ref_fresh[k] = 0u;
        memset(node->ref_adopted[k], 0, NODE_REF_BYTES);
        memset(node->ref_pending[k], 0, NODE_REF_BYTES);
        node->ref_valid[k] = 0u;
        node->ref_pending_flag[k] = 0u;
        node->ref_seq[k] = 0u;
    }
#if SOFTARM_GRAVITY_LAW
    if (gravity_law(node)) {
        /* no Gamma_i: its integrals carry over as they are */
        for (k = keep; k < n; k++) {
            node->grav.tips_q24[3 * k] = 0;
            node->grav.tips_q24[3 * k + 1] = 0;
            node->grav.tips_q24[3 * k + 2] = node->cfg->agent.module_len_q24;
        }
        memset(&node->grav.load, 0, sizeof node->grav.load);
    } else
#endif
    {
        rescale_integrals(&node->dyn.eq14, &old->dynamic, &node->cfg->dynamic);
    }
    node->flags_rx = 0;
    node->topo_changes += 1u;
    NODE_UNMASK_ALL();
}
#endif

static void send(const struct node_port *port, const struct tx_frame *tx)
{
    (void)port->can_send(port->ctx, (uint32_t)tx->can_id, tx->buf, tx->codec->length);
}

void node_kinematic_task(struct module_node *node, uint32_t now_us)
{
    struct agent_state *st = &node->agent;
    const struct node_config *cfg = node->cfg;
    int32_t mode;
    int32_t measured;
    int32_t command_fresh;
    int32_t j;
#if SOFTARM_TOPOLOGY
    if (node->topo_request) {
        change_topology(node);
        cfg = node->cfg;
    }
#endif
    mode = take_command(node);
    NODE_MASK_DYNAMIC();
    measured = measure(node, now_us, node->fx_kin, node->raw_kin);
    for (j = 0; j < 3; j++) {
        node->kin_pose_p[j] = node->pose_p[j];
        node->kin_q_meas[j] = node->q_meas[j];
    }
    NODE_UNMASK_DYNAMIC();
    if (!node->synced) {
        node->state = STATE_INIT;
        return;
    }
    if (measured && node->state != STATE_RUNNING && node->state != STATE_HOLD &&
        (node->state != STATE_FAULT ||
         (uint32_t)(now_us - node->fault_since_us) >= (uint32_t)cfg->resync_after_us)) {
        resync(node); /* stopped or long fault: the plan starts from where the module is */
    }
    if (measured) {
        int32_t *fx = node->tip_fx;
        if (cfg->planned) {
            st->q_meas[0] = st->q_cmd[0];
            st->q_meas[1] = st->q_cmd[1];
            st->q_meas[2] = st->q_cmd[2];
        }
        /* the leader on the leader-star graph shares its measured tip with eq. (14), whose
         * leader has no integral; the gravity law's leader realises its plan and shares it */
        if (cfg->planned && !(cfg->agent.is_leader && !gravity_law(node) &&
                              st->graph == GRAPH_LEADER_STAR)) {
            cc_tip_q24(st->q_cmd[0], st->q_cmd[1], st->q_cmd[2], node->tip_p);
            fx[2] = node->tip_p[0];
            fx[3] = node->tip_p[1];
            fx[4] = node->tip_p[2];
        } else {
            if (!cfg->planned) {
                st->q_meas[0] = node->kin_q_meas[0];
                st->q_meas[1] = node->kin_q_meas[1];
                st->q_meas[2] = node->kin_q_meas[2];
            }
            fx[2] = node->kin_pose_p[0];
            fx[3] = node->kin_pose_p[1];
            fx[4] = node->kin_pose_p[2];
        }
        if (tx_frame_encode(&node->tx_tip, fx)) {
            node->flags_kin |= FAULT_TIP_SATURATED;
        }
        send(&node->arm_port, &node->tx_tip);
    }
    gather(node, now_us);
    command_fresh = node->slots->slot_command >= 0 &&
                    rx_checker_fresh(&node->arm_rx, &node->rx_store, node->slots->slot_command, now_us);
    if (!command_fresh) {
        node->flags_kin |= FAULT_COMMAND_STALE;
    } else {
        node->flags_kin &= ~FAULT_COMMAND_STALE;
    }
    if (!measured || (node->flags_rx & FAULT_CONFIG)) {
        if (node->state != STATE_FAULT) {
            node->fault_since_us = now_us;
        }
        node->state = STATE_FAULT;
    } else if (!command_fresh) {
        if (mode == MODE_START) {
            node->state = STATE_HOLD;
        }
        if (node->state == STATE_INIT) {
            node->state = STATE_STOPPED;
        }
    } else if (mode == MODE_START) {
        node->state = STATE_RUNNING;
        node->has_run = 1u;
        agent_step(&cfg->agent, st);
        update_reference(node);
    } else if (mode == MODE_HOLD) {
        node->state = STATE_HOLD;
    } else {
        node->state = STATE_STOPPED;
    }
}

void node_dynamic_task(struct module_node *node, uint32_t now_us)
{
    const struct rx_checker *rx = &node->hil_rx;
    const struct rx_store *store = &node->rx_store;
    int32_t *fx = node->fx_dyn;
    int32_t *out = node->pressure_fx;
    int32_t measured;
    if (node->slots->slot_gravity >= 0 && rx_checker_fresh(rx, store, node->slots->slot_gravity, now_us)) {
        (void)rx_checker_copy_slot(rx, store, node->slots->slot_gravity, node->raw_dyn);
        frame_codec_to_fixed(rx_checker_codec(rx, node->slots->slot_gravity), node->raw_dyn, fx);
        node->gravity[0] = fx[2];
        node->gravity[1] = fx[3];
        node->gravity[2] = fx[4];
    }
    measured = measure(node, now_us, fx, node->raw_dyn);
    if (node->dyn_reset_request) {
        dyn_reset(node);
        node->dyn_reset_request = 0;
    }
    if (!node->synced) {
        return;
    }
    if (node->cfg->hot_join && !node->has_run) {
        dyn_reset(node);
        return; /* joining a running arm: the valves keep what they hold */
    }
    if (node->state == STATE_STOPPED || node->state == STATE_INIT) {
        int32_t bias = node->cfg->dynamic.p_bias_q16;
        out[2] = bias;
        out[3] = bias;
        out[4] = bias;
        dyn_reset(node);
    } else if (measured) {
        int32_t front = node->u_ref_front;
        const int32_t *pressure = node->dyn.eq14.pressure_kpa_q16;
#if SOFTARM_GRAVITY_LAW
        if (gravity_law(node)) {
            grav_step(&node->cfg->grav, &node->dyn.grav, node->u_ref_buf[front], node->u_meas,
                      node->gravity, node->grav.g_plan_buf[front], node->grav.gmat_buf[front]);
            pressure = node->dyn.grav.pressure_kpa_q16;
        } else
#endif
        {
            dyn_step(&node->cfg->dynamic, &node->dyn.eq14, node->u_ref_buf[front],
                     node->u_meas, node->gravity);
        }
        out[2] = pressure[0];
        out[3] = pressure[1];
        out[4] = pressure[2];
    }
    /* no fresh measurement: the last command is repeated (nothing integrates) */
    (void)tx_frame_encode(&node->tx_pressure, out);
    send(&node->hil_port, &node->tx_pressure);
}

void node_status_task(struct module_node *node, uint32_t now_us)
{
    int32_t *raw = node->status_raw;
    (void)now_us;
    raw[2] = node->state;
    raw[3] = node_fault_flags(node) & 0xFF;
    raw[4] = node->stale_neighbours;
    raw[5] = (int32_t)(rx_checker_rejected(&node->arm_rx) + rx_checker_rejected(&node->hil_rx) +
                       node->sensor_rejected + node->command_rejected);
    raw[6] = (int32_t)(node->arm_rx.lost + node->hil_rx.lost);
    raw[7] = (int32_t)node->overruns;
    raw[8] = node->cfg->boot_count;
    (void)tx_frame_pack(&node->tx_status, raw);
    send(&node->arm_port, &node->tx_status);
    node->flags_kin &= ~FAULT_TIP_SATURATED;
    node->overruns_seen = node->overruns;
    node->saturated_seen = dyn_saturated_steps(node);
}

void node_note_overrun(struct module_node *node)
{
    node->overruns += 1u;
}
