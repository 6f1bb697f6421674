/* The leader's model of the whole arm in its strategy's shape family: the C99 twin of
 * firmware/family_jacobian.py (the recursion is in its docstring).
 *
 * q = [k, phi, s] Q24; out9 the world tip Jacobian d tip / d q (row-major, Q24), tip3 the
 * family arm's tip (Q24 m). The Python's FamilyScratch / FormationScratch arguments have no
 * C counterpart: the work space is the function's own stack arrays (about 70 int32_t), so
 * the functions are static and reentrant, no malloc, no float. The other arguments keep the
 * Python's names and order. p_ref holds 3 modules int32_t (the modules' reference local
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

#define FAMILY_N_MAX 64 /* modules of an arm (N_MAX) */

void family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, int32_t alternating, int32_t out9[9], int32_t tip3[3]);
int32_t branch_hint_q24(const int32_t *p_ref, int32_t j, int32_t in3[3], int32_t out3[3]);
void formation_family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, const int32_t *p_ref, const int32_t damp3_q30[3], int32_t out9[9], int32_t tip3[3]);

#endif
