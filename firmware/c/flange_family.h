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
#include "gravity_load.h"

void flange_family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, int32_t alternating, struct family_scratch *sc, int32_t out9[9], int32_t tip3[3]);

/* FlangeFormationScratch: the Formation family's local tips (3 N, Q24 m), the leader's own
 * tip, the two chain tips of a difference, plan_chain_tip's scratch. */
struct flange_formation_scratch {
    int32_t tips[3 * GRAV_LOAD_MAX_MODULES];
    int32_t own[3];
    int32_t plus[3];
    int32_t minus[3];
    struct gravity_load_state load;
};

/* flange_family.py, flange_formation_family_q24: the Formation family chained at the flanges
 * (module j's local tip p(q) - (p_ref_N - p_ref_j), the tip their plan_chain_tip, J by
 * central differences of 2^-10 1/m, 2^-10 rad, 2^-12 m); 1 <= modules <= 64. Returns
 * plan_chain_tip's code: GRAV_LOAD_BAD_TIP where a member's local tip is one tip_geometry
 * refuses (gravity_load.h; the Python goes on there), else GRAV_LOAD_OK and bit-exact. */
int32_t flange_formation_family_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, const int32_t *p_ref, struct flange_formation_scratch *sc, int32_t out9[9], int32_t tip3[3]);

#endif
