/* The paper's CENTRALIZED baseline (section IV-G, Fig. 3) in fixed point: ONE controller that
 * computes the control of all N modules of an arm, as the central computer of the classic
 * scheme would, built from the module firmware's own functions (firmware/c/: cc_kinematics,
 * linalg3, fixmath, dynamic_control). Not part of the module firmware (no module runs it):
 * it is the reference against which the distributed module's cost per control period is
 * counted (an instruction-set emulator runs both), and it can drive a kinematic-only arm.
 *
 * Kinematic layer, the classic centralized tip-regulation law (the paper's ref. [11]), one
 * call of central_kinematic_step per kinematic period:
 *   1. forward kinematics of the chain: R_0 = I, x_0 = 0, x_i = x_{i-1} + R_{i-1} p(q_i),
 *      R_i = R_{i-1} R(q_i) (DESIGN.md: R(q) = Rz(phi) Rx(k s), p(q) in the module's base
 *      frame); the tip is x_N;
 *   2. the whole arm's tip Jacobian J = d x_N / d(q_1..q_N) (3 x 3N), block i
 *        J_i = R_{i-1} (J_p(q_i) + [s u, e_z x rho_i, k u]),  u = w x rho_i, w = (cos phi, sin phi, 0)
 *      with rho_i = R_{i-1}^T (x_N - x_i) the tip seen from module i's end in its base frame:
 *      d(R(q) rho)/dq_j = omega_j x (R rho), omega = (s w, e_z, k w) the angular-velocity
 *      Jacobian of Rz(phi) Rx(k s) in the base frame (d/d(k s) rotates about Rz(phi) e_x);
 *   3. the damped pseudo-inverse q_dot = J^T y, y = (J J^T + lambda^2 I)^-1 K (x_target - x_N),
 *      the 3x3 system solved by an L D L^T factorization with diagonal pivoting;
 *   4. active set (as the agents): a k or s at its box limit that q_dot pushes further out is
 *      frozen (its column of J set to zero) and step 3 is solved once more without it;
 *   5. rate limit: q_dot scaled down uniformly (its direction kept) until every module's
 *      |q_dot_i[c]| <= rate_max[c];
 *   6. Euler: q_i <- q_i + dt q_dot_i, k clamped to [-k_max, k_max], phi wrapped to (-pi, pi],
 *      s clamped to [s_min, s_max] (the agents' box: firmware/agent.py's AgentConfig).
 * The law linearises at and integrates the same q (st->q): the commanded configuration,
 * which is also the arm's in a kinematic-only run. central_forward runs steps 1-2 alone
 * (tip, rot, origin, jac of st->q; q unchanged).
 *
 * Dynamic layer, eq. (14) for all N modules: central_dynamic_step calls the module
 * firmware's dyn_step once per module, each with its own struct dynamic_config and struct
 * dynamic_state, the reference strain from the commanded q_i (cc_strain_q24) and the
 * module's measured strain and base gravity: the same law as N modules, computed centrally.
 *
 * Formats: q = [k, phi, s] Q24 (1/m, rad, m); positions Q24 [m]; rotations Q30; J Q24 (m per
 * unit of q); gains and rates Q24; lambda^2 Q30 (in J J^T's units, m^2 for the phi and s
 * columns); y Q24 as int64_t (K err [m/s] over J J^T's units). Arrays per module hold module i + 1 at
 * [3 i .. 3 i + 2] (rotations at [9 i .. 9 i + 8]); only the first N modules' slots are
 * touched. Fixed point only (int32_t / int64_t, the exact 128-bit helpers of wide.h where a
 * product can pass 64 bits), no float, no malloc, no globals: static, reentrant. No undefined
 * behaviour for any int32 input (tests/c/sanitize_central_controller.c); the results are
 * meaningful for configs with dt_q24 > 0, gain_q24 >= 0, lam_sq_q30 > 0, rate_max_q24 > 0,
 * 0 < k_max_q24, 0 < s_min_q24 < s_max_q24, and the configuration inside the box.
 *
 * Out-of-range N: every step returns CENTRAL_BAD_MODULES for modules outside
 * 1..CENTRAL_N_MAX and touches nothing; otherwise CENTRAL_OK.
 */
#ifndef SOFTARM_CENTRAL_CONTROLLER_H
#define SOFTARM_CENTRAL_CONTROLLER_H

#include <stdint.h>

/* the firmware's headers through -Ifirmware/c (the cffi build, the cross builds), or beside
 * this tree where no include path is given (each source compiled on its own) */
#if defined(__has_include)
#if __has_include("dynamic_control.h")
#include "dynamic_control.h"
#else
#include "../../firmware/c/dynamic_control.h"
#endif
#else
#include "dynamic_control.h"
#endif

#define CENTRAL_N_MAX 64 /* modules of an arm (the firmware's N_MAX) */
#define CENTRAL_OK 0
#define CENTRAL_BAD_MODULES (-1) /* modules outside 1..CENTRAL_N_MAX: nothing done */

/* The kinematic law's configuration (integers: the caller converts from SI units). */
struct central_kinematic_config {
    int32_t modules;         /* N, 1..CENTRAL_N_MAX */
    int32_t dt_q24;          /* kinematic period dt [s] */
    int32_t gain_q24;        /* K [1/s] */
    int32_t lam_sq_q30;      /* lambda^2 of the damped pseudo-inverse (> 0) */
    int32_t rate_max_q24[3]; /* bound on every module's |dk/dt| [1/(m s)], |dphi/dt| [rad/s],
                                |ds/dt| [m/s] (> 0) */
    int32_t k_max_q24;       /* |k| <= k_max [1/m] */
    int32_t s_min_q24;       /* s_min <= s [m] */
    int32_t s_max_q24;       /* s <= s_max [m] */
};

/* The kinematic law's state: q and target are the inputs, q the output; the rest is what the
 * step computed (kept for inspection and tests). */
struct central_kinematic_state {
    int32_t q[3 * CENTRAL_N_MAX];        /* q_i = [k, phi, s] of every module, Q24 */
    int32_t target[3];                   /* x_target in {S_0} [m], Q24 */
    int32_t tip[3];                      /* x_N = the tip of q in {S_0} [m], Q24 */
    int32_t err[3];                      /* x_target - x_N [m], Q24 (saturated) */
    int32_t rot[9 * CENTRAL_N_MAX];      /* R_{i-1}: the base frame of module i in {S_0}, Q30 */
    int32_t origin[3 * CENTRAL_N_MAX];   /* x_i: the end of module i in {S_0} [m], Q24 */
    int32_t jac[3 * CENTRAL_N_MAX][3];   /* J by columns: jac[3 (i - 1) + c][r] = d x_N[r] /
                                            d q_i[c], Q24; after a step the frozen columns are
                                            zero */
    int64_t y[3];                        /* (J J^T + lambda^2 I)^-1 K err, Q24 */
    int32_t q_dot[3 * CENTRAL_N_MAX];    /* the rates applied, Q24 (1/(m s), rad/s, m/s) */
    int32_t frozen;                      /* coordinates frozen by the active set */
    int32_t saturated;                   /* 1 if the rate limit scaled q_dot */
};

/* The dynamic layer: one module firmware's config and state per module. */
struct central_dynamic_config {
    int32_t modules;                               /* N, 1..CENTRAL_N_MAX */
    struct dynamic_config module[CENTRAL_N_MAX];   /* module i's at [i - 1] */
};

struct central_dynamic_state {
    struct dynamic_state module[CENTRAL_N_MAX];    /* module i's at [i - 1]; the pressures out */
    int32_t u_ref_q24[3 * CENTRAL_N_MAX];          /* reference strains from q_cmd, Q24 */
};

int32_t central_forward(const struct central_kinematic_config *cfg, struct central_kinematic_state *st);
int32_t central_kinematic_step(const struct central_kinematic_config *cfg, struct central_kinematic_state *st);
int32_t central_dynamic_step(const struct central_dynamic_config *cfg, struct central_dynamic_state *st, const int32_t *q_cmd_q24, const int32_t *u_meas_q24, const int32_t *g_base_q24);

#endif
