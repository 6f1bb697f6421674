/* The leader's family model for the physical arm, chained at the modules' flanges: the C99
 * twin of firmware/flange_family.py (the recursion is in its docstring), line for line.
 *
 * q = [k, phi, s] Q24; out9 the world tip Jacobian d tip / d q (row-major, Q24), tip3 the
 * family arm's tip (Q24 m); alternating = 1 for Bipartite Consensus (its backward recursion
 * over the flange rotations, O(N) 3 x 3 products in the caller's struct family_scratch, of
 * which nothing is read before it is written), 0 for Consensus (the closed-form planar arc
 * of length N s, O(1)); the recursion's shared steps are family_jacobian.h's (family_members,
 * family_module_rows, family_result), as the Python's are family_jacobian.py's. Static,
 * reentrant for distinct scratch, no malloc, no float.
 *
 * Bit-exact with the Python for every int32 input (tests/test_c_flange_family.py) but the
 * one case family_jacobian.h documents: the mirrored member (-k, -phi, s) at k or phi =
 * INT32_MIN, where the Python hands 2^31 to cc_kinematics and the C saturates it (neg_sat).
 * The products the Python forms on its scratch vectors (0, -t_z, t_y) and (-t_y, t_x, 0),
 * whose entries reach 2^31, are formed in int64 (the same sums as mat3_vec_q30_q24).
 */
#ifndef SOFTARM_FLANGE_FAMILY_H
#define SOFTARM_FLANGE_FAMILY_H

#include <stdint.h>

#include "family_jacobian.h"

void flange_family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, int32_t alternating, struct family_scratch *sc, int32_t out9[9], int32_t tip3[3]);

#endif
