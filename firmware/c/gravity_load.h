/* The kinematic-period part of the gravity-compensated law (issue 18), in fixed point: the
 * C99 twin of firmware/gravity_load.py (the derivation is in its docstring and in
 * docs/dynamic_control.md, "Long arms").
 *
 * Module i turns the local tips every module broadcasts (p_j in {S_j-1}, Q24 m, 3N values in
 * module order) into grav_step's inputs, once per kinematic period, O(N): the first moment
 * of mass of modules i+1..N in {S_i} by the recursion H_j = m c_j + M_j+1 p_j + R_j H_j+1,
 * the planned gravity g_plan = R_i-1^T ... R_1^T g0 in its base frame, and G_i from its own
 * planned strain u_bar.
 *
 * Formats (as in the Python): tips and lengths Q24 [m]; strains Q24; angles Q24 [rad];
 * rotations, unit vectors and the dimensionless arc functions Q30; masses Q24 [kg]; first
 * moments Q24 [kg m]; gravity Q24 [m/s^2]; G Q16 [kg m, kg], row-major.
 *
 * struct gravity_load_config and struct gravity_load_state have the fields of the Python's
 * GravityLoadConfig.__slots__ and GravityLoadState.__slots__, same names and order
 * (hil_sim/cfirmware.py's copy_to_c fills them). The scratch fields whose Python values can
 * pass int32 (a flange rotation entry reaches 2^31, the rotated moment 2^32.3, the cross
 * products 2^61) are int64_t here, so that the C holds the Python's value; every other field
 * is int32_t. Static, reentrant, no float; int64_t intermediates, and wide.h's exact 128-bit
 * products where the Python's products pass 64 bits.
 *
 * gravity_feedforward returns GRAV_LOAD_OK and is then bit-exact with the Python
 * (tests/test_c_gravity_load.py) for any int32 tips, base gravity, mass and length, on this
 * domain (checked; outside it the C returns the code and the outputs are not to be used):
 *   GRAV_LOAD_BAD_CONFIG   not 1 <= index <= modules <= GRAV_LOAD_MAX_MODULES (state untouched)
 *   GRAV_LOAD_BAD_STRAIN   the own planned arc s = L (1 + eps) not within int32, or a
 *                          rotation-vector component kappa s of 4 rad (2^26) or more: the
 *                          arc functions are exact below 8 rad (state untouched)
 *   GRAV_LOAD_BAD_GRAVITY  the planned gravity left int32 along the chain (only tips far
 *                          off a module's shape scale it: a tip at the base, a few LSB off
 *                          the axis; the Python's list then holds the wider value)
 *   GRAV_LOAD_BAD_TIP      a tip whose bend 2 atan2(|p_xy|, p_z) comes out negative: fixmath's
 *                          atan2 returns about -pi, not +pi, for y > 0 when |x| >= 2^29 (32 m)
 *                          shifts y to 0 in its normalisation, and the Python's arc functions
 *                          then run their series on a negative theta (values past int32)
 * The codes are checked in the Python's order of work: the config and the own strain first
 * (nothing written), then the distal tips (N down to i + 1), then the chain's tips and
 * gravity (1 up to i - 1).
 */
#ifndef SOFTARM_GRAVITY_LOAD_H
#define SOFTARM_GRAVITY_LOAD_H

#include <stdint.h>

#define GRAV_LOAD_MAX_MODULES 64 /* frames.MAX_MODULES */
#define GRAV_LOAD_OK 0
#define GRAV_LOAD_BAD_CONFIG 1
#define GRAV_LOAD_BAD_STRAIN 2
#define GRAV_LOAD_BAD_GRAVITY 3
#define GRAV_LOAD_BAD_TIP 4

/* GravityLoadConfig: every module is the same. */
struct gravity_load_config {
    int32_t modules;    /* N */
    int32_t index;      /* this module, 1-based (1 = base) */
    int32_t mass_q24;   /* a module's mass m [kg] */
    int32_t length_q24; /* its rest length L [m] */
};

/* GravityLoadState: preallocated scratch and outputs. */
struct gravity_load_state {
    int32_t arc_q30[6];    /* a, b, c, a'/t, b'/t, c'/t of the last theta */
    int32_t sc_q30[2];     /* its sin, cos */
    int64_t rot_q30[9];    /* a module's flange rotation, row-major (an entry reaches 2^31) */
    int64_t cen_q24[3];    /* its arc centroid; (ox, oy, 0) in the own rows */
    int32_t h_q24[3];      /* first moment of the distal chain [kg m] */
    int64_t tmp_q24[3];    /* scratch */
    int64_t wxh_q24[3];    /* omega x H */
    int32_t g_plan_q24[3]; /* output: planned gravity in the base frame [m/s^2] */
    int32_t gmat_q16[9];   /* output: G_i, row-major [kg m, kg] */
};

void arc_functions_q30(int32_t theta_q24, struct gravity_load_state *st);
int32_t tip_geometry(const int32_t *tips_q24, int32_t j, struct gravity_load_state *st);
int32_t gravity_feedforward(const struct gravity_load_config *cfg, struct gravity_load_state *st, const int32_t *tips_q24, const int32_t u_own_q24[3], const int32_t g0_q24[3]);
int32_t plan_chain_tip(const int32_t *tips_q24, int32_t modules, struct gravity_load_state *st, int32_t out_q24[3]);

#endif
