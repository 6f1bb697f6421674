/* The kinematic agent: see agent.h and firmware/agent.py (the reference, with the law). */
#include "agent.h"

#include <string.h>

#include "cc_kinematics.h"
#include "commands.h"
#include "family_jacobian.h"
#include "fixmath.h"
#include "flange_family.h"
#include "linalg3.h"
#include "wide.h"

#define R24 INT64_C(8388608)
#define R30 INT64_C(536870912)

/* a law's int64 sections in leaf frames of their own, so that the deep calls (the DLS
 * solves, the family model, the inverse kinematics) run under small frames: each such helper
 * is a section of the Python function it is named after (the Python lines in its comment) */
#if defined(__GNUC__)
#define AGENT_NOINLINE __attribute__((noinline))
#define AGENT_INLINE inline __attribute__((always_inline))
#else
#define AGENT_NOINLINE
#define AGENT_INLINE inline
#endif

/* --- exact wide arithmetic ---------------------------------------------------------------
 * The Python's ints are unbounded; inside the configuration box every intermediate fits
 * int64 (the fast paths), but whole-range inputs and gains pass 64 bits in a few products:
 * those are formed in 128 bits with wide.h's helpers (C99 has no wider type). */
/* fixmath's wrap_angle_q24 on int64 (a difference of two int32 angles has 33 bits) */
static int32_t wrap_angle_i64(int64_t a)
{
    if (fits_bits(a, 31)) {
        return wrap_angle_q24((int32_t)a);
    }
    while (a > PI_Q24) {
        a -= 2 * (int64_t)PI_Q24;
    }
    while (a <= -(int64_t)PI_Q24) {
        a += 2 * (int64_t)PI_Q24;
    }
    return (int32_t)a;
}

/* fixmath's clamp for an int64 x and int64 limits (the Python's clamp of any int) */
static int64_t clamp_i64(int64_t x, int64_t lo, int64_t hi)
{
    if (x < lo) {
        return lo;
    }
    if (x > hi) {
        return hi;
    }
    return x;
}

/* out = M^T v (linalg3's mat3t_vec_q30_q24) for v of 33 bits: each product |m e| < 2^63,
 * their sum (up to 3 2^63, as the Python's ints form it) taken as high and low parts */
static void mat3t_vec_q30_wide(const int32_t m9[9], const int64_t v3[3], int32_t out3[3])
{
    int32_t narrow[3];
    int c;
    if (fits_bits(v3[0], 31) && fits_bits(v3[1], 31) && fits_bits(v3[2], 31)) {
        narrow[0] = (int32_t)v3[0];
        narrow[1] = (int32_t)v3[1];
        narrow[2] = (int32_t)v3[2];
        mat3t_vec_q30_q24(m9, narrow, out3);
        return;
    }
    for (c = 0; c < 3; c++) {
        int64_t mask = (INT64_C(1) << 30) - 1;
        int64_t p0 = m9[c] * v3[0];
        int64_t p1 = m9[3 + c] * v3[1];
        int64_t p2 = m9[6 + c] * v3[2];
        int64_t high = (p0 >> 30) + (p1 >> 30) + (p2 >> 30);
        int64_t low = (p0 & mask) + (p1 & mask) + (p2 & mask) + R30;
        out3[c] = sat32(high + (low >> 30));
    }
}

/* --- the agent --------------------------------------------------------------------------- */

void agent_state_init(struct agent_state *st, int32_t modules)
{
    (void)modules; /* the Python sizes its lists by it; the C arrays hold AGENT_N_MAX */
    memset(st, 0, sizeof *st);
    st->strategy = STRATEGY_CONSENSUS;
    st->graph = GRAPH_LEADER_STAR;
    st->q_cmd[2] = AGENT_MODULE_LENGTH_Q24;
    st->q_meas[2] = AGENT_MODULE_LENGTH_Q24;
    st->tip_rot[0] = Q30_ONE;
    st->tip_rot[4] = Q30_ONE;
    st->tip_rot[8] = Q30_ONE;
    st->free[0] = 1;
    st->free[1] = 1;
    st->free[2] = 1;
    st->warm = 1;
}

int32_t edge_weight_q24(const struct agent_config *cfg, int32_t graph, int32_t j)
{
    int32_t i = cfg->index;
    int32_t n = cfg->modules;
    if (j == i || n < 2) {
        return 0;
    }
    if (graph == GRAPH_PATH) {
        if ((int64_t)j == (int64_t)i - 1 || (int64_t)j == (int64_t)i + 1) {
            return Q24_ONE;
        }
        return 0;
    }
    if (graph == GRAPH_ALL_TO_ALL) {
        return div_q(1, n - 1, 24);
    }
    if (i != n && j == n) { /* star: followers hear the leader only */
        return Q24_ONE;
    }
    return 0;
}

/* The smallest module k > j with a_ik != 0, or modules + 1 if none: a loop over the
 * neighbours costs the agent's degree (2 on the path, 1 on the star), not the module count. */
int32_t next_neighbour(const struct agent_config *cfg, int32_t graph, int32_t j)
{
    int32_t i = cfg->index;
    int32_t n = cfg->modules;
    int32_t k;
    if (n < 2) {
        return n + 1;
    }
    if (graph == GRAPH_PATH) {
        if (j < i - 1) {
            return i - 1;
        }
        if (j < i + 1 && i + 1 <= n) {
            return i + 1;
        }
        return n + 1;
    }
    if (graph == GRAPH_ALL_TO_ALL) {
        k = j + 1;
        if (k == i) {
            k++;
        }
        return k > n ? n + 1 : k;
    }
    if (i != n && j < n) { /* star: followers hear the leader only */
        return n;
    }
    return n + 1;
}

/* Bounds: |e| <= 2^33 (two differences of int32), a <= 2^24, so a e < 2^58 and the sums of
 * up to 64 terms stay below 2^40; c v (c int32) passes int64 and goes through mul_shr. */
void collaborative_velocity(const struct agent_config *cfg, struct agent_state *st)
{
    int64_t vx = 0;
    int64_t vy = 0;
    int64_t vz = 0;
    int32_t used = 0;
    int32_t i = cfg->index;
    int formation = st->strategy == STRATEGY_FORMATION;
    int32_t j;
    for (j = next_neighbour(cfg, st->graph, 0); j <= cfg->modules;
         j = next_neighbour(cfg, st->graph, j)) {
        int32_t a = edge_weight_q24(cfg, st->graph, j);
        int32_t slot = j - 1;
        if (st->nbr_fresh[slot] != 0) {
            const int32_t *p = st->nbr_p + 3 * slot;
            int64_t ex = (int64_t)st->p_own[0] - p[0];
            int64_t ey = st->p_own[1];
            int64_t ez = (int64_t)st->p_own[2] - p[2];
            if (st->strategy == STRATEGY_BIPARTITE && ((uint32_t)(i - j) & 1u) != 0u) {
                ey += p[1];
            } else {
                ey -= p[1];
            }
            if (formation) {
                const int32_t *me = st->p_ref + 3 * (i - 1);
                const int32_t *other = st->p_ref + 3 * slot;
                ex -= (int64_t)me[0] - other[0];
                ey -= (int64_t)me[1] - other[1];
                ez -= (int64_t)me[2] - other[2];
            }
            vx -= (a * ex + R24) >> 24;
            vy -= (a * ey + R24) >> 24;
            vz -= (a * ez + R24) >> 24;
            used++;
        }
    }
    st->v[0] = sat32(mul_shr(cfg->coupling_q24, vx, 24));
    st->v[1] = sat32(mul_shr(cfg->coupling_q24, vy, 24));
    st->v[2] = sat32(mul_shr(cfg->coupling_q24, vz, 24));
    st->used_neighbours = used;
}

/* the leader's family model at q = (k, phi, s): st->jfam (Q24) and st->tip_model (Q24 m);
 * inlined into its small callers (its stacked arguments in their frames, no frame between) */
static AGENT_INLINE void family_model(const struct agent_config *cfg, struct agent_state *st, int32_t k, int32_t phi, int32_t s)
{
#if SOFTARM_GRAVITY_LAW
    if (st->strategy == STRATEGY_FORMATION && cfg->flange) {
        /* a refused member tip (unreachable: the references' receive check bounds them)
         * leaves tip_model / jfam as far as they got */
        (void)flange_formation_family_q24(k, phi, s, cfg->modules, st->p_ref,
                                          &st->flange_formation, st->jfam,
                                          st->tip_model);
        return;
    }
#endif
    if (st->strategy == STRATEGY_FORMATION) {
        formation_family_jacobian_q24(k, phi, s, cfg->modules, st->p_ref, cfg->damp_own_q30,
                                      &st->scratch.formation, st->jfam, st->tip_model);
#if SOFTARM_GRAVITY_LAW
    } else if (cfg->flange) {
        flange_family_jacobian_q24(k, phi, s, cfg->modules,
                                   st->strategy == STRATEGY_BIPARTITE ? 1 : 0,
                                   &st->scratch.family, st->jfam, st->tip_model);
#endif
    } else {
        family_jacobian_q24(k, phi, s, cfg->modules,
                            st->strategy == STRATEGY_BIPARTITE ? 1 : 0, &st->scratch.family,
                            st->jfam, st->tip_model);
    }
}

/* leader_rates' scaled Jacobian and error (agent.py, leader_rates: the first while loop) */
static AGENT_NOINLINE void leader_inputs(const struct agent_config *cfg, struct agent_state *st)
{
    int row;
    for (row = 0; row < 3; row++) {
        int col;
        for (col = 0; col < 3; col++) {
            int64_t m = st->free[col] != 0 ? st->jfam[3 * row + col] : 0;
            st->jn[3 * row + col] = sat32((m * cfg->leader_col_q24[col] + R24) >> 24);
        }
#if SOFTARM_GRAVITY_LAW
        st->err[row] = cfg->bias_w_q24 != 0 && (cfg->flange != 0 || st->strategy != STRATEGY_FORMATION)
            ? (int64_t)st->tip_model[row] + st->bias[row] - st->target[row]
            : (int64_t)st->tip[row] - st->target[row];
#else
        st->err[row] = (int64_t)st->tip[row] - st->target[row];
#endif
        st->w[row] = sat32(mul_shr(st->err[row], cfg->leader_inv_len_q24, 24));
    }
}

/* leader_rates' masked output (agent.py, leader_rates: the last while loop) */
static AGENT_NOINLINE void leader_outputs(const struct agent_config *cfg, struct agent_state *st)
{
    int row;
    for (row = 0; row < 3; row++) {
        int32_t rate = sat32(((int64_t)st->y[row] * cfg->leader_out_q24[row] + R24) >> 24);
        st->q_dot_lead[row] = st->free[row] != 0 ? rate : 0;
    }
}

void leader_rates(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *q = st->q_meas;
    family_model(cfg, st, q[0], q[1], q[2]);
    leader_inputs(cfg, st);
    dls3_solve_q24(st->jn, cfg->leader_lam_sq_q30, st->w, st->y);
    leader_outputs(cfg, st);
}

/* default_rates' leader correction q_dot -= gain q_dot_lead (agent.py, default_rates: the
 * lines after leader_rates) */
static AGENT_NOINLINE void lead_correction(const struct agent_config *cfg, struct agent_state *st)
{
    int64_t gain = cfg->leader_gain_q24;
    int c;
    if (st->graph != GRAPH_LEADER_STAR) {
        gain *= cfg->modules; /* < 2^37 */
    }
    for (c = 0; c < 3; c++) {
        st->q_dot[c] = sat32((int64_t)st->q_dot[c] - mul_shr(gain, st->q_dot_lead[c], 24));
    }
}

void default_rates(const struct agent_config *cfg, struct agent_state *st, int32_t leader)
{
    const int32_t *q = st->q_meas;
    cc_dls_solve_q24(q[0], q[1], q[2], cfg->damp_own_q30, st->v, st->q_dot, st->free);
    if (leader != 0) {
        leader_rates(cfg, st);
        lead_correction(cfg, st);
    }
}

/* freeze (st->free[c] = 0) every coordinate at its limit that q_dot pushes outwards */
static int32_t pushed_out(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t frozen = 0;
    const int32_t *q = st->q_meas;
    if ((q[0] >= cfg->k_max_q24 && st->q_dot[0] > 0)
        || (q[0] <= -(int64_t)cfg->k_max_q24 && st->q_dot[0] < 0)) {
        st->free[0] = 0;
        frozen = 1;
    }
    if ((q[2] >= cfg->s_max_q24 && st->q_dot[2] > 0)
        || (q[2] <= cfg->s_min_q24 && st->q_dot[2] < 0)) {
        st->free[2] = 0;
        frozen = 1;
    }
    return frozen;
}

void limit_rates(const struct agent_config *cfg, struct agent_state *st)
{
    int worst = -1;
    int c;
    for (c = 0; c < 3; c++) {
        int32_t mag = abs_sat(st->q_dot[c]);
        if (mag > cfg->rate_max_q24[c]) {
            /* compare mag / limit with the current worst ratio without dividing */
            if (worst < 0) {
                worst = c;
            } else if ((int64_t)mag * cfg->rate_max_q24[worst]
                       > (int64_t)abs_sat(st->q_dot[worst]) * cfg->rate_max_q24[c]) {
                worst = c;
            }
        }
    }
    st->saturated = 0;
    if (worst >= 0) {
        int32_t factor = div_q(cfg->rate_max_q24[worst], abs_sat(st->q_dot[worst]), 30);
        for (c = 0; c < 3; c++) {
            /* factor <= 2^30 for rate_max >= 0: |result| <= |q_dot| (sat32 only beyond) */
            st->q_dot[c] = sat32(((int64_t)st->q_dot[c] * factor + R30) >> 30);
        }
        st->saturated = 1;
    }
}

/* rounded Q24 increment dt q_dot[c]; the rounding remainder (in [-2^23, 2^23), 2^-48 units)
 * is carried into the next period. |acc| <= 2^62 + 2^31: no overflow. */
static int64_t increment(struct agent_state *st, int32_t dt_q24, int c)
{
    int64_t acc = (int64_t)dt_q24 * st->q_dot[c] + st->q_rem[c];
    int64_t inc = (acc + R24) >> 24;
    st->q_rem[c] = (int32_t)(acc - inc * Q24_ONE);
    return inc;
}

void integrate(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t dt = cfg->dt_q24;
    int64_t k = st->q_cmd[0] + increment(st, dt, 0);
    int64_t phi = st->q_cmd[1] + increment(st, dt, 1);
    int64_t s = st->q_cmd[2] + increment(st, dt, 2);
    if (phi > PI_Q24) {
        phi -= 2 * (int64_t)PI_Q24;
    } else if (phi <= -(int64_t)PI_Q24) {
        phi += 2 * (int64_t)PI_Q24;
    }
    st->q_cmd[0] = sat32(clamp_i64(k, -(int64_t)cfg->k_max_q24, cfg->k_max_q24));
    st->q_cmd[1] = sat32(phi); /* int32 under agent.h's precondition */
    st->q_cmd[2] = sat32(clamp_i64(s, cfg->s_min_q24, cfg->s_max_q24));
}

static void transpose_in_place(int32_t m9[9])
{
    int32_t t = m9[1];
    m9[1] = m9[3];
    m9[3] = t;
    t = m9[2];
    m9[2] = m9[6];
    m9[6] = t;
    t = m9[5];
    m9[5] = m9[7];
    m9[7] = t;
}

/* paper_rates' leader term v -= K_p R^T E, R = R_tip R(q_N)^T (agent.py, paper_rates: the
 * body of "if leader") */
static AGENT_NOINLINE void paper_leader_velocity(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *q = st->q_meas;
    int c;
    cc_rotation_q30(q[0], q[1], q[2], st->rot_own);
    transpose_in_place(st->rot_own);
    mat3_mul_q30_qn(st->tip_rot, st->rot_own, st->rot_base);
    st->err[0] = (int64_t)st->tip[0] - st->target[0];
    st->err[1] = (int64_t)st->tip[1] - st->target[1];
    st->err[2] = (int64_t)st->tip[2] - st->target[2];
    mat3t_vec_q30_wide(st->rot_base, st->err, st->w);
    for (c = 0; c < 3; c++) {
        st->v[c] = sat32((int64_t)st->v[c]
                         - (((int64_t)cfg->leader_gain_q24 * st->w[c] + R24) >> 24));
    }
}

void paper_rates(const struct agent_config *cfg, struct agent_state *st, int32_t leader)
{
    const int32_t *q = st->q_meas;
    if (leader != 0) {
        paper_leader_velocity(cfg, st);
    }
    cc_dls_solve_q24(q[0], q[1], q[2], cfg->damp_own_q30, st->v, st->q_dot, st->free);
}

/* st->q_dot = gain (st->q_star - st->q_meas), phi difference wrapped (Q24) */
static void toward_q_star(struct agent_state *st, int32_t gain_q24)
{
    const int32_t *q = st->q_meas;
    int32_t dphi = wrap_angle_i64((int64_t)st->q_star[1] - q[1]);
    st->q_dot[0] = sat32(mul_shr(gain_q24, (int64_t)st->q_star[0] - q[0], 24));
    st->q_dot[1] = sat32(((int64_t)gain_q24 * dphi + R24) >> 24);
    st->q_dot[2] = sat32(mul_shr(gain_q24, (int64_t)st->q_star[2] - q[2], 24));
}

/* agent.py, _consensus_point: st->ik_in = the tip the fresh neighbours imply (Formation:
 * sum a (p_j + z_ij) / sum a; otherwise sum a w_ij p_j / sum a, w_ij mirroring y at odd graph
 * distance for Bipartite); 0 (ik_in untouched) if none is fresh. Bounds: the sums (|.| <=
 * 2^33 + 2^31 each, a <= 2^24) stay below 2^41; their quotient by sum a goes through
 * div_q_i64 (the shifted dividend passes 64 bits). */
static AGENT_INLINE int32_t consensus_point(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t i = cfg->index - 1;
    const int32_t *mine = st->p_ref + 3 * i;
    int formation = st->strategy == STRATEGY_FORMATION;
    int mirror = st->strategy == STRATEGY_BIPARTITE;
    int64_t ax = 0;
    int64_t ay = 0;
    int64_t az = 0;
    int64_t asum = 0;
    int32_t k;
    for (k = next_neighbour(cfg, st->graph, 0); k <= cfg->modules;
         k = next_neighbour(cfg, st->graph, k)) {
        int32_t a = edge_weight_q24(cfg, st->graph, k);
        int32_t j = k - 1;
        if (st->nbr_fresh[j] != 0) {
            const int32_t *p = st->nbr_p + 3 * j;
            int64_t px = p[0];
            int64_t py = p[1];
            int64_t pz = p[2];
            if (formation) {
                const int32_t *ref = st->p_ref + 3 * j;
                px += (int64_t)mine[0] - ref[0];
                py += (int64_t)mine[1] - ref[1];
                pz += (int64_t)mine[2] - ref[2];
            } else if (mirror && ((i - j) & 1) != 0) {
                py = -py;
            }
            ax += (a * px + R24) >> 24;
            ay += (a * py + R24) >> 24;
            az += (a * pz + R24) >> 24;
            asum += a;
        }
    }
    if (asum == 0) {
        return 0;
    }
    if (asum == Q24_ONE) {
        st->ik_in[0] = sat32(ax);
        st->ik_in[1] = sat32(ay);
        st->ik_in[2] = sat32(az);
    } else {
        st->ik_in[0] = div_q_i64(ax, asum, 24);
        st->ik_in[1] = div_q_i64(ay, asum, 24);
        st->ik_in[2] = div_q_i64(az, asum, 24);
    }
    return 1;
}

#if SOFTARM_GRAVITY_LAW
/* agent.py, _min_jerk_frac: s(u) = 10 u^3 - 15 u^4 + 6 u^5, u in [0, 1] (Q24 both) */
static int64_t min_jerk_frac(int64_t u)
{
    int64_t u2 = (u * u + R24) >> 24;
    return ((((u2 * u + R24) >> 24) * (10 * Q24_ONE - 15 * u + 6 * u2)) + R24) >> 24;
}

/* agent.py, _rearm_formation_ramp: a Formation follower's ramp restarts from the offset it
 * applied last when its own reference changes, from 0 when the strategy does */
static void rearm_formation_ramp(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *own = st->p_ref + 3 * (cfg->index - 1);
    int changed = 0;
    int other;
    int c;
    for (c = 0; c < 3; c++) {
        if (st->seen[3 + c] != own[c]) {
            changed = 1;
        }
        st->seen[3 + c] = own[c];
    }
    other = st->seen[6] != st->strategy;
    st->seen[6] = st->strategy;
    if (changed || other) {
        for (c = 0; c < 3; c++) {
            st->ramp_from[c] = other ? 0 : st->ramp_d[c];
        }
        st->ramp_next = 1;
    }
}

/* agent.py, _formation_ramp: st->ik_in = p* with its formation offset d = p_ref_i -
 * sum a p_ref_j / sum a (st->w) ramped as d_0 + (d - d_0) s(u) along the leader's min-jerk
 * path, u = (ramp_next - 1) / plan_steps; st->ramp_d the offset applied. Bounds as
 * consensus_point's: the sums below 2^41, frac (d - d_0) below 2^57. */
static void formation_ramp(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t i = cfg->index - 1;
    const int32_t *mine = st->p_ref + 3 * i;
    int64_t o[3] = {0, 0, 0};
    int64_t asum = 0;
    int32_t n = st->ramp_next;
    int running = n >= 1 && n <= cfg->plan_steps;
    int64_t frac = running ? min_jerk_frac(div_q(n - 1, cfg->plan_steps, 24)) : 0;
    int32_t k;
    int c;
    for (k = next_neighbour(cfg, st->graph, 0); k <= cfg->modules;
         k = next_neighbour(cfg, st->graph, k)) {
        int32_t j = k - 1;
        if (st->nbr_fresh[j] != 0) {
            int64_t a = edge_weight_q24(cfg, st->graph, k);
            const int32_t *ref = st->p_ref + 3 * j;
            for (c = 0; c < 3; c++) {
                o[c] += (a * ((int64_t)mine[c] - ref[c]) + R24) >> 24;
            }
            asum += a;
        }
    }
    for (c = 0; c < 3; c++) {
        int64_t d;
        st->w[c] = asum == Q24_ONE ? sat32(o[c]) : div_q_i64(o[c], asum, 24);
        d = st->w[c];
        if (running) {
            d = (int64_t)st->ramp_from[c] + ((frac * (d - st->ramp_from[c]) + R24) >> 24);
            st->ik_in[c] = sat32((int64_t)st->ik_in[c] - st->w[c] + d);
        }
        st->ramp_d[c] = sat32(d);
    }
    if (running) {
        st->ramp_next = n < cfg->plan_steps ? n + 1 : 0;
    }
}
#endif

void formation_follower_rates(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t hint;
#if SOFTARM_GRAVITY_LAW
    if (cfg->plan_steps != 0) {
        rearm_formation_ramp(cfg, st);
    }
#endif
    if (consensus_point(cfg, st) == 0) {
        st->q_dot[0] = 0;
        st->q_dot[1] = 0;
        st->q_dot[2] = 0;
        return;
    }
#if SOFTARM_GRAVITY_LAW
    if (cfg->plan_steps != 0) {
        formation_ramp(cfg, st);
    }
#endif
    hint = branch_hint_q24(st->p_ref, cfg->index - 1, st->q_star, st->ik_out);
    cc_ik_position_q24(st->ik_in, hint, st->q_star);
    toward_q_star(st, cfg->coupling_q24);
}

#if SOFTARM_GRAVITY_LAW
/* agent.py, consensus_ik_rates: q_dot = c (IK_pos(p*) - q_i) on the branch nearest the own
 * phi; hold without a fresh neighbour */
void consensus_ik_rates(const struct agent_config *cfg, struct agent_state *st)
{
    if (consensus_point(cfg, st) == 0) {
        st->q_dot[0] = 0;
        st->q_dot[1] = 0;
        st->q_dot[2] = 0;
        return;
    }
    cc_ik_position_q24(st->ik_in, st->q_meas[1], st->q_star);
    toward_q_star(st, cfg->coupling_q24);
}
#endif

/* re-arm the leader's warm start when the target, its own reference or the strategy change */
static void rearm_warm_start(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *own = st->p_ref + 3 * (cfg->modules - 1);
    int changed = 0;
    int c;
    for (c = 0; c < 3; c++) {
        if (st->seen[c] != st->target[c] || st->seen[3 + c] != own[c]) {
            changed = 1;
        }
        st->seen[c] = st->target[c];
        st->seen[3 + c] = own[c];
    }
    if (st->seen[6] != st->strategy) {
        changed = 1;
    }
    st->seen[6] = st->strategy;
    if (changed) {
        st->warm = 2;
        st->warm_count = 0;
    }
}

/* |tip_model - target|^2 (Q48 m^2) of the last family_model call, exact (up to 3 2^64); a
 * frame of its own beside the family model's */
static AGENT_NOINLINE wide_t model_residual_sq(const struct agent_state *st)
{
    return sum_sq3((int64_t)st->tip_model[0] - st->target[0],
                   (int64_t)st->tip_model[1] - st->target[1],
                   (int64_t)st->tip_model[2] - st->target[2]);
}

/* _plan_descend's scaled Jacobian and residual of one step (agent.py, _plan_descend: the
 * first inner while loop) */
static AGENT_NOINLINE void plan_inputs(const struct agent_config *cfg, struct agent_state *st)
{
    int row;
    for (row = 0; row < 3; row++) {
        int col;
        for (col = 0; col < 3; col++) {
            st->jn[3 * row + col] = sat32(
                ((int64_t)st->jfam[3 * row + col] * cfg->leader_col_q24[col] + R24) >> 24);
        }
        st->w[row] = sat32(mul_shr((int64_t)st->tip_model[row] - st->target[row],
                                   cfg->leader_inv_len_q24, 24));
    }
}

/* _plan_descend's step of q from the solve's st->y (agent.py, _plan_descend: from the
 * second inner while loop to the clamps) */
static AGENT_NOINLINE void plan_update(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t *q = st->q_iter;
    int64_t nk;
    int64_t ns;
    uint64_t norm;
    int row;
    for (row = 0; row < 3; row++) {
        st->ik_out[row] = sat32(((int64_t)st->y[row] * cfg->leader_out_q24[row] + R24) >> 24);
    }
    nk = ((int64_t)st->ik_out[0] * cfg->arm_len_q24 + R24) >> 24;
    ns = ((int64_t)st->ik_out[2] * cfg->inv_len_q24 + R24) >> 24;
    norm = isqrt_wide(sum_sq3(nk, st->ik_out[1], ns)); /* < 2^39 */
    if (cfg->plan_step_q24 < 0 || norm > (uint64_t)cfg->plan_step_q24) {
        int32_t scale = div_q_i64(cfg->plan_step_q24, (int64_t)norm, 24);
        for (row = 0; row < 3; row++) {
            /* scale <= 2^24 for plan_step >= 0: |result| <= |ik_out| */
            st->ik_out[row] = sat32(((int64_t)st->ik_out[row] * scale + R24) >> 24);
        }
    }
    q[0] = sat32(clamp_i64((int64_t)q[0] - st->ik_out[0], -(int64_t)cfg->k_max_q24,
                           cfg->k_max_q24));
    q[1] = sat32(clamp_i64((int64_t)q[1] - st->ik_out[1], -(int64_t)PI_Q24, PI_Q24));
    q[2] = sat32(clamp_i64((int64_t)q[2] - st->ik_out[2], cfg->s_min_q24, cfg->s_max_q24));
}

/* _plan_descend's family model at st->q_iter and the step's inputs (agent.py, _plan_descend:
 * _family_model and the first inner while loop): a frame of its own beside the solve's */
static AGENT_NOINLINE void plan_model(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *q = st->q_iter;
    family_model(cfg, st, q[0], q[1], q[2]);
    plan_inputs(cfg, st);
}

/* _plan_descend's final model residual squared into *res (agent.py, _plan_descend: its last
 * two lines) */
static AGENT_NOINLINE void plan_residual(const struct agent_config *cfg, struct agent_state *st, wide_t *res)
{
    const int32_t *q = st->q_iter;
    family_model(cfg, st, q[0], q[1], q[2]);
    *res = model_residual_sq(st);
}

/* AGENT_PLAN_ITERS damped Gauss-Newton steps of st->q_iter on tip_family(q) = target (the
 * Python's _plan_descend); the final model residual squared (Q48 m^2) into *res. Bounds: the
 * normalised step's squares reach 2^77 (a saturated rate times N L): its norm is formed in
 * 128 bits and may pass int32, so its quotient goes through div_q_i64. */
static AGENT_NOINLINE void plan_descend(const struct agent_config *cfg, struct agent_state *st, wide_t *res)
{
    int it;
    for (it = 0; it < AGENT_PLAN_ITERS; it++) {
        plan_model(cfg, st);
        dls3_solve_q24(st->jn, cfg->leader_lam_sq_q30, st->w, st->y);
        plan_update(cfg, st);
    }
    plan_residual(cfg, st, res);
}

/* plan_leader's start of seed m in st->q_iter (agent.py, plan_leader: the if and else) */
static AGENT_NOINLINE void plan_seed(const struct agent_config *cfg, struct agent_state *st, int32_t m)
{
    if (m < 0) {
        st->q_iter[0] = st->q_meas[0];
        st->q_iter[1] = st->q_meas[1];
        st->q_iter[2] = st->q_meas[2];
    } else {
        st->q_iter[0] = cfg->plan_k0_q24;
        st->q_iter[1] = (int32_t)((((int64_t)PI_Q24 * m) >> 2) - PI_Q24);
        st->q_iter[2] = cfg->module_len_q24;
    }
}

/* plan_leader's choice (agent.py, plan_leader: the last if): the first seed of least
 * residual, res < best, is kept in *best and st->q_star; 1 from then on */
static AGENT_NOINLINE int plan_keep(struct agent_state *st, int have_best, wide_t *best, const wide_t *res)
{
    if (!have_best || !uwide_le(*best, *res)) {
        *best = *res;
        st->q_star[0] = st->q_iter[0];
        st->q_star[1] = st->q_iter[1];
        st->q_star[2] = st->q_iter[2];
    }
    return 1;
}

#if SOFTARM_GRAVITY_LAW
/* agent.py, _nearest_branch: a Bipartite plan chained at the flanges on the branch nearest
 * the leader's own phi ((k, phi) and (-k, phi + pi) are one module shape there); q_star[1]
 * is clipped to [-pi, pi] by plan_update, q_meas[1] any int32: the difference in int64 */
static AGENT_NOINLINE void nearest_branch(struct agent_state *st)
{
    int32_t d = wrap_angle_i64((int64_t)st->q_star[1] - st->q_meas[1]);
    if (2 * (int64_t)abs_sat(d) > PI_Q24) {
        st->q_star[0] = sat32(-(int64_t)st->q_star[0]);
        st->q_star[1] = wrap_angle_i64((int64_t)st->q_star[1] + PI_Q24);
    }
}
#endif

void plan_leader(const struct agent_config *cfg, struct agent_state *st)
{
    wide_t best;
    wide_t res;
    int have_best = 0;
    int32_t m;
    best.hi = 0u;
    best.lo = 0u;
    for (m = -1; m < AGENT_PLAN_SEEDS; m++) {
        plan_seed(cfg, st, m);
        plan_descend(cfg, st, &res);
        have_best = plan_keep(st, have_best, &best, &res);
    }
#if SOFTARM_GRAVITY_LAW
    if (cfg->flange && st->strategy == STRATEGY_BIPARTITE) {
        nearest_branch(st);
    }
#endif
}

/* 1 if x <= limit for an unsigned 128-bit x and an int64 limit */
static int wide_at_most(wide_t x, int64_t limit)
{
    wide_t bound;
    if (limit < 0) {
        return 0;
    }
    bound.hi = 0u;
    bound.lo = (uint64_t)limit;
    return uwide_le(x, bound);
}

#if SOFTARM_GRAVITY_LAW
/* agent.py, update_tip_bias: b <- the critically damped low pass of tip - plan_tip (Q24 m),
 * held while either is stale; mul_shr keeps every product exact */
void update_tip_bias(const struct agent_config *cfg, struct agent_state *st)
{
    int c;
    if (st->tip_fresh == 0 || st->plan_tip_fresh == 0) {
        return;
    }
    for (c = 0; c < 3; c++) {
        int64_t miss = (int64_t)st->tip[c] - st->plan_tip[c];
        int64_t acc = mul_shr(cfg->bias_w2_q24, miss - st->bias[c], 24)
                      - mul_shr(2 * (int64_t)cfg->bias_w_q24, st->bias_rate[c], 24);
        st->bias_rate[c] = sat32((int64_t)st->bias_rate[c] + mul_shr(cfg->dt_q24, acc, 24));
        st->bias[c] = sat32((int64_t)st->bias[c] + mul_shr(cfg->dt_q24, st->bias_rate[c], 24));
    }
}

/* agent.py, _min_jerk_rates: st->q_dot along the min-jerk path q_ref(u) = q_0 + (q* - q_0)
 * s(u), u = plan_count / plan_steps: its rate plus K (q_ref - q_N); K (q* - q_N) once the path
 * is done; advances plan_count. mul_shr keeps every product exact (wide differences). */
static void min_jerk_rates(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *q = st->q_meas;
    int32_t n = st->plan_count;
    int64_t u;
    int64_t v;
    int64_t speed;
    int64_t frac;
    int c;
    if (n < 0 || n >= cfg->plan_steps) {
        toward_q_star(st, cfg->leader_gain_q24);
        return;
    }
    u = div_q(n, cfg->plan_steps, 24);
    v = (u * (Q24_ONE - u) + R24) >> 24;
    speed = mul_shr(30 * ((v * v + R24) >> 24), cfg->plan_inv_t_q24, 24);
    frac = min_jerk_frac(u);
    for (c = 0; c < 3; c++) {
        int64_t dq = (int64_t)st->q_star[c] - st->q_start[c];
        int64_t off;
        if (c == 1) {
            dq = wrap_angle_i64(dq);
        }
        off = (int64_t)st->q_start[c] + mul_shr(dq, frac, 24) - q[c];
        if (c == 1) {
            off = wrap_angle_i64(off);
        }
        st->q_dot[c] = sat32(mul_shr(speed, dq, 24) + mul_shr(cfg->leader_gain_q24, off, 24));
    }
    st->plan_count = n + 1;
}
#endif

/* leader_phase1's end test and rates once the family model is at q_N (agent.py,
 * leader_phase1: from nk to the return 1): 1 while phase 1 runs */
static AGENT_NOINLINE int32_t phase1_progress(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *q = st->q_meas;
    int64_t nk = mul_shr(cfg->arm_len_q24, (int64_t)st->q_star[0] - q[0], 24);
    int32_t nphi = wrap_angle_i64((int64_t)st->q_star[1] - q[1]);
    int64_t ns = mul_shr(cfg->inv_len_q24, (int64_t)st->q_star[2] - q[2], 24);
    int near = wide_at_most(sum_sq3(nk, nphi, ns), cfg->warm_done_sq);
#if SOFTARM_GRAVITY_LAW
    if (cfg->plan_steps != 0 && st->plan_count >= 0 && st->plan_count < cfg->plan_steps) {
        near = 0; /* the min-jerk path runs to its end */
    }
#endif
    int settled = wide_at_most(sum_sq3((int64_t)st->tip[0] - st->tip_model[0],
                                       (int64_t)st->tip[1] - st->tip_model[1],
                                       (int64_t)st->tip[2] - st->tip_model[2]),
                               cfg->warm_settle_sq)
                  || st->warm_count >= cfg->warm_steps;
    if (near && settled) {
        st->warm = 0;
        return 0;
    }
    /* near and not settled: warm_count < warm_steps, so the increment stays int32 */
    st->warm_count = near ? st->warm_count + 1 : 0;
#if SOFTARM_GRAVITY_LAW
    if (cfg->plan_steps != 0) {
        min_jerk_rates(cfg, st);
    } else
#endif
    if (st->strategy == STRATEGY_FORMATION) {
        toward_q_star(st, cfg->coupling_q24);
    } else {
        toward_q_star(st, cfg->leader_gain_q24);
    }
    return 1;
}

int32_t leader_phase1(const struct agent_config *cfg, struct agent_state *st)
{
    const int32_t *q = st->q_meas;
    if (st->warm == 0) {
        return 0;
    }
    if (st->strategy == STRATEGY_FORMATION) {
        const int32_t *own = st->p_ref + 3 * (cfg->modules - 1);
#if SOFTARM_GRAVITY_LAW
        int planned = cfg->flange != 0 && cfg->plan_steps != 0;
#endif
        if (st->p_ref_fresh[cfg->modules - 1] == 0) {
            return 0;
        }
#if SOFTARM_GRAVITY_LAW
        if (st->warm == 2 || !planned) {
#endif
            st->ik_in[0] = own[0];
            st->ik_in[1] = own[1];
            st->ik_in[2] = own[2];
            cc_ik_position_q24(st->ik_in, 0, st->q_star);
#if SOFTARM_GRAVITY_LAW
        }
        if (st->warm == 2 && planned) { /* the flange chain's q* from the reference's */
            wide_t res;
            st->q_iter[0] = st->q_star[0];
            st->q_iter[1] = st->q_star[1];
            st->q_iter[2] = st->q_star[2];
            plan_descend(cfg, st, &res);
            st->q_star[0] = st->q_iter[0];
            st->q_star[1] = st->q_iter[1];
            st->q_star[2] = st->q_iter[2];
        }
        if (st->warm == 2 && cfg->plan_steps != 0) { /* the min-jerk path starts here */
            st->q_start[0] = q[0];
            st->q_start[1] = q[1];
            st->q_start[2] = q[2];
            st->plan_count = 0;
        }
#endif
    } else if (cfg->plan == 0) {
        st->warm = 0;
        return 0;
    } else if (st->warm == 2) {
        plan_leader(cfg, st);
#if SOFTARM_GRAVITY_LAW
        if (cfg->plan_steps != 0) { /* the min-jerk path starts here */
            st->q_start[0] = q[0];
            st->q_start[1] = q[1];
            st->q_start[2] = q[2];
            st->plan_count = 0;
        }
#endif
    }
    st->warm = 1;
    family_model(cfg, st, q[0], q[1], q[2]);
    return phase1_progress(cfg, st);
}

void agent_step(const struct agent_config *cfg, struct agent_state *st)
{
    int32_t leader;
    int formation;
    cc_tip_q24(st->q_meas[0], st->q_meas[1], st->q_meas[2], st->p_own);
    collaborative_velocity(cfg, st);
    leader = (cfg->is_leader != 0 && st->tip_fresh != 0 && st->target_fresh != 0) ? 1 : 0;
    st->leader_active = leader;
    st->free[0] = 1;
    st->free[1] = 1;
    st->free[2] = 1;
    formation = st->strategy == STRATEGY_FORMATION;
    if (cfg->law == LAW_PAPER) {
        paper_rates(cfg, st, leader);
    } else if (formation && cfg->is_leader == 0) {
        formation_follower_rates(cfg, st);
        limit_rates(cfg, st);
#if SOFTARM_GRAVITY_LAW
    } else if (cfg->follower_ik != 0 && cfg->is_leader == 0) {
        consensus_ik_rates(cfg, st);
        limit_rates(cfg, st);
#endif
    } else {
        if (cfg->is_leader != 0) {
            rearm_warm_start(cfg, st);
#if SOFTARM_GRAVITY_LAW
            if (cfg->bias_w_q24 != 0) {
                update_tip_bias(cfg, st);
            }
#endif
        }
        if (!(leader != 0 && leader_phase1(cfg, st) != 0)) {
            default_rates(cfg, st, leader);
            if (pushed_out(cfg, st) != 0) {
                default_rates(cfg, st, leader);
            }
        }
        limit_rates(cfg, st);
    }
    integrate(cfg, st);
}
