/* The kinematic agent A_i of one module: the C99 twin of firmware/agent.py (the laws (4), (9),
 * (10) with the default and the paper's leader law, the default-law Formation branch lock and
 * warm start, the planned leader). The law, step by step, is in the Python's module docstring
 * and docs/control_laws.md.
 *
 * One call of agent_step per kinematic period turns the inputs in struct agent_state (the own
 * measured q_meas, the neighbours' local tips nbr_p / nbr_fresh, the formation references
 * p_ref / p_ref_fresh, the tracker's world tip and orientation tip / tip_rot / tip_fresh, the
 * target / target_fresh, strategy and graph) into q_dot and the new command q_cmd. Every
 * public function of the Python has its C function of the same name and argument order, the
 * config first (const) and the state second; the Python's underscore helpers are static here
 * without the underscore (C reserves such names at file scope). agent_state_init is the twin of
 * AgentState(modules) (the C arrays always hold AGENT_N_MAX modules: the slots beyond
 * modules are zero, and no function touches them).
 *
 * Formats: q = [k, phi, s] Q24 (1/m, rad, m); positions, velocities, rates Q24 (m, m/s, 1/s,
 * rad/s); rotations Q30; gains Q24; damping terms Q30; q_rem in 2^-48 units; warm_done_sq and
 * warm_settle_sq Q48 (m^2 or normalised). struct agent_config holds AgentConfig's fields
 * (AgentConfig.__slots__, the same names): the floats of its __init__ stay in Python (the
 * config arrives here as integers). struct agent_state holds AgentState's fields in their
 * order but the scratch objects family and formation, which share the C-only union scratch
 * at its end (the family model's work space: intermediates, not state, never compared nor
 * copied by the binding), arrays sized for AGENT_N_MAX modules (2,412 bytes; nbr_p and
 * p_ref 768 each, scratch 276); the per-module
 * flags nbr_fresh and p_ref_fresh are uint8_t (0 stale, any other value fresh, as the
 * Python tests its ints for truth). hil_sim/cfirmware.py's copy_to_c / copy_from_c copy both
 * by field name. Static memory only, no float, no globals: every function is reentrant.
 *
 * Bit-exact with the Python (tests/test_c_agent.py) for every config AgentConfig builds and
 * every int32 state input (the per-module fresh flags: any byte), with these notes:
 *  - err, warm_done_sq and warm_settle_sq are int64_t: the Python's tip - target has 33 bits
 *    and the squared thresholds pass int32. Where the Python's ints pass 64 bits (the leader
 *    gain times N times a rate, c times a 64-neighbour sum, |q* - q| (N L, 1, 1/L) squared,
 *    the planner's step norm and its division) the C forms them exactly in 128 bits.
 *  - preconditions, as AgentConfig and agent_step keep them: 1 <= modules <= AGENT_N_MAX,
 *    1 <= index <= modules; k_max_q24 != INT32_MIN (its negation is the box's lower
 *    bound); rate_max_q24 and plan_step_q24 >= 0 (else the Python's scaled
 *    rates could leave int32: the C saturates); free entries 0 or 1 (the Python multiplies
 *    by them: C takes any nonzero as 1); |dt_q24| <= 2^24 / 25 (rate_hz >= 25), or
 *    |dt_q24| < 2^24 with q_cmd[1] within (-pi, pi] as integrate and the node keep it (else
 *    the Python's once-wrapped phi could leave int32: the C saturates).
 *  - the leader's Consensus / Bipartite family model at k or phi = INT32_MIN of its own q
 *    inherits family_jacobian.h's one difference (the mirrored member saturated).
 * edge_weight_q24 is exact for any int32 index, modules, graph and j; next_neighbour equals
 * the Python for 1 <= index <= modules <= AGENT_N_MAX and 0 <= j <= modules. strategy and graph take
 * any code, as the Python (an unknown graph acts as the leader star, an unknown strategy as
 * Consensus); index == modules is the leader.
 */
#ifndef SOFTARM_AGENT_H
#define SOFTARM_AGENT_H

#include <stdint.h>

#include "family_jacobian.h"
#include "flange_family.h"

/* The build option of the gravity-compensated law (issue 18): 1 builds the node's gravity
 * law (node.c: gravity_load.c's feed-forward, gravity_control.c's step) and the leader's
 * flange-chained family model it brings (flange_family.c, the config's flange flag); 0
 * builds eq. (14) and DESIGN.md's chain only, and a config must then select neither (the
 * binding refuses it). The host binding builds 1 (hil_sim/cfirmware.py); a product build
 * chooses: the 64-module leader's image with it does not fit the Cortex-M0+ targets of
 * issue 16 (32 KiB flash, 8 KiB of module state), the eq. (14) image does. */
#ifndef SOFTARM_GRAVITY_LAW
#define SOFTARM_GRAVITY_LAW 0
#endif

#define AGENT_N_MAX 64 /* modules of an arm (N_MAX) */
#define AGENT_PLAN_SEEDS 8 /* planner: seeds beside the own q (agent.py PLAN_SEEDS) */
#define AGENT_PLAN_ITERS 60 /* planner: Gauss-Newton iterations per seed (PLAN_ITERS) */
#define AGENT_MODULE_LENGTH_Q24 INT32_C(3439329) /* params.MODULE_LENGTH_M (0.205 m) in Q24 */

struct agent_config {
    int32_t modules;
    int32_t index;
    int32_t is_leader;
    int32_t law;
    int32_t dt_q24;
    int32_t coupling_q24;
    int32_t leader_gain_q24;
    int32_t damp_own_q30[3];
    int32_t leader_lam_sq_q30;
    int32_t leader_col_q24[3];
    int32_t leader_out_q24[3];
    int32_t leader_inv_len_q24;
    int32_t rate_max_q24[3];
    int32_t k_max_q24;
    int32_t s_min_q24;
    int32_t s_max_q24;
    int32_t phi_max_q24;
    int32_t arm_len_q24;
    int32_t inv_len_q24;
    int32_t warm_steps;
    int64_t warm_done_sq; /* Q48 */
    int64_t warm_settle_sq; /* Q48 m^2 */
    int32_t plan;
    int32_t plan_k0_q24;
    int32_t plan_step_q24;
    int32_t module_len_q24;
    /* the long-arm options of the leader (agent.py; SOFTARM_GRAVITY_LAW builds only: the
     * other builds act as with 0, and hil_sim/cnode.py refuses them there) */
    int32_t plan_steps; /* the min-jerk phase 1's periods; 0: K (q* - q_N) */
    int32_t plan_inv_t_q24; /* 1 / T [1/s] */
    int32_t bias_w_q24; /* 1 / tip_bias_tau_s [1/s]; 0: E = tip - target */
    int32_t bias_w2_q24; /* its square */
    int32_t follower_ik; /* 1: a Consensus / Bipartite follower tracks IK_pos of the neighbours' tip */
    int32_t flange; /* 1: the leader's family model chained at the flanges (flange_family.h;
                     * the Python's FlangeAgentConfig; SOFTARM_GRAVITY_LAW builds only),
                     * 0: DESIGN.md's chain */
};

/* The leader's family model's work space (the Python's AgentState.family / .formation
 * scratch objects): one of the two per call, never live across agent_step's calls, so they
 * share their bytes (276 on Cortex-M0+). Kept here rather than on family_jacobian.c's stack:
 * the family model is the kinematic task's deepest frame, under which the dynamic task and a
 * receive interrupt nest. */
union agent_scratch {
    struct family_scratch family;
    struct formation_scratch formation;
};

struct agent_state {
    int32_t strategy;
    int32_t graph;
    int32_t q_cmd[3];
    int32_t q_meas[3];
    int32_t nbr_p[3 * AGENT_N_MAX]; /* module j + 1 at [3 j .. 3 j + 2] */
    uint8_t nbr_fresh[AGENT_N_MAX]; /* flags: 0 stale, any other value fresh */
    int32_t p_ref[3 * AGENT_N_MAX];
    uint8_t p_ref_fresh[AGENT_N_MAX];
    int32_t tip[3];
    int32_t tip_rot[9];
    int32_t tip_fresh;
    int32_t target[3];
    int32_t target_fresh;
    int32_t p_own[3];
    int32_t v[3];
    int32_t q_dot[3];
    int32_t q_dot_lead[3];
    int32_t free[3];
    int64_t err[3]; /* tip - target: 33 bits */
    int32_t w[3];
    int32_t y[3];
    int32_t jfam[9];
    int32_t jn[9];
    int32_t tip_model[3];
    int32_t rot_own[9];
    int32_t rot_base[9];
    int32_t ik_in[3];
    int32_t ik_out[3];
    int32_t q_star[3];
    int32_t q_iter[3];
    int32_t q_rem[3];
    int32_t warm;
    int32_t warm_count;
    int32_t seen[7];
    int32_t used_neighbours;
    int32_t leader_active;
    int32_t saturated;
#if SOFTARM_GRAVITY_LAW /* the leader's long-arm options' state (agent.py) */
    int32_t q_start[3];
    int32_t plan_count;
    int32_t plan_tip[3]; /* input: the chain of the broadcast plans' tip (Q24 m) */
    int32_t plan_tip_fresh;
    int32_t bias[3]; /* Q24 m */
    int32_t bias_rate[3]; /* Q24 m/s */
    /* a Formation follower's reference ramp (agent.py, _formation_ramp): the offset it
     * started from and the one applied last (Q24 m), the 1-based number of its next period
     * (0: none running, the boot state: zero, so a boot image of a build without the law
     * writes no field of it) */
    int32_t ramp_from[3];
    int32_t ramp_d[3];
    int32_t ramp_next;
#endif
    union agent_scratch scratch; /* C only: the family model's work space (not state) */
#if SOFTARM_GRAVITY_LAW
    /* C only: the flange Formation model's (the Python's AgentState.flange_formation), apart
     * from the union so that the builds without the law keep its size and layout */
    struct flange_formation_scratch flange_formation;
#endif
};

void agent_state_init(struct agent_state *st, int32_t modules);
int32_t edge_weight_q24(const struct agent_config *cfg, int32_t graph, int32_t j);
int32_t next_neighbour(const struct agent_config *cfg, int32_t graph, int32_t j);
void collaborative_velocity(const struct agent_config *cfg, struct agent_state *st);
void leader_rates(const struct agent_config *cfg, struct agent_state *st);
void default_rates(const struct agent_config *cfg, struct agent_state *st, int32_t leader);
void limit_rates(const struct agent_config *cfg, struct agent_state *st);
void integrate(const struct agent_config *cfg, struct agent_state *st);
void paper_rates(const struct agent_config *cfg, struct agent_state *st, int32_t leader);
void formation_follower_rates(const struct agent_config *cfg, struct agent_state *st);
#if SOFTARM_GRAVITY_LAW
void consensus_ik_rates(const struct agent_config *cfg, struct agent_state *st);
#endif
void plan_leader(const struct agent_config *cfg, struct agent_state *st);
int32_t leader_phase1(const struct agent_config *cfg, struct agent_state *st);
#if SOFTARM_GRAVITY_LAW
void update_tip_bias(const struct agent_config *cfg, struct agent_state *st);
#endif
void agent_step(const struct agent_config *cfg, struct agent_state *st);

#endif
