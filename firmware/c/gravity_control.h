/* The 1 kHz step of the gravity-compensated dynamic controller (issue 18), in fixed point:
 * the C99 twin of firmware/gravity_control.py (the law and its derivation are in its
 * docstring and docs/dynamic_control.md, "Long arms"):
 *
 *   load = K(u_bar) + G g_plan + K_P e - K_D du/dt + K_I int(e) dt - (c / L) dtheta/dt
 *   p    = P_BIAS + A^-1 load,   clamped to [P_MIN, P_MAX]
 *
 * Formats (as in the Python): strains Q24; loads Q12 [N m, N m, N]; K_P, K_D Q12 [N m^2 or N
 * per unit strain, K_D times s]; K_I Q12 [per s]; G Q16 [kg m, kg] (row-major 3 x 3, from
 * gravity_load.h's gravity_feedforward); gravity Q24 [m/s^2]; 1 / |g|^2 Q30 [s^4/m^2];
 * c / L Q12 [N m s]; sky_own L Q24 [m]; pressures kPa Q16; the integral Q30 [strain s]; dt
 * and the filter coefficients Q24; A^-1 entries Q16 (kPa per N or N m).
 *
 * struct gravity_config and struct gravity_state have the fields of the Python's
 * GravityConfig.__slots__ and GravityState.__slots__, same names and order (copy_to_c fills
 * them); the float conversion and checks of GravityConfig.__init__ stay in Python. Static,
 * reentrant, no float, int64_t intermediates (every product of two int32 values, and the
 * exact splits below where the Python adds two or three of them).
 *
 * chamber_pressures is the Python's _chamber_pressures (firmware/dynamic_control.py), the
 * A^-1 / clamp block that grav_step shares with dyn_step, on the seven chamber constants
 * (the last seven fields of both configs, same names and order) and a load / pressure pair.
 *
 * Bit-exact with the Python (tests/test_c_gravity_control.py) for every int32 config, state
 * and input, but the two cases dynamic_control.h documents for dyn_step, where the Python
 * leaves int32 and a C int32_t field cannot follow: saturated_steps at INT32_MAX stays there,
 * and integral_limit_q30 = INT32_MIN stores INT32_MAX where the Python's clamp stores 2^31.
 */
#ifndef SOFTARM_GRAVITY_CONTROL_H
#define SOFTARM_GRAVITY_CONTROL_H

#include <stdint.h>

/* GravityConfig: integer configuration of the gravity-compensated step. */
struct gravity_config {
    int32_t ei_q12;                /* EI [N m^2] */
    int32_t ea_q12;                /* EA [N] */
    int32_t kp_q12[3];             /* K_P per axis (kappa_x, kappa_y, eps) */
    int32_t kd_q12[3];             /* K_D per axis */
    int32_t ki_q12[3];             /* K_I per axis */
    int32_t deriv_alpha_q24;       /* derivative filter 1 - exp(-2 pi f_c dt) */
    int32_t sky_alpha_q24;         /* tilt-rate filter */
    int32_t sky_c_over_l_q12;      /* swing damping c / L [N m s] */
    int32_t sky_own_l_q24;         /* sky_own L [m] */
    int32_t inv_g2_q30;            /* 1 / |g|^2 [s^4/m^2] */
    int32_t dt_q24;                /* control period [s] */
    int32_t integral_limit_q30[3]; /* bound on |int(e) dt| per axis (>= 0) */
    int32_t p_min_q16;             /* chamber pressure limits and bias [kPa] */
    int32_t p_max_q16;
    int32_t p_bias_q16;
    int32_t a_inv_f_q16;           /* A^-1: kPa per N of F, common to the chambers */
    int32_t a_inv_my1_q16;         /* kPa per N m of M_y, chamber 1 */
    int32_t a_inv_my23_q16;        /* kPa per N m of M_y, chambers 2 and 3 */
    int32_t a_inv_mx_q16;          /* kPa per N m of M_x, chamber 2 (- for chamber 3) */
};

/* GravityState: the step's state, preallocated by the caller. */
struct gravity_state {
    int32_t integral_q30[3];     /* int(e) dt per axis */
    int32_t deriv_q24[3];        /* filtered d(u_measured)/dt, Q24 per second */
    int32_t prev_u_q24[3];       /* the last measured strain */
    int32_t tilt_rate_q24[2];    /* filtered dtheta/dt, Q24 rad/s */
    int32_t prev_tilt_q24[2];    /* the last theta */
    int32_t tilt_q24[2];         /* this step's theta, Q24 rad (scratch) */
    int32_t primed;              /* 1 once prev_u and prev_tilt hold a measurement */
    int32_t pressure_kpa_q16[3]; /* absolute chamber pressures, the output */
    int32_t load_q12[3];         /* commanded (M_x, M_y, F) */
    int32_t saturated_steps;     /* steps with a chamber at its limit (sticks at INT32_MAX) */
};

int32_t chamber_pressures(const int32_t load_q12[3], int32_t pressure_kpa_q16[3], int32_t p_min_q16, int32_t p_max_q16, int32_t p_bias_q16, int32_t a_inv_f_q16, int32_t a_inv_my1_q16, int32_t a_inv_my23_q16, int32_t a_inv_mx_q16);
void grav_step(const struct gravity_config *cfg, struct gravity_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3], const int32_t g_imu_q24[3], const int32_t g_plan_q24[3], const int32_t gmat_q16[9]);
void gravity_state_reset(struct gravity_state *st);

#endif
