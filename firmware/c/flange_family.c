/* The flange-chained family arm's world tip Jacobian: see flange_family.h and
 * firmware/flange_family.py (the reference, line for line; the recursion's shared steps are
 * family_jacobian.h's, as the Python's are family_jacobian.py's). */
#include "flange_family.h"

#include "cc_kinematics.h"
#include "fixmath.h"
#include "linalg3.h"

#define R30 INT64_C(536870912)

#if defined(__GNUC__)
#define FF_NOINLINE __attribute__((noinline))
#else
#define FF_NOINLINE
#endif

/* R (z cross t) = R (-t_y, t_x, 0) (Q30 x Q24 -> Q24): -t_y is 2^31 at INT32_MIN, as the
 * Python's scratch list holds it, so each row is -(r0 t_y) + r1 t_x (|each| <= 2^62), summed
 * exactly as split halves (their sum may pass int64): h 2^30 + l with 0 <= l < 2^30 */
static FF_NOINLINE void rot_z_cross(const int32_t r9[9], const int32_t t3[3], int32_t out3[3])
{
    int64_t mask = (INT64_C(1) << 30) - 1;
    int row;
    for (row = 0; row < 3; row++) {
        int64_t p0 = -mul_i32(r9[3 * row], t3[1]);
        int64_t p1 = mul_i32(r9[3 * row + 1], t3[0]);
        int64_t low = (p0 & mask) + (p1 & mask) + R30;
        out3[row] = sat32((p0 >> 30) + (p1 >> 30) + (low >> 30));
    }
}

/* (v_a, v_b) <- Rz(-phi) (v_a, v_b) = (c v_a + sn v_b, c v_b - sn v_a), rounded (the Python's
 * _rz_minus; c, sn Q30 of a rotation, |each product| <= 2^61: the sums fit int64) */
static FF_NOINLINE void rz_minus(int32_t c, int32_t sn, int32_t *va, int32_t *vb)
{
    int32_t x = *va;
    int32_t y = *vb;
    *va = sat32((mul_i32(c, x) + mul_i32(sn, y) + R30) >> 30);
    *vb = sat32((mul_i32(c, y) - mul_i32(sn, x) + R30) >> 30);
}

void flange_family_jacobian_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, int32_t alternating, struct family_scratch *sc, int32_t out9[9], int32_t tip3[3])
{
    int32_t dist;
    if (!alternating) {
        int32_t arc = sat32((int64_t)modules * s);
        cc_tip_q24(k, phi, arc, tip3);
        cc_jacobian_q24(k, phi, arc, out9);
        out9[2] = sat32((int64_t)modules * out9[2]);
        out9[5] = sat32((int64_t)modules * out9[5]);
        out9[8] = sat32((int64_t)modules * out9[8]);
        return;
    }
    family_members(k, phi, s, sc);
    for (dist = 0; dist < modules; dist++) {
        int32_t member = dist & 1;
        const int32_t *r = sc->r2[member];
        int32_t c = r[0];  /* cos phi_m (R = Rz(phi) Rx(k s)) */
        int32_t sn = r[3]; /* sin phi_m */
        int32_t zxt[3];
        int col;
        rz_minus(c, sn, &sc->t[0], &sc->t[1]); /* t <- t' = Rz(-phi_m) t */
        mat3_vec_q30_q24(r, sc->t, sc->rt);    /* R t' = R_f t */
        family_rot_x_cross(r, sc->t, sc->rxt); /* R (x cross t') */
        rot_z_cross(r, sc->t, zxt);            /* t <- R (z cross t') = R_f (z cross t) */
        sc->t[0] = zxt[0];
        sc->t[1] = zxt[1];
        sc->t[2] = zxt[2];
        for (col = 0; col < 3; col++) {
            rz_minus(c, sn, &sc->d[col], &sc->d[col + 3]); /* D <- Rz(-phi_m) D */
        }
        mat3_mul_q30_qn(r, sc->d, sc->d_next); /* R_f D */
        family_module_rows(sc, member, k, s, sc->t); /* w = R_f (z cross t) */
    }
    family_result(sc, out9, tip3);
}

/* flange_family.py, _formation_chain_tip: tip3 = the Formation family's flange chain tip */
static int32_t formation_chain_tip(int32_t k, int32_t phi, int32_t s, int32_t modules, const int32_t *p_ref, struct flange_formation_scratch *sc, int32_t tip3[3])
{
    const int32_t *lead = p_ref + 3 * (modules - 1);
    int32_t j;
    cc_tip_q24(k, phi, s, sc->own);
    for (j = 0; j < 3 * modules; j++) {
        int32_t c = j % 3;
        sc->tips[j] = sat32((int64_t)sc->own[c] - ((int64_t)lead[c] - p_ref[j]));
    }
    return plan_chain_tip(sc->tips, modules, &sc->load, tip3);
}

int32_t flange_formation_family_q24(int32_t k, int32_t phi, int32_t s, int32_t modules, const int32_t *p_ref, struct flange_formation_scratch *sc, int32_t out9[9], int32_t tip3[3])
{
    static const int32_t steps[3] = {INT32_C(1) << 14, INT32_C(1) << 14, INT32_C(1) << 12};
    static const int shifts[3] = {9, 9, 11};
    int32_t code = formation_chain_tip(k, phi, s, modules, p_ref, sc, tip3);
    int col;
    for (col = 0; col < 3; col++) {
        int32_t d = steps[col];
        int row;
        code |= formation_chain_tip(sat32((int64_t)k + (col == 0 ? d : 0)),
                                    sat32((int64_t)phi + (col == 1 ? d : 0)),
                                    sat32((int64_t)s + (col == 2 ? d : 0)), modules, p_ref, sc,
                                    sc->plus);
        code |= formation_chain_tip(sat32((int64_t)k - (col == 0 ? d : 0)),
                                    sat32((int64_t)phi - (col == 1 ? d : 0)),
                                    sat32((int64_t)s - (col == 2 ? d : 0)), modules, p_ref, sc,
                                    sc->minus);
        for (row = 0; row < 3; row++) {
            out9[3 * row + col] = sat32(((int64_t)sc->plus[row] - sc->minus[row]) * (INT64_C(1) << shifts[col]));
        }
    }
    return code != GRAV_LOAD_OK ? GRAV_LOAD_BAD_TIP : GRAV_LOAD_OK;
}
