/* Every function of firmware/c/agent.c on a pseudo-random stream, for a build under
 * -fsanitize=address,undefined (tests/test_c_agent.py, and tests/test_c_fixmath.py, which runs
 * every tests/c/sanitize_*.c): any overflow, shift out of range or bad access aborts with the
 * sanitizer's report. Each round draws a config (arms of 1..64 modules, mostly 1..8; any
 * index, the leader in a third; both laws; the gains, damping, limits and thresholds of every
 * magnitude within agent.h's preconditions; the planner in one round in sixteen on arms of at
 * most 4 modules) and a state (every field of every magnitude: uniform bits shifted right by
 * 0..31; k and phi of q_meas not INT32_MIN, family_jacobian.h's exception; strategy and graph
 * 0..3; flags mostly set; the seen values half the time the current ones), runs one function
 * chosen by the stream, then agent_step, and adds the return values and every state field to
 * a checksum (modulo 2^64), printed at the end; tests/test_c_agent.py draws the same stream
 * in Python and checks that the Python firmware gives the same sum. The first argument is the
 * number of rounds (default 20000). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "agent.h"
#include "fixmath.h"
#include "stream.h"

static int32_t next_not_min(void)
{
    int32_t v = next_value();
    return v == INT32_MIN ? v + 1 : v;
}

static int32_t next_positive(void) { return (int32_t)((uint32_t)next_value() & 0x7FFFFFFFu); }

static int32_t next_flag(void) { return next_u64() % 4u != 0u ? 1 : 0; }

static uint64_t sum_of_bytes(const uint8_t *v, int n)
{
    uint64_t sum = 0;
    int i;
    for (i = 0; i < n; i++) {
        sum += v[i];
    }
    return sum;
}

static void draw_config(struct agent_config *cfg)
{
    uint64_t wide = next_u64() % 8u;
    uint64_t role;
    uint64_t plan;
    int32_t v;
    memset(cfg, 0, sizeof *cfg);
    cfg->modules = 1 + (int32_t)(next_u64() % (wide == 0u ? 64u : 8u));
    role = next_u64() % 3u;
    cfg->index = role == 0u ? cfg->modules : 1 + (int32_t)(next_u64() % (uint64_t)cfg->modules);
    cfg->is_leader = cfg->index == cfg->modules ? 1 : 0;
    cfg->law = (int32_t)(next_u64() % 2u);
    cfg->dt_q24 = 1 + (int32_t)(next_u64() % (uint64_t)(Q24_ONE / 25));
    cfg->coupling_q24 = next_value();
    cfg->leader_gain_q24 = next_value();
    fill(cfg->damp_own_q30, 3);
    cfg->leader_lam_sq_q30 = next_value();
    fill(cfg->leader_col_q24, 3);
    fill(cfg->leader_out_q24, 3);
    cfg->leader_inv_len_q24 = next_value();
    cfg->rate_max_q24[0] = next_positive();
    cfg->rate_max_q24[1] = next_positive();
    cfg->rate_max_q24[2] = next_positive();
    cfg->k_max_q24 = next_positive();
    cfg->s_min_q24 = next_value();
    cfg->s_max_q24 = next_value();
    cfg->phi_max_q24 = PI_Q24;
    cfg->arm_len_q24 = next_value();
    cfg->inv_len_q24 = next_value();
    cfg->warm_steps = (int32_t)(next_u64() % 200u);
    v = next_value();
    cfg->warm_done_sq = (int64_t)v * v;
    v = next_value();
    cfg->warm_settle_sq = (int64_t)v * v;
    plan = next_u64() % 16u;
    cfg->plan = plan == 0u && cfg->modules <= 4 ? 1 : 0;
    cfg->plan_k0_q24 = next_value();
    cfg->plan_step_q24 = next_positive();
    cfg->module_len_q24 = next_value();
    cfg->plan_steps = (int32_t)(next_u64() % 300u);
    cfg->plan_inv_t_q24 = next_value();
    cfg->bias_w_q24 = next_u64() % 2u == 0u ? 0 : next_value();
    cfg->bias_w2_q24 = next_value();
    cfg->follower_ik = (int32_t)(next_u64() % 2u);
}

static void draw_state(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t n = cfg->modules;
    int32_t j;
    int c;
    memset(st, 0, sizeof *st);
    st->strategy = (int32_t)(next_u64() % 4u);
    st->graph = (int32_t)(next_u64() % 4u);
    fill(st->q_cmd, 3);
    st->q_meas[0] = next_not_min();
    st->q_meas[1] = next_not_min();
    st->q_meas[2] = next_value();
    fill(st->nbr_p, 3 * n);
    for (j = 0; j < n; j++) {
        st->nbr_fresh[j] = (uint8_t)next_flag();
    }
    fill(st->p_ref, 3 * n);
    for (j = 0; j < n; j++) {
        st->p_ref_fresh[j] = (uint8_t)next_flag();
    }
    fill(st->tip, 3);
    fill(st->tip_rot, 9);
    st->tip_fresh = next_flag();
    fill(st->target, 3);
    st->target_fresh = next_flag();
    fill(st->p_own, 3);
    fill(st->v, 3);
    fill(st->q_dot, 3);
    fill(st->q_dot_lead, 3);
    for (c = 0; c < 3; c++) {
        st->free[c] = (int32_t)(next_u64() & 1u);
    }
    for (c = 0; c < 3; c++) {
        int64_t a = next_value();
        st->err[c] = a - next_value();
    }
    fill(st->w, 3);
    fill(st->y, 3);
    fill(st->jfam, 9);
    fill(st->jn, 9);
    fill(st->tip_model, 3);
    fill(st->rot_own, 9);
    fill(st->rot_base, 9);
    fill(st->ik_in, 3);
    fill(st->ik_out, 3);
    fill(st->q_star, 3);
    fill(st->q_iter, 3);
    fill(st->q_rem, 3);
    st->warm = (int32_t)(next_u64() % 3u);
    st->warm_count = next_value();
    if (next_u64() % 2u == 0u) {
        memcpy(st->seen, st->target, sizeof st->target);
        memcpy(st->seen + 3, st->p_ref + 3 * (n - 1), 3 * sizeof st->seen[0]);
        st->seen[6] = st->strategy;
    } else {
        fill(st->seen, 7);
    }
    st->used_neighbours = next_value();
    st->leader_active = next_value();
    st->saturated = next_value();
    fill(st->q_start, 3);
    st->plan_count = next_value();
    fill(st->plan_tip, 3);
    st->plan_tip_fresh = next_flag();
    fill(st->bias, 3);
    fill(st->bias_rate, 3);
    fill(st->ramp_from, 3);
    fill(st->ramp_d, 3);
    st->ramp_next = next_value();
}

static uint64_t state_sum(const struct agent_state *st)
{
    uint64_t sum = (uint64_t)st->strategy + (uint64_t)st->graph;
    int c;
    sum += sum_of(st->q_cmd, 3) + sum_of(st->q_meas, 3);
    sum += sum_of(st->nbr_p, 3 * AGENT_N_MAX) + sum_of_bytes(st->nbr_fresh, AGENT_N_MAX);
    sum += sum_of(st->p_ref, 3 * AGENT_N_MAX) + sum_of_bytes(st->p_ref_fresh, AGENT_N_MAX);
    sum += sum_of(st->tip, 3) + sum_of(st->tip_rot, 9) + (uint64_t)st->tip_fresh;
    sum += sum_of(st->target, 3) + (uint64_t)st->target_fresh;
    sum += sum_of(st->p_own, 3) + sum_of(st->v, 3) + sum_of(st->q_dot, 3);
    sum += sum_of(st->q_dot_lead, 3) + sum_of(st->free, 3);
    for (c = 0; c < 3; c++) {
        sum += (uint64_t)st->err[c];
    }
    sum += sum_of(st->w, 3) + sum_of(st->y, 3) + sum_of(st->jfam, 9) + sum_of(st->jn, 9);
    sum += sum_of(st->tip_model, 3) + sum_of(st->rot_own, 9) + sum_of(st->rot_base, 9);
    sum += sum_of(st->ik_in, 3) + sum_of(st->ik_out, 3) + sum_of(st->q_star, 3);
    sum += sum_of(st->q_iter, 3) + sum_of(st->q_rem, 3);
    sum += (uint64_t)st->warm + (uint64_t)st->warm_count + sum_of(st->seen, 7);
    sum += (uint64_t)st->used_neighbours + (uint64_t)st->leader_active;
    sum += (uint64_t)st->saturated + sum_of(st->q_start, 3) + (uint64_t)st->plan_count;
    sum += sum_of(st->plan_tip, 3) + (uint64_t)st->plan_tip_fresh;
    sum += sum_of(st->bias, 3) + sum_of(st->bias_rate, 3);
    sum += sum_of(st->ramp_from, 3) + sum_of(st->ramp_d, 3) + (uint64_t)st->ramp_next;
    return sum;
}

int main(int argc, char **argv)
{
    long rounds = argc > 1 ? strtol(argv[1], NULL, 10) : 20000L;
    long n;
    uint64_t sum = 0;
    struct agent_config cfg;
    struct agent_state st;
    for (n = 0; n < rounds; n++) {
        uint64_t which;
        int32_t leader;
        draw_config(&cfg);
        draw_state(&cfg, &st);
        which = next_u64() % 12u;
        leader = (int32_t)(next_u64() & 1u);
        switch (which) {
        case 0: {
            int32_t graph = next_value();
            sum += (uint64_t)edge_weight_q24(&cfg, graph, next_value());
            break;
        }
        case 1:
            collaborative_velocity(&cfg, &st);
            break;
        case 2:
            leader_rates(&cfg, &st);
            break;
        case 3:
            default_rates(&cfg, &st, leader);
            break;
        case 4:
            limit_rates(&cfg, &st);
            break;
        case 5:
            integrate(&cfg, &st);
            break;
        case 6:
            paper_rates(&cfg, &st, leader);
            break;
        case 7:
            formation_follower_rates(&cfg, &st);
            break;
        case 8:
            if (cfg.modules <= 4) {
                plan_leader(&cfg, &st);
            }
            break;
        case 9:
            sum += (uint64_t)leader_phase1(&cfg, &st);
            break;
        case 10:
            agent_step(&cfg, &st);
            break;
        default:
            agent_state_init(&st, cfg.modules);
            break;
        }
        sum += state_sum(&st);
        agent_step(&cfg, &st);
        sum += state_sum(&st);
    }
    printf("%llu\n", (unsigned long long)sum);
    return 0;
}
