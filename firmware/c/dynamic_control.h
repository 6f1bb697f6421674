/* Decentralized dynamic controller of one module, eq. (14), in fixed point (1 kHz default):
 * the C99 twin of firmware/dynamic_control.py (the derivation is in its docstring).
 *
 *   tau = A^-1 [ K(q_bar) + G(q_bar) + K_P e + K_D e_dot + Gamma K_I int(e) dt ]
 *
 * in the strain coordinates u = (kappa_x, kappa_y, eps) = (k cos phi, k sin phi, s / L - 1).
 *
 * Formats (as in the Python): strains Q24 (kappa [1/m], eps [1]); loads M [N m] and F [N]
 * Q12; pressures kPa Q16 (absolute, clamped to [p_min, p_max]); gains Q12 (K_P in N m^2 or
 * N per unit strain, K_D in N m^2 s, EI in N m^2, EA in N); Gamma K_I Q8 (N m^2 / s); the
 * integral int(e) dt Q30 (strain s); dt Q24 [s]; the derivative filter's alpha Q24; the
 * weight coefficients m / (6 L) [kg/m] and m / 2 [kg] Q24; A^-1 entries Q16 (kPa per N or
 * N m); the base's gravity g_b Q24 [m/s^2]. Arrays of 3 are per axis (kappa_x, kappa_y,
 * eps) or per chamber (0, 120, 240 deg).
 *
 * struct dynamic_config and struct dynamic_state have the fields of the Python's
 * DynamicConfig.__slots__ and DynamicState.__slots__, same names (hil_sim/cfirmware.py's
 * copy_to_c fills them); the float conversion and checks of DynamicConfig.__init__ stay in
 * Python (or the build): no float here. Static, reentrant (no globals, state in the
 * caller's struct), int64_t intermediates and 128-bit ones where the Python's ints pass 64
 * bits (s_ref^2 and the weight terms, for lengths and strains far outside any module).
 *
 * Bit-exact with the Python (tests/test_c_dynamic_control.py) for every int32 config, state
 * and input, but two cases where the Python leaves int32 and a C int32_t field cannot
 * follow: saturated_steps at INT32_MAX stays there (the Python counts on to 2^31; the node
 * clears it every status period), and integral_limit_q30 = INT32_MIN (the Python's clamp to
 * [-limit, limit] can store 2^31; the C stores INT32_MAX; the config makes limits >= 0).
 */
#ifndef SOFTARM_DYNAMIC_CONTROL_H
#define SOFTARM_DYNAMIC_CONTROL_H

#include <stdint.h>

#define DYN_AXES 3 /* (kappa_x, kappa_y, eps), also the three chambers */

/* DynamicConfig: integer configuration of the dynamic controller (see the header comment). */
struct dynamic_config {
    int32_t inv_length_q24;            /* 1 / L [1/m] */
    int32_t length_q24;                /* L [m] */
    int32_t ei_q12;                    /* EI [N m^2] */
    int32_t ea_q12;                    /* EA [N] */
    int32_t kp_q12[DYN_AXES];          /* K_P per axis */
    int32_t kd_q12[DYN_AXES];          /* K_D per axis */
    int32_t gamma_ki_q8[DYN_AXES];     /* Gamma K_I per axis */
    int32_t gamma;                     /* Gamma = N - index (0 at the tip: no integral) */
    int32_t dt_q24;                    /* control period [s] */
    int32_t deriv_alpha_q24;           /* derivative filter 1 - exp(-2 pi f_c dt) */
    int32_t integral_limit_q30[DYN_AXES]; /* bound on |int(e) dt| per axis (>= 0) */
    int32_t mgs_6l_q24;                /* m / (6 L) [kg/m] */
    int32_t mg_half_q24;               /* m / 2 [kg] */
    int32_t p_min_q16;                 /* chamber pressure limits and bias [kPa] */
    int32_t p_max_q16;
    int32_t p_bias_q16;
    int32_t a_inv_f_q16;               /* A^-1: kPa per N of F, common to the chambers */
    int32_t a_inv_my1_q16;             /* kPa per N m of M_y, chamber 1 */
    int32_t a_inv_my23_q16;            /* kPa per N m of M_y, chambers 2 and 3 */
    int32_t a_inv_mx_q16;              /* kPa per N m of M_x, chamber 2 (- for chamber 3) */
};

/* DynamicState: the controller's state, preallocated by the caller. */
struct dynamic_state {
    int32_t integral_q30[DYN_AXES];    /* int(e) dt per axis */
    int32_t deriv_q24[DYN_AXES];       /* filtered d(u_measured)/dt, Q24 per second */
    int32_t prev_u_q24[DYN_AXES];      /* the last measured strain */
    int32_t primed;                    /* 1 once prev_u holds a measurement */
    int32_t pressure_kpa_q16[DYN_AXES]; /* absolute chamber pressures, the output */
    int32_t load_q12[DYN_AXES];        /* commanded (M_x, M_y, F) */
    int32_t saturated_steps;           /* steps with a chamber at its limit (sticks at INT32_MAX) */
};

void cc_strain_q24(int32_t k, int32_t phi, int32_t s, int32_t inv_length_q24, int32_t out3[3]);
void dyn_step(const struct dynamic_config *cfg, struct dynamic_state *st, const int32_t u_ref_q24[3], const int32_t u_meas_q24[3], const int32_t g_base_q24[3]);
void dynamic_state_reset(struct dynamic_state *st);

#endif
