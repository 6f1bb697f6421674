/* The leader's model of the whole arm in its strategy's shape family: the C99 twin of
 * firmware/family_jacobian.py (the recursion is in its docstring).
 *
 * q = [k, phi, s] Q24; out9 the world tip Jacobian d tip / d q (row-major, Q24), tip3 the
 * family arm's tip (Q24 m). The Python's FamilyScratch / FormationScratch arguments are the
 * caller's struct family_scratch / struct formation_scratch (about 70 int32_t each, in the
 * caller's static memory: the agent keeps one in struct agent_state), so the functions keep
 * only a few words on the stack (the deep frames of the leader's kinematic task once; see
 * docs/porting.md) and are reentrant for distinct scratch, no malloc, no float. The scratch
 * holds intermediates only: nothing in it is read before it is written in the same call. The
 * arguments keep the Python's names and order. p_ref holds 3 modules int32_t (the modules' reference local
 * tips, Q24; modules <= FAMILY_N_MAX in the firmware); branch_hint_q24 reads p_ref[3 j ..
 * 3 j + 2] (0 <= j < modules) and writes in3 and out3 as the Python does.
 *
 * Bit-exact with the Python for every int32 input (tests/test_c_family_jacobian.py), but one
 * case: the mirrored member (-k, -phi, s) of family_jacobian_q24 at k or phi = INT32_MIN,
 * where the Python hands 2^31 (not an int32) to cc_kinematics; the C saturates it to
 * INT32_MAX (neg_sat). The configuration box never comes near it.
 */
#ifndef SOFTARM_FAMILY_JACOBIAN_H
#define SOFTARM_FAMILY_JACOBIAN_H

#include <stdint.h>

#include "cc_kinematics.h"

#define FAMILY_N_MAX 64 /* modules of an arm (N_MAX) */

/* family_jacobian_q24's work space: the two members' tips p2 (Q24 m), rotations r2 (Q30),
 * Jacobians j2 (Q24); the running tip t, R t, R (x cross t) (Q24 m); D and R D (Q24) */
struct family_scratch {
    int32_t p2[2][3];
    int32_t r2[2][9];
    int32_t j2[2][9];
    int32_t t[3];
    int32_t rt[3];
    int32_t rxt[3];
    int32_t d[9];
    int32_t d_next[9];
};

/* formation_family_jacobian_q24's work space: the leader's tip p_n (Q24 m) and Jacobian j_n
 * (Q24); module j's tip p_f (Q24 m), configuration q_f (Q24) and rotation r_f (Q30); t, rt,
 * rxt, d, d_next as in struct family_scratch; the half unit vector unit and its solve x
 * (Q24); module j's damped least-squares terms
 * dls (cc_kinematics.h: prepared once for its three solves, where the Python calls
 * cc_dls_solve_q24 three times with the same q: the same values) */
struct formation_scratch {
    int32_t p_n[3];
    int32_t j_n[9];
    int32_t p_f[3];
    int32_t q_f[3];
    int32_t r_f[9];
    int32_t t[3];
    int32_t rt[3];
    int32_t rxt[3];
    int32_t d[9];
    int32_t d_next[9];
    int32_t unit[3];
    int32_t x[3];
    struct cc_dls dls;
};

void family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, int32_t alternating, struct family_scratch *sc, int32_t out9[9], int32_t tip3[3]);

/* The recursion's shared steps, private to the family models (this one and flange_family.h's,
 * as the Python's _family_members, _family_module_rows and _family_result are):
 * family_members: the two members' tips, rotations and Jacobians (q and [-k, -phi, s], the
 *   mirror saturated at INT32_MIN) into sc->p2, r2, j2 and the start t = 0, D = 0;
 * family_rot_x_cross: out3 = R (x cross t) = R (0, -t_z, t_y), Q30 x Q24 -> Q24, exact where
 *   -t_z is 2^31;
 * family_module_rows: one module after its products (sc->rt = R t, sc->rxt = R (x cross t),
 *   sc->d_next = R D): D <- (J_p,m + [s R (x cross t), z cross (R t) - w, k_m R (x cross t)])
 *   S_m + R D, then t <- p_m + R t; k is the leader's, k_m = -k for member 1 (formed as
 *   -(k x): exact at INT32_MIN); w may be sc->t (read before t is replaced);
 * family_result: D -> out9 and t -> tip3. */
void family_members(int32_t k, int32_t phi, int32_t s, struct family_scratch *sc);
void family_rot_x_cross(const int32_t r9[9], const int32_t t3[3], int32_t out3[3]);
void family_module_rows(struct family_scratch *sc, int32_t member, int32_t k, int32_t s, const int32_t w[3]);
void family_result(const struct family_scratch *sc, int32_t out9[9], int32_t tip3[3]);
int32_t branch_hint_q24(const int32_t *p_ref, int32_t j, int32_t in3[3], int32_t out3[3]);
void formation_family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, const int32_t *p_ref, const int32_t damp3_q30[3], struct formation_scratch *sc, int32_t out9[9], int32_t tip3[3]);

#endif
